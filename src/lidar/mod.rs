//! LiDAR scans: beam simulation (keeping a few of the 64 Velodyne beams),
//! projection into the image as a sparse depth map, and the 64-line angular
//! sparsification of pseudo-LiDAR clouds.

pub(crate) mod angular;
pub(crate) mod beams;
pub(crate) mod project;

pub use angular::sparsify_64_lines;
pub use beams::BeamFilter;
pub use project::{project_to_depth, project_with_index, ProjectionOptions};

/// A scan in the LiDAR frame: x forward, y left, z up; x, y, z, reflectance.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Scan {
    pub points: Vec<[f32; 4]>,
    /// Points dropped on reading because a coordinate was not finite.
    pub dropped_non_finite: usize,
}

/// Elevation angle of a LiDAR-frame point in degrees,
/// `atan2(z, sqrt(x^2 + y^2))`.
#[inline]
pub fn elevation_deg(p: &[f32; 4]) -> f64 {
    elevation_of([p[0] as f64, p[1] as f64, p[2] as f64])
}

/// [`elevation_deg`] of a point in f64.
#[inline]
pub fn elevation_of([x, y, z]: [f64; 3]) -> f64 {
    z.atan2((x * x + y * y).sqrt()).to_degrees()
}
