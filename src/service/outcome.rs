//! What a run produces, typed: depth maps, statistics, GDC diagnostics,
//! warnings and timings. Encoding into bytes is [`super::encode`]'s job.

use std::sync::Arc;

use serde::Serialize;

use super::options::OutputOptions;
use crate::camera::Calibration;
use crate::correction::rig::RigEstimate;
use crate::correction::self_check::SelfCheck;
use crate::depth::DepthMap;
use crate::gdc::Diagnostics;
use crate::rgb::RgbImage;
use crate::stats::RangeStats;

/// Per-range statistics of a run (see `plpp::stats`).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Statistics {
    /// Depth before GDC vs every supplied LiDAR pixel.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stereo_vs_lidar: Option<RangeStats>,
    /// On the held-out LiDAR pixels (when a hold-out was asked).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stereo_vs_holdout: Option<RangeStats>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub corrected_vs_holdout: Option<RangeStats>,
    /// Against the ground-truth scan (when given), on the evaluated pixels
    /// of [`crate::correction`]: landmark pixels excluded, whether or not
    /// GDC ran.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stereo_vs_ground_truth: Option<RangeStats>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub corrected_vs_ground_truth: Option<RangeStats>,
}

/// Milliseconds per stage.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Timings {
    pub decode_ms: f64,
    pub queue_ms: f64,
    pub model_ms: f64,
    pub gdc_ms: f64,
    pub encode_ms: f64,
    pub total_ms: f64,
    /// Size of the model batch this request ran in (0: no model run).
    pub batch_size: usize,
    /// The self-check's GDC run, part of `gdc_ms`.
    pub self_check_ms: f64,
}

/// The model that produced a depth map.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelRun {
    pub name: String,
    pub version: String,
    /// The model's `[depth_min, depth_max]` (m): its output's clamp.
    pub depth_range: (f32, f32),
}

/// The result of one run.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// The depth before correction: the model's, or the caller's own.
    pub depth: Arc<DepthMap>,
    /// `Some` when the depth came from the stereo backend.
    pub model: Option<ModelRun>,
    /// The corrected depth, when GDC ran.
    pub corrected: Option<DepthMap>,
    /// The network's disparity spread (px): the model's (contract 2) or
    /// the caller's, for the cloud filter's tails.
    pub disparity_std: Option<Arc<DepthMap>>,
    pub calib: Calibration,
    /// The left image, when there is one (colours the cloud).
    pub left: Option<Arc<RgbImage>>,
    pub stats: Statistics,
    pub diagnostics: Option<Diagnostics>,
    /// The rig's disparity offset and focal-baseline scale from the
    /// landmarks (`correction::rig`).
    pub rig: Option<RigEstimate>,
    /// The correction's estimate of its own error (`options.self_check`).
    pub self_check: Option<SelfCheck>,
    pub warnings: Vec<String>,
    pub timings: Timings,
    /// What the caller asked to get back (the job's output options).
    pub outputs: OutputOptions,
}

impl Outcome {
    /// The best depth there is: corrected when GDC ran, else the input.
    pub fn best_depth(&self) -> &DepthMap {
        self.corrected.as_ref().unwrap_or(&self.depth)
    }
}
