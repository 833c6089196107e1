//! The stereo stage: the model's depth of a frame's pair.

use std::time::Instant;

use super::failures::{FrameFailure, Stage};
use super::inputs::{FrameLidar, Loaded};
use super::timings::{ms_since, FrameTimings};
use crate::camera::Calibration;
use crate::depth::DepthMap;
use crate::error::Error;
use crate::stereo::{StereoBackend, StereoPair};

/// A frame with its stereo depth (the images are dropped here).
pub struct Estimated {
    pub id: String,
    pub calib: Calibration,
    pub lidar: FrameLidar,
    pub stereo: DepthMap,
    /// The network's disparity spread (px), from a model of contract 2.
    pub disparity_std: Option<DepthMap>,
    /// The model's `[depth_min, depth_max]` (m), for the cloud filter.
    pub depth_range: Option<(f32, f32)>,
    pub timings: FrameTimings,
}

/// Runs the model on one pair (a batch of one: the depth of a pair does
/// not depend on what else is in its batch, and one pair keeps the memory
/// of the pipeline to a frame per stage).
pub(crate) fn estimate(
    model: &mut dyn StereoBackend,
    l: Loaded,
) -> Result<Estimated, FrameFailure> {
    let t0 = Instant::now();
    let pair = StereoPair {
        left: &l.left,
        right: &l.right,
        fb: l.calib.fb() as f32,
    };
    let out = model
        .infer_outputs(&[pair], &|| false)
        .and_then(|mut v| {
            v.pop()
                .ok_or_else(|| Error::Model("the backend returned no depth map".into()))
        })
        .map_err(|e| FrameFailure::new(&l.id, Stage::Model, e))?;
    let range = (model.info().depth_min, model.info().depth_max);
    Ok(Estimated::from_loaded(
        l,
        out.depth,
        out.disparity_std,
        range,
        t0,
    ))
}

impl Estimated {
    /// `l` with the model's outputs; the model stage began at `t0`.
    pub(crate) fn from_loaded(
        l: Loaded,
        stereo: DepthMap,
        disparity_std: Option<DepthMap>,
        depth_range: (f32, f32),
        t0: Instant,
    ) -> Estimated {
        Estimated {
            id: l.id,
            calib: l.calib,
            lidar: l.lidar,
            stereo,
            disparity_std,
            depth_range: Some(depth_range),
            timings: FrameTimings {
                read_ms: l.read_ms,
                model_ms: ms_since(t0),
                ..FrameTimings::default()
            },
        }
    }
}
