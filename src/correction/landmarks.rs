//! From a scan to depth maps of the left image: the landmarks GDC fixes
//! (the sparse LiDAR, optionally simulated by keeping a few beams of a
//! full scan) and the reference the evaluation measures against (the full
//! scan).

use crate::camera::Calibration;
use crate::depth::DepthMap;
use crate::lidar::{project_to_depth, BeamFilter, ProjectionOptions, Scan};

/// The scan's depth in a `width x height` image, nearest point per pixel
/// (the protocol's projection).
pub fn project(scan: &Scan, calib: &Calibration, (width, height): (usize, usize)) -> DepthMap {
    project_to_depth(scan, calib, width, height, ProjectionOptions::default())
}

/// The landmark depth of `scan`: the beams `beams` keeps when given (a
/// sparse LiDAR simulated from a full scan), else every point.
pub fn landmarks(
    scan: &Scan,
    beams: Option<&BeamFilter>,
    calib: &Calibration,
    size: (usize, usize),
) -> DepthMap {
    match beams {
        Some(b) => project(&b.apply(scan), calib, size),
        None => project(scan, calib, size),
    }
}
