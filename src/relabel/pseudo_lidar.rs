//! The pseudo-LiDAR cloud a detector reads, by the published generation's
//! convention (Pseudo-LiDAR `generate_lidar.py`): the depth map
//! back-projected into the LiDAR frame, points kept with `x >= 0`
//! (forward) and `z < height_cap` (default 1 m: above it are trees and
//! buildings, no objects), reflectance 1.0, depths up to `max_depth`;
//! then, when asked, [`crate::cloud_filter`]'s tests (off by default).

use serde::Serialize;

use crate::camera::Calibration;
use crate::cloud::{depth_to_cloud, Frame};
use crate::cloud_filter::{CloudFilter, Context};
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::lidar::sparsify_64_lines;

/// How the cloud is made.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CloudSettings {
    /// Pixels deeper than this (m) make no point.
    pub max_depth: f32,
    /// Points at or above this LiDAR-frame height (m) are dropped.
    pub height_cap: f32,
    /// Columns of the 64-line angular map of `velodyne_64`.
    pub sparsify_width: usize,
    /// Further points removed (model range, tails, a second height cap);
    /// left out of the manifest while off, so older manifests still match.
    #[serde(skip_serializing_if = "is_off")]
    pub filter: CloudFilter,
}

fn is_off(f: &CloudFilter) -> bool {
    !f.is_active()
}

impl Default for CloudSettings {
    fn default() -> Self {
        CloudSettings {
            max_depth: 80.0,
            height_cap: 1.0,
            sparsify_width: 512,
            filter: CloudFilter::default(),
        }
    }
}

impl CloudSettings {
    pub fn validate(&self) -> Result<()> {
        if !(self.max_depth.is_finite() && self.max_depth > 0.0) {
            return Err(Error::invalid(
                "max-depth",
                format!("{} must be a positive number of metres", self.max_depth),
            ));
        }
        if !self.height_cap.is_finite() {
            return Err(Error::invalid(
                "height-cap",
                "must be a finite number of metres",
            ));
        }
        if self.sparsify_width == 0 || self.sparsify_width > 8192 {
            return Err(Error::invalid(
                "sparsify-width",
                format!(
                    "{}: must be in 1..=8192 (512 or 1024 usual)",
                    self.sparsify_width
                ),
            ));
        }
        // The relabel flags' names: `--tail-disparity-jump`, ...
        self.filter.validate("").map_err(|e| match e {
            Error::Invalid { field, reason } => Error::Invalid {
                field: field.replace('_', "-"),
                reason,
            },
            other => other,
        })
    }
}

/// The cloud of `depth` as KITTI points `[x, y, z, 1.0]`, in pixel order;
/// `ctx` serves the filter.
pub fn pseudo_lidar(
    depth: &DepthMap,
    calib: &Calibration,
    s: &CloudSettings,
    ctx: &Context<'_>,
) -> Result<Vec<[f32; 4]>> {
    let depth = s.filter.filtered(depth, calib, ctx)?;
    Ok(depth_to_cloud(&depth, calib, Frame::Lidar, s.max_depth)
        .xyz
        .into_iter()
        .filter(|p| p[0] >= 0.0 && p[2] < s.height_cap)
        .map(|p| [p[0], p[1], p[2], 1.0])
        .collect())
}

/// The cloud sparsified to 64 lines (one point per angular cell, the
/// nearest), as PointRCNN-style detectors are trained on.
pub fn sparsified_64(points: &[[f32; 4]], s: &CloudSettings) -> Result<Vec<[f32; 4]>> {
    Ok(sparsify_64_lines(points, s.sparsify_width)?
        .into_iter()
        .map(|i| points[i])
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::tests::object_calib;

    #[test]
    fn keeps_forward_points_below_the_cap_with_unit_reflectance() {
        let c = object_calib();
        let mut d = DepthMap::zeros(1242, 375);
        for v in 0..375 {
            d.data[v * 1242 + 600] = 20.0;
        }
        d.data[601] = 90.0; // beyond max depth
        let s = CloudSettings::default();
        let pts = pseudo_lidar(&d, &c, &s, &Context::default()).unwrap();
        assert!(!pts.is_empty() && pts.len() < 375);
        assert!(pts.iter().all(|p| p[0] >= 0.0 && p[2] < 1.0 && p[3] == 1.0));
        let all = depth_to_cloud(&d, &c, Frame::Lidar, 80.0);
        let above = all.xyz.iter().filter(|p| p[2] >= 1.0).count();
        assert_eq!(pts.len() + above, all.len());
        let sparse = sparsified_64(&pts, &s).unwrap();
        assert!(!sparse.is_empty() && sparse.len() <= pts.len());
    }
}
