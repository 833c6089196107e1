//! The engine behind the front ends, wire-free: one run path for every
//! request, a bounded queue in front of the one stereo backend, a GDC
//! worker pool, and the metrics they report.
//!
//! * [`job`], [`options`], [`decode`]: what a run is asked, and its inputs decoded;
//! * [`engine`] - the run path (decode -> stereo or a given depth -> GDC -> statistics);
//! * [`batcher`] - the bounded queue and the model thread that owns the backend;
//! * [`pool`] - the GDC workers; [`measure`] - what they run (GDC and statistics);
//! * [`outcome`] - what a run produces, typed; [`encode`] - its payloads as bytes;
//! * [`holdout`] - the seeded LiDAR hold-out; [`metrics`] - Prometheus.

pub mod batcher;
pub mod decode;
pub mod encode;
pub mod engine;
pub mod holdout;
pub mod job;
pub mod measure;
pub mod metrics;
pub mod options;
pub mod outcome;
pub mod pool;

pub use engine::Engine;
pub use job::{Job, StereoSource};
pub use options::{Options, OutputOptions};
pub use outcome::Outcome;
