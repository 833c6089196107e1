//! End-to-end tests: in-process servers on loopback ports (gRPC and REST,
//! the fake backend or the tiny model), the `plpp` binary (relabel,
//! startup faults) and the metrics the alert rules name. One test binary,
//! not one per file: each binary links the whole service and its client
//! crates again, which on CI's two cores cost more than the tests run.
//! Run one file's tests with its module name, e.g.
//! `cargo test --test e2e service_rest::`.

#[path = "../support/mod.rs"]
mod support;

mod cli_service_parity;
mod monitoring_names;
mod relabel;
mod service_behaviour;
mod service_budget;
mod service_connections;
mod service_faults;
mod service_grpc;
mod service_grpc_raw;
mod service_limits;
mod service_rest;
mod service_security;
mod service_self_check;
mod service_sweeps;
