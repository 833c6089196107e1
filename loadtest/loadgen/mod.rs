//! The load generator's parts (`loadtest/loadgen.rs` is its entry):
//! flags, payloads, sending, runs and their reports. `tests/loadgen.rs`
//! includes this module by path, as `tests/attacks.rs` the attack suite.

pub(crate) mod args;
pub(crate) mod payload;
pub(crate) mod report;
pub(crate) mod run;
pub(crate) mod sample;
pub(crate) mod send;

use std::sync::Arc;
use std::time::Duration;

use args::{Args, Protocol};
use report::{InProcess, Load, Report};
use run::Run;
use send::{send, Ctx, Target};

/// The loads of the flags: every closed-loop client count, then every
/// open-loop rate.
fn loads(a: &Args) -> Vec<Load> {
    a.clients
        .iter()
        .map(|&clients| Load::Closed { clients })
        .chain(a.rate.iter().map(|&rate| Load::Open { rate }))
        .collect()
}

/// A server in this process on loopback ports, warmed up, with
/// `max_batch_size`; its address for the protocol.
async fn start_in_process(
    a: &Args,
    max_batch_size: usize,
) -> (plpp::server::RunningServer, String, InProcess) {
    let mut c = plpp::server::Config::from_env();
    c.model = a.model.clone();
    c.grpc_addr = "127.0.0.1:0".parse().expect("address");
    c.http_addr = "127.0.0.1:0".parse().expect("address");
    c.max_batch_size = max_batch_size;
    if let Some(d) = a.max_queue_delay_ms {
        c.max_queue_delay_ms = d;
    }
    c.queue_capacity = a.queue_capacity;
    c.gdc_queue_capacity = a.gdc_queue_capacity;
    c.gdc_workers = a.gdc_workers;
    c.stereo.intra_op_threads = a.threads;
    c.stereo.backend = a.backend;
    let s = plpp::server::start(&c).await.expect("server starts");
    s.engine.warmed_up().await;
    let addr = match a.protocol {
        Protocol::Grpc => s.grpc_addr.to_string(),
        Protocol::Rest => s.http_addr.to_string(),
    };
    let server = InProcess {
        max_batch_size,
        max_queue_delay_ms: c.max_queue_delay_ms,
    };
    (s, addr, server)
}

/// Every load of the flags against the server at `addr`, after the
/// warm-up requests.
pub(crate) async fn runs(a: &Args, addr: String, server: Option<InProcess>) -> Vec<Report> {
    let target = Target::new(a, addr).unwrap_or_else(|e| {
        eprintln!("{e}");
        std::process::exit(2);
    });
    let ctx = Arc::new(Ctx::new(a, &target));
    let mut warm = target.sender().await;
    for i in 0..a.warmup {
        let reply = send(&mut warm, &ctx, i).await;
        if reply.code != "OK" {
            eprintln!("warm-up request answered {}", reply.code);
        }
    }
    let r = Run {
        target: &target,
        ctx,
        server,
        sample_pid: a
            .sample_pid
            .map(|p| if p == 0 { std::process::id() } else { p }),
        sample_every: Duration::from_secs_f64(a.sample_every_s),
        seed: a.seed,
    };
    let mut reports = Vec::new();
    for load in loads(a) {
        let requests = match (load, a.requests_per_client) {
            (Load::Closed { clients }, Some(n)) => Some(n * clients),
            _ => a.requests,
        };
        let report = run::run(&r, load, requests, a.duration_s).await;
        if !a.json {
            report::print(&report);
        }
        reports.push(report);
    }
    reports
}

pub(crate) async fn main_async(a: Args) {
    if a.clients.is_empty() && a.rate.is_empty() {
        eprintln!("give --clients N,... (closed loop) and/or --rate R,... (open loop)");
        std::process::exit(2);
    }
    if !a.json {
        report::print_header();
    }
    let mut reports = Vec::new();
    match &a.target {
        Some(t) => reports.extend(runs(&a, t.clone(), None).await),
        None => {
            for &batch in &a.max_batch_size {
                let (s, addr, server) = start_in_process(&a, batch).await;
                reports.extend(runs(&a, addr, Some(server)).await);
                s.shutdown();
                let _ = s.wait().await;
            }
        }
    }
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&reports).expect("reports serialise")
        );
    }
}
