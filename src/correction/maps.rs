//! The maps of one frame, borrowed, under the one set of names every stage
//! uses from decoding to GDC: `stereo`, `calib`, `landmarks`,
//! `disparity_std`, `sweeps`. A new input is a new field here; the front
//! ends fill it, [`super::correct_frame`] reads it.

use crate::camera::Calibration;
use crate::depth::DepthMap;
use crate::sweep::Sweep;

/// A frame to correct: every map is the stereo map's size.
#[derive(Clone, Copy, Debug)]
pub struct FrameMaps<'a> {
    /// The stereo depth (m, 0 = none).
    pub stereo: &'a DepthMap,
    pub calib: &'a Calibration,
    /// The frame's own sparse LiDAR in the image (0 = no point); `None`
    /// when no LiDAR came with the frame.
    pub landmarks: Option<&'a DepthMap>,
    /// The network's disparity spread (px), when the model gives one (see
    /// `GdcOptions::confidence`).
    pub disparity_std: Option<&'a DepthMap>,
    /// Other LiDAR sweeps with their transforms into this frame's LiDAR
    /// coordinates (see [`crate::sweep`]); empty for a single sweep.
    pub sweeps: &'a [Sweep],
}

impl<'a> FrameMaps<'a> {
    /// A frame with only its stereo depth and calibration.
    pub fn new(stereo: &'a DepthMap, calib: &'a Calibration) -> Self {
        FrameMaps {
            stereo,
            calib,
            landmarks: None,
            disparity_std: None,
            sweeps: &[],
        }
    }

    pub fn with_landmarks(self, landmarks: Option<&'a DepthMap>) -> Self {
        FrameMaps { landmarks, ..self }
    }

    pub fn with_disparity_std(self, disparity_std: Option<&'a DepthMap>) -> Self {
        FrameMaps {
            disparity_std,
            ..self
        }
    }

    pub fn with_sweeps(self, sweeps: &'a [Sweep]) -> Self {
        FrameMaps { sweeps, ..self }
    }
}
