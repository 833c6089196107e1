//! The GDC stage: landmarks and the full scan projected into the image,
//! the stereo depth corrected, and the frame's evaluated pixels, all by
//! [`crate::correction`] (the `eval-gdc` protocol).

use std::time::Instant;

use super::estimate::Estimated;
use super::failures::{FrameFailure, Stage};
use super::timings::{ms_since, FrameTimings};
use crate::camera::Calibration;
use crate::correction::self_check::{self, SelfCheck};
use crate::correction::{self, landmarks, FrameCorrection, OnGdcError, Samples};
use crate::depth::DepthMap;
use crate::gdc::GdcOptions;

/// A frame after the GDC stage.
pub(crate) struct CorrectedFrame {
    pub id: String,
    pub calib: Calibration,
    /// The model's depth.
    pub stereo: DepthMap,
    /// The network's disparity spread and the model's depth range, for
    /// the cloud filter.
    pub disparity_std: Option<DepthMap>,
    pub depth_range: Option<(f32, f32)>,
    pub correction: FrameCorrection,
    /// The correction's estimate of its own error, when GDC ran
    /// ([`correction::self_check`]).
    pub self_check: Option<SelfCheck>,
    /// The evaluated pixels, when the frame has a full scan.
    pub samples: Option<Samples>,
    /// Pixels with a landmark depth.
    pub landmark_pixels: usize,
    pub timings: FrameTimings,
}

impl CorrectedFrame {
    /// The depth the outputs are made from: corrected when GDC ran.
    pub(crate) fn best(&self) -> &DepthMap {
        self.correction.best(&self.stereo)
    }
}

/// Corrects and evaluates one frame, and with `check` estimates the
/// correction's error ([`correction::self_check`]). A GDC error fails the
/// frame: a relabelled dataset must not mix corrected and uncorrected
/// frames silently.
pub(crate) fn correct(
    e: Estimated,
    opts: &GdcOptions,
    check: bool,
) -> Result<CorrectedFrame, FrameFailure> {
    let t0 = Instant::now();
    let size = (e.stereo.width, e.stereo.height);
    let fail = |err| FrameFailure::new(&e.id, Stage::Gdc, err);
    let sparse = e
        .lidar
        .sparse
        .as_ref()
        .map(|scan| landmarks::landmarks(scan, None, &e.calib, size));
    let landmark_pixels = sparse.as_ref().map_or(0, DepthMap::count_valid);
    let maps = correction::FrameMaps::new(&e.stereo, &e.calib)
        .with_landmarks(sparse.as_ref())
        .with_disparity_std(e.disparity_std.as_ref())
        .with_sweeps(&e.lidar.sweeps);
    let mut c = correction::correct_frame(maps, opts, OnGdcError::Fail, &|| false).map_err(fail)?;
    // Advisory, as in a service response: a failed self-check leaves the
    // frame's correction standing, with a warning in its statistics.
    let wanted = check && c.corrected.is_some();
    let (self_check, _) =
        self_check::advisory(maps, opts, wanted, &|| false, &mut c.warnings).map_err(fail)?;
    let samples = match &e.lidar.full {
        Some(scan) => {
            let full = landmarks::project(scan, &e.calib, size);
            let s =
                Samples::of(&e.stereo, c.best(&e.stereo), sparse.as_ref(), &full).map_err(fail)?;
            Some(s)
        }
        None => None,
    };
    Ok(CorrectedFrame {
        id: e.id,
        calib: e.calib,
        stereo: e.stereo,
        disparity_std: e.disparity_std,
        depth_range: e.depth_range,
        correction: c,
        self_check,
        samples,
        landmark_pixels,
        timings: FrameTimings {
            gdc_ms: ms_since(t0),
            ..e.timings
        },
    })
}
