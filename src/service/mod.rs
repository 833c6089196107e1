//! The inference service: one queue in front of one stereo session, a GDC
//! worker pool, and the gRPC and REST front ends (in `crate::api`).
//!
//! * [`config`] - flags and `PLPP_*` variables;
//! * [`request`], [`response`]: what requests and responses carry;
//! * [`batcher`] - the bounded queue and the model thread;
//! * [`pool`] - the GDC workers;
//! * [`pipeline`] - decode -> model -> GDC -> statistics -> encode;
//! * [`metrics`] - Prometheus;
//! * [`server`] - start, serve, shut down.

pub mod batcher;
pub mod config;
pub mod gdc_bridge;
pub mod holdout;
pub mod metrics;
pub mod pipeline;
pub mod pool;
pub mod request;
pub mod response;
pub mod server;

pub use config::Config;
pub use server::{serve, start, RunningServer};
