//! The GDC stage: landmarks and the full scan projected into the image,
//! the stereo depth corrected, and the frame's evaluated pixels (the
//! `eval-gdc` protocol, see [`super::samples`]).

use std::time::Instant;

use super::estimate::Estimated;
use super::failures::{FrameFailure, Stage};
use super::samples::Samples;
use super::timings::{ms_since, FrameTimings};
use crate::camera::Calibration;
use crate::depth::DepthMap;
use crate::gdc::{self, Diagnostics, GdcOptions};
use crate::lidar::{project_to_depth, ProjectionOptions};

/// A frame after GDC.
pub struct Corrected {
    pub id: String,
    pub calib: Calibration,
    /// The model's depth.
    pub stereo: DepthMap,
    /// GDC's output, when it ran (there were landmarks in the image).
    pub corrected: Option<DepthMap>,
    pub diagnostics: Option<Diagnostics>,
    /// The evaluated pixels, when the frame has a full scan.
    pub samples: Option<Samples>,
    /// Pixels with a landmark depth.
    pub landmark_pixels: usize,
    pub warnings: Vec<String>,
    pub timings: FrameTimings,
}

impl Corrected {
    /// The depth the outputs are made from: corrected when GDC ran.
    pub fn best(&self) -> &DepthMap {
        self.corrected.as_ref().unwrap_or(&self.stereo)
    }
}

/// Corrects and evaluates one frame. A GDC error fails the frame: a
/// relabelled dataset must not mix corrected and uncorrected frames
/// silently.
pub fn correct(e: Estimated, opts: &GdcOptions) -> Result<Corrected, FrameFailure> {
    let t0 = Instant::now();
    let (w, h) = (e.stereo.width, e.stereo.height);
    let po = ProjectionOptions::default();
    let sparse = match &e.sparse {
        Some(scan) => project_to_depth(scan, &e.calib, w, h, po),
        None => DepthMap::zeros(w, h),
    };
    let landmark_pixels = sparse.count_valid();
    let mut warnings = Vec::new();
    let (corrected, diagnostics) = if landmark_pixels > 0 {
        let c = gdc::correct(&e.stereo, &e.calib, &sparse, opts)
            .map_err(|err| FrameFailure::new(&e.id, Stage::Gdc, err))?;
        if c.diagnostics.landmarks_used == 0 {
            warnings.push("GDC: no landmark in range: depth unchanged".to_string());
        }
        (Some(c.depth), Some(c.diagnostics))
    } else {
        if e.sparse.is_some() {
            warnings.push("GDC skipped: no LiDAR landmark in the image".to_string());
        }
        (None, None)
    };
    let samples = match &e.full {
        Some(scan) => {
            let full = project_to_depth(scan, &e.calib, w, h, po);
            let best = corrected.as_ref().unwrap_or(&e.stereo);
            let s = Samples::of(&e.stereo, best, &sparse, &full)
                .map_err(|err| FrameFailure::new(&e.id, Stage::Gdc, err))?;
            Some(s)
        }
        None => None,
    };
    Ok(Corrected {
        id: e.id,
        calib: e.calib,
        stereo: e.stereo,
        corrected,
        diagnostics,
        samples,
        landmark_pixels,
        warnings,
        timings: FrameTimings {
            gdc_ms: ms_since(t0),
            ..e.timings
        },
    })
}
