//! The load generator's flags.

use std::path::PathBuf;

use clap::{Parser, ValueEnum};
use serde::Serialize;

#[derive(Clone, Copy, Debug, ValueEnum, Serialize, PartialEq)]
#[serde(rename_all = "lowercase")]
pub(crate) enum Protocol {
    Grpc,
    Rest,
}

#[derive(Clone, Copy, Debug, ValueEnum, Serialize, PartialEq)]
#[serde(rename_all = "lowercase")]
pub(crate) enum CallKind {
    /// Stereo model, then GDC with 4 simulated beams.
    Estimate,
    /// GDC only, on a given depth map.
    Correct,
}

#[derive(Parser)]
pub(crate) struct Args {
    /// A running server: `host:port` of its gRPC listener (`--protocol
    /// grpc`) or of its HTTP listener (`rest`); `https://host:port` for one
    /// serving TLS. Without it, a server is started in this process on
    /// loopback ports.
    #[arg(long)]
    pub target: Option<String>,
    #[arg(long, value_enum, default_value_t = Protocol::Grpc)]
    pub protocol: Protocol,
    #[arg(long, value_enum, default_value_t = CallKind::Estimate)]
    pub call: CallKind,
    /// Closed loop: these client counts, one run each.
    #[arg(long, value_delimiter = ',')]
    pub clients: Vec<usize>,
    /// Open loop: these arrival rates (requests/s), one run each.
    #[arg(long, value_delimiter = ',')]
    pub rate: Vec<f64>,
    /// Requests per run (closed loop: in all, over the clients).
    #[arg(long, conflicts_with = "requests_per_client")]
    pub requests: Option<usize>,
    /// Closed loop: requests per client (a run sends this times its
    /// client count).
    #[arg(long)]
    pub requests_per_client: Option<usize>,
    /// Longest run (s): no request starts after it.
    #[arg(long)]
    pub duration_s: Option<f64>,
    /// Deadline of each request (s), sent to the server.
    #[arg(long, default_value_t = 60.0)]
    pub deadline_s: f64,
    /// Requests sent and not counted before the first run.
    #[arg(long, default_value_t = 1)]
    pub warmup: usize,
    /// Frames from this KITTI folder (object layout, e.g.
    /// ../shared/kitti/odometry) for `estimate`; default: the synthetic
    /// scene at KITTI's size.
    #[arg(long)]
    pub kitti: Option<PathBuf>,
    /// `estimate` without GDC (the model only).
    #[arg(long)]
    pub no_gdc: bool,
    /// Bearer token file in the server's format (one token a line, blank
    /// lines and `#` comments skipped): the first token is sent, so the
    /// server's own file serves.
    #[arg(long)]
    pub token_file: Option<PathBuf>,
    /// CA certificate (PEM) of an `https://` target [default: the
    /// system's CA certificates].
    #[arg(long)]
    pub tls_ca: Option<PathBuf>,
    /// Sample this process's RSS and open files every `--sample-every-s`
    /// (0: this process, which holds the in-process server).
    #[arg(long)]
    pub sample_pid: Option<u32>,
    #[arg(long, default_value_t = 10.0)]
    pub sample_every_s: f64,
    /// Seed of the open loop's arrival times.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Print JSON (one object, every run) instead of tables.
    #[arg(long)]
    pub json: bool,
    // --- the in-process server (without --target) ---
    /// Model [default: the built-in default].
    #[arg(long)]
    pub model: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = plpp::stereo::BackendChoice::Ort)]
    pub backend: plpp::stereo::BackendChoice,
    /// One in-process server after another, with each of these largest
    /// batches (`1,4`: batching off, then on), every run against each.
    #[arg(long, value_delimiter = ',', default_value = "1")]
    pub max_batch_size: Vec<usize>,
    /// How long a batch waits to fill (ms) [default: the server's].
    #[arg(long)]
    pub max_queue_delay_ms: Option<u64>,
    #[arg(long, default_value_t = 32)]
    pub queue_capacity: usize,
    #[arg(long, default_value_t = 16)]
    pub gdc_queue_capacity: usize,
    /// GDC workers (0 = one per core).
    #[arg(long, default_value_t = 0)]
    pub gdc_workers: usize,
    /// Stereo runtime threads (0 = one per core).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}
