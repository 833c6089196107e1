//! A unit of work for the engine, independent of gRPC or REST.

use std::time::Instant;

use super::decode::{CalibInput, DepthInput, ImageInput, LidarInput, SweepInput};
use super::options::CheckedOptions;

/// Where the depth before correction comes from.
#[derive(Clone, Debug)]
pub enum StereoSource {
    /// Run the stereo backend on a rectified pair.
    Model { left: ImageInput, right: ImageInput },
    /// The caller's own depth map (GDC on it).
    Given(DepthInput),
}

/// Everything one run needs.
#[derive(Clone, Debug)]
pub struct Job {
    pub stereo: StereoSource,
    /// With a given depth: an optional left image to colour the cloud.
    /// (With a model run the left image of the pair colours it.)
    pub colour: Option<ImageInput>,
    pub calib: CalibInput,
    pub lidar: Option<LidarInput>,
    /// A full scan (KITTI `.bin`) to evaluate against.
    pub ground_truth: Option<Vec<u8>>,
    /// With a given depth: the stereo network's per-pixel disparity spread
    /// (px), the depth map's size, for confidence-aware GDC.
    pub disparity_std: Option<DepthInput>,
    /// Other sweeps of the LiDAR, with their transforms and lags.
    pub sweeps: Vec<SweepInput>,
    /// Checked by the front end that parsed them.
    pub options: CheckedOptions,
    /// No stage starts after this instant, and a model batch whose every
    /// request has passed it is not run.
    pub deadline: Option<Instant>,
}
