//! `plpp relabel`: a KITTI-layout dataset in, pseudo-LiDAR out. For every
//! frame: the model's depth, landmarks from a sparse LiDAR (beams simulated
//! from the full scan, the user's own sparse scans, or none), GDC, and the
//! outputs a 3D detector reads ([`outputs`]), with per-frame and pooled
//! statistics against the full scan under `eval-gdc`'s protocol.
//!
//! * [`job`] - one job: which frames, skipping complete ones, the summary;
//! * [`frames`], [`shard`] - the frame list and its shards;
//! * [`pipeline`] - the stages on their threads: [`inputs`] (read),
//!   [`estimate`] (model) or [`remote`] (the model on `plpp serve`
//!   instances), [`correct`] (GDC and evaluation), [`write`];
//! * [`outputs`], [`atomic`], [`manifest`] - the output tree, written whole
//!   or not at all, and the settings it was made with;
//! * [`pseudo_lidar`] - the cloud by the published convention;
//! * [`summary`], [`plot`] - pooled tables (from the evaluated pixels of
//!   [`crate::correction::Samples`]), the plot; [`summary_self_check`] -
//!   the frames' self-checks pooled;
//! * [`failures`], [`progress`], [`timings`] - what went wrong, how far, how long.
//!
//! Resuming: every file is renamed into place whole, a frame is complete
//! when all its outputs exist, and a rerun skips complete frames; every
//! output depends only on its frame and the settings, and the summary is
//! pooled from the files of every frame, so a job killed at any moment and
//! rerun gives the same bytes as one uninterrupted run (timings excepted:
//! they are kept apart in `timings/`).

pub(crate) mod atomic;
pub(crate) mod correct;
pub(crate) mod estimate;
pub(crate) mod failures;
pub mod frames;
pub(crate) mod inputs;
pub(crate) mod job;
pub(crate) mod manifest;
pub mod outputs;
pub(crate) mod pipeline;
pub(crate) mod plot;
pub mod progress;
pub mod pseudo_lidar;
pub mod remote;
pub(crate) mod sequence;
pub(crate) mod shard;
pub mod summary;
pub mod summary_self_check;
pub(crate) mod timings;
pub(crate) mod write;

pub use inputs::LidarSource;
pub use job::{run, summarize, Report, Settings};
pub use outputs::{Output, OutputSet, DEFAULT_OUTPUTS};
pub use pipeline::{ModelStage, Pipelining};
pub use shard::Shard;
