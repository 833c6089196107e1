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
    project_into(scan, calib, width, height, opts, None)
}

/// [`project_to_depth`], and per pixel the index in `scan` of the point
/// that won it (`u32::MAX` for none).
pub fn project_with_index(
    scan: &Scan,
    calib: &Calibration,
    width: usize,
    height: usize,
    opts: ProjectionOptions,
) -> (DepthMap, Vec<u32>) {
    let mut index = vec![u32::MAX; width * height];
    let depth = project_into(scan, calib, width, height, opts, Some(&mut index));
    (depth, index)
}

/// The projection, writing the winning point's index to `index` when
/// given (`width * height` long).
fn project_into(
    scan: &Scan,
    calib: &Calibration,
    width: usize,
    height: usize,
    opts: ProjectionOptions,
    mut index: Option<&mut [u32]>,
) -> DepthMap {
    let mut depth = DepthMap::zeros(width, height);
    for (k, p) in scan.points.iter().enumerate() {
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
            if let Some(index) = index.as_deref_mut() {
                index[i] = u32::try_from(k).unwrap_or(u32::MAX);
            }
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
        // The indexed projection: the same map, and the near point (1) won.
        let (di, index) = project_with_index(&scan, &c, 1242, 375, ProjectionOptions::default());
        assert_eq!(di, d);
        assert_eq!(index[200 * 1242 + 600], 1);
        assert_eq!(index.iter().filter(|&&k| k != u32::MAX).count(), 1);
    }
}
