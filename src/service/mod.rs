//! The engine behind the front ends, wire-free: one run path for every
//! request, a bounded queue in front of the one stereo backend, a GDC
//! worker pool, and the metrics they report.
//!
//! * [`job`], [`options`], [`decode`]: what a run is asked, and its inputs decoded;
//! * [`engine`] - the run path (decode -> stereo or a given depth -> GDC -> statistics);
//! * [`batcher`] - the bounded queue and the model thread that owns the backend;
//! * [`pool`] - the GDC workers; [`measure`] - what they run (GDC and statistics);
//! * [`outcome`] - what a run produces, typed; [`encode`] - its payloads as bytes;
//! * [`holdout`] - the seeded LiDAR hold-out; [`metrics`] - Prometheus;
//!   [`self_check_gauges`] - the self-check's averages per client tag;
//!   [`moving_average`] - the averages the metrics keep.

pub(crate) mod batcher;
pub(crate) mod decode;
pub(crate) mod encode;
pub mod engine;
pub(crate) mod holdout;
pub(crate) mod job;
pub(crate) mod measure;
pub(crate) mod metrics;
pub(crate) mod moving_average;
pub(crate) mod options;
pub(crate) mod outcome;
pub(crate) mod pool;
pub(crate) mod self_check_gauges;

pub use engine::Engine;
pub use job::{Job, StereoSource};
pub use options::{CheckedOptions, Options, OutputOptions, GDC_OPTIONS_FIELD};
pub use outcome::Outcome;
