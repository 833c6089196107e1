//! LiDAR -> sparse depth map in the left image.

use super::Scan;
use crate::camera::Calibration;
use crate::depth::DepthMap;

/// Which points become pixels.
#[derive(Clone, Copy, Debug)]
pub struct ProjectionOptions {
    /// Keep only points with LiDAR x above this (in front of the sensor).
    pub min_lidar_x: f64,
    /// Keep only points whose rectified depth exceeds this (m).
    pub min_depth: f64,
}

impl Default for ProjectionOptions {
    fn default() -> Self {
        ProjectionOptions {
            min_lidar_x: 0.0,
            min_depth: 0.1,
        }
    }
}

/// Projects a scan into a `width x height` image: pixel = (u, v) rounded
/// half to even (as numpy does, so results match the reference protocol),
/// the nearest point wins a pixel.
pub fn project_to_depth(
    scan: &Scan,
    calib: &Calibration,
    width: usize,
    height: usize,
    opts: ProjectionOptions,
) -> DepthMap {
    let mut depth = DepthMap::zeros(width, height);
    for p in &scan.points {
        if (p[0] as f64) <= opts.min_lidar_x {
            continue;
        }
        let r = calib.velo_to_rect([p[0] as f64, p[1] as f64, p[2] as f64]);
        if r[2] <= opts.min_depth {
            continue;
        }
        let Some((u, v)) = calib.rect_to_image(r) else {
            continue;
        };
        let (u, v) = (u.round_ties_even(), v.round_ties_even());
        if u < 0.0 || v < 0.0 || u >= width as f64 || v >= height as f64 {
            continue;
        }
        let i = v as usize * width + u as usize;
        let z = r[2] as f32;
        let cur = depth.data[i];
        if cur == 0.0 || z < cur {
            depth.data[i] = z;
        }
    }
    depth
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::tests::object_calib;

    #[test]
    fn nearest_point_wins_and_depth_matches() {
        let c = object_calib();
        // Two points on the same ray from the camera, 10 m and 20 m away.
        let near = c.rect_to_velo(c.image_to_rect(600.0, 200.0, 10.0));
        let far = c.rect_to_velo(c.image_to_rect(600.0, 200.0, 20.0));
        let behind = [-5.0f32, 0.0, 0.0, 0.0];
        let scan = Scan {
            points: vec![
                [far[0] as f32, far[1] as f32, far[2] as f32, 0.0],
                [near[0] as f32, near[1] as f32, near[2] as f32, 0.0],
                behind,
            ],
            dropped_non_finite: 0,
        };
        let d = project_to_depth(&scan, &c, 1242, 375, ProjectionOptions::default());
        assert_eq!(d.count_valid(), 1);
        assert!((d.get(600, 200) - 10.0).abs() < 1e-4);
    }
}
