//! Synthetic stereo frames with known depth: a textured ground plane, two
//! boxes and a far wall rendered into a rectified stereo pair, a 64-beam
//! scan of the same scene and its calibration, written in the KITTI object
//! layout. For demos, tests and benchmarks on machines without KITTI data.

use std::path::Path;

use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::rgb::RgbImage;

/// The scene, in the rectified camera frame (x right, y down, z forward).
const CAMERA_HEIGHT: f64 = 1.65;
const WALL_Z: f64 = 70.0;
/// Boxes: front face at `z`, `x0 <= x < x1`, `height` above the ground.
const BOXES: [(f64, f64, f64, f64); 2] = [(12.0, -4.5, -1.5, 1.5), (25.0, 1.0, 3.5, 2.0)];
const FOCAL: f64 = 721.5377;
const BASELINE: f64 = 0.54;

/// Distance along `dir` from `origin` to the first surface, with the
/// surface point's texture coordinates.
fn hit(origin: [f64; 3], dir: [f64; 3]) -> Option<(f64, [f64; 2])> {
    let mut best: Option<(f64, [f64; 2])> = None;
    let mut consider = |t: f64, uv: [f64; 2]| {
        if t > 1e-6 && best.is_none_or(|b| t < b.0) {
            best = Some((t, uv));
        }
    };
    if dir[1] > 1e-9 {
        let t = (CAMERA_HEIGHT - origin[1]) / dir[1];
        let p = at(origin, dir, t);
        if p[2] < WALL_Z {
            consider(t, [p[0], p[2]]);
        }
    }
    if dir[2] > 1e-9 {
        for &(z, x0, x1, h) in &BOXES {
            let t = (z - origin[2]) / dir[2];
            let p = at(origin, dir, t);
            if p[0] >= x0 && p[0] < x1 && p[1] > CAMERA_HEIGHT - h && p[1] <= CAMERA_HEIGHT {
                consider(t, [p[0], p[1]]);
            }
        }
        let t = (WALL_Z - origin[2]) / dir[2];
        let p = at(origin, dir, t);
        if p[1] <= CAMERA_HEIGHT && p[1] > CAMERA_HEIGHT - 30.0 {
            consider(t, [p[0], p[1] + 100.0]);
        }
    }
    best
}

fn at(o: [f64; 3], d: [f64; 3], t: f64) -> [f64; 3] {
    [o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]]
}

/// A deterministic value-noise texture: cells of 5 cm and 40 cm mixed.
fn texture(uv: [f64; 2]) -> u8 {
    let cell = |s: f64| {
        let (i, j) = ((uv[0] / s).floor() as i64, (uv[1] / s).floor() as i64);
        let mut h = (i.wrapping_mul(73856093) ^ j.wrapping_mul(19349663)) as u64;
        h ^= h >> 13;
        h = h.wrapping_mul(0x5bd1e995);
        h ^= h >> 15;
        (h % 1000) as f64 / 1000.0
    };
    (30.0 + 140.0 * cell(0.05) + 60.0 * cell(0.4)) as u8
}

/// Renders the view of a camera whose centre is at `x = centre_x`.
fn render(
    width: usize,
    height: usize,
    cu: f64,
    cv: f64,
    centre_x: f64,
) -> (image::RgbImage, Vec<f32>) {
    let mut depth = vec![0.0f32; width * height];
    let img = image::RgbImage::from_fn(width as u32, height as u32, |u, v| {
        let dir = [(u as f64 - cu) / FOCAL, (v as f64 - cv) / FOCAL, 1.0];
        match hit([centre_x, 0.0, 0.0], dir) {
            Some((t, uv)) => {
                depth[v as usize * width + u as usize] = t as f32; // dir has z = 1
                let g = texture(uv);
                image::Rgb([g, g.saturating_add(10), g.saturating_sub(10)])
            }
            None => image::Rgb([120, 150, 200]),
        }
    });
    (img, depth)
}

/// A second, simpler scene for numerics tests: a ground plane 1.65 m below
/// camera `c` and a box front face at 25 m (-3 < x < 3 m, up to 2 m high),
/// as the true depth of each pixel (0 beyond 90 m and for the sky).
pub fn plane_and_box_depth(c: &crate::camera::Calibration, w: usize, h: usize) -> DepthMap {
    let mut truth = DepthMap::zeros(w, h);
    for v in 0..h {
        for u in 0..w {
            // Ray direction in the camera frame for depth 1.
            let p = c.image_to_rect(u as f64, v as f64, 1.0);
            let camera_height = 1.65;
            let mut z = if p[1] > 0.01 {
                camera_height / p[1]
            } else {
                0.0
            };
            // A box front face at z = 25 m for -3 < x < 3, up to 2 m high.
            let zb = 25.0;
            let q = c.image_to_rect(u as f64, v as f64, zb);
            if q[0] > -3.0
                && q[0] < 3.0
                && q[1] > camera_height - 2.0
                && q[1] < camera_height
                && (z == 0.0 || zb < z)
            {
                z = zb;
            }
            if z > 0.0 && z < 90.0 {
                truth.data[v * w + u] = z as f32;
            }
        }
    }
    truth
}

/// A stereo depth map from `truth` with a constant disparity error of
/// `offset_px` pixels (`fb` = focal length x baseline): the error a
/// calibration drift gives, growing with depth squared. No depth stays 0;
/// depths are clamped to 200 m.
pub fn disparity_biased(truth: &DepthMap, fb: f64, offset_px: f64) -> DepthMap {
    DepthMap {
        data: truth
            .data
            .iter()
            .map(|&z| {
                if z > 0.0 {
                    (fb / (fb / z as f64 - offset_px)).clamp(0.0, 200.0) as f32
                } else {
                    0.0
                }
            })
            .collect(),
        ..truth.clone()
    }
}

/// One rendered frame of the scene, in memory.
pub struct SyntheticFrame {
    /// Left (camera 2) and right (camera 3) views, RGB8.
    pub left: RgbImage,
    pub right: RgbImage,
    /// True depth of every left pixel (0: sky).
    pub truth: DepthMap,
    /// The 64-beam scan, LiDAR frame: x, y, z, reflectance.
    pub scan: Vec<[f32; 4]>,
    /// KITTI object-format calibration text.
    pub calib: String,
}

impl SyntheticFrame {
    /// The scan as KITTI `.bin` bytes.
    pub fn scan_bytes(&self) -> Vec<u8> {
        self.scan
            .iter()
            .flatten()
            .flat_map(|v| v.to_le_bytes())
            .collect()
    }
}

/// Renders the scene at `width x height` (width 64..4096, height 64..2048).
pub fn render_frame(width: usize, height: usize) -> Result<SyntheticFrame> {
    if !(64..=4096).contains(&width) || !(64..=2048).contains(&height) {
        return Err(Error::invalid(
            "size",
            format!("{width}x{height}: width 64..4096, height 64..2048"),
        ));
    }
    let (cu, cv) = (width as f64 / 2.0, height as f64 * 0.46);
    // Camera 2 at the rectified origin, camera 3 one baseline to its right.
    let (left, truth) = render(width, height, cu, cv, 0.0);
    let (right, _) = render(width, height, cu, cv, BASELINE);
    // LiDAR at the camera origin, x forward, y left, z up: HDL-64E-like
    // beams every 0.4 degrees from -24.8 to +2 degrees, 0.16 degree steps.
    let mut scan = Vec::new();
    for beam in 0..64 {
        let e = (2.0 - 0.4 * beam as f64 - 0.2).to_radians();
        for step in 0..1125 {
            let a = (-90.0 + 0.16 * step as f64).to_radians();
            let velo = [e.cos() * a.cos(), e.cos() * a.sin(), e.sin()];
            let cam = [-velo[1], -velo[2], velo[0]];
            if let Some((t, _)) = hit([0.0, 0.0, 0.0], cam) {
                if t < 120.0 {
                    scan.push([
                        (t * velo[0]) as f32,
                        (t * velo[1]) as f32,
                        (t * velo[2]) as f32,
                        0.3,
                    ]);
                }
            }
        }
    }
    let p = |tx: f64| {
        format!(
            "{FOCAL:e} 0 {cu:e} {:e} 0 {FOCAL:e} {cv:e} 0 0 0 1 0",
            -FOCAL * tx
        )
    };
    let calib = format!(
        "P0: {}\nP1: {}\nP2: {}\nP3: {}\nR0_rect: 1 0 0 0 1 0 0 0 1\nTr_velo_to_cam: 0 -1 0 0 0 0 -1 0 1 0 0 0\n",
        p(0.0),
        p(BASELINE),
        p(0.0),
        p(BASELINE)
    );
    let rgb = |img: image::RgbImage| RgbImage {
        width,
        height,
        data: img.into_raw(),
    };
    Ok(SyntheticFrame {
        left: rgb(left),
        right: rgb(right),
        truth: DepthMap::from_vec(width, height, truth)?,
        scan,
        calib,
    })
}

/// Writes frame `000000` of the scene into `dir` (image_2, image_3,
/// velodyne, calib) and returns the true depth of the left image.
pub fn write_sample(dir: &Path, width: usize, height: usize) -> Result<Vec<f32>> {
    if !(320..=4096).contains(&width) || !(256..=2048).contains(&height) {
        return Err(Error::invalid(
            "size",
            format!("{width}x{height}: width 320..4096, height 256..2048"),
        ));
    }
    let f = render_frame(width, height)?;
    for sub in ["image_2", "image_3", "velodyne", "calib"] {
        let p = dir.join(sub);
        std::fs::create_dir_all(&p).map_err(|e| Error::io(&p, e))?;
    }
    for (img, sub) in [(&f.left, "image_2"), (&f.right, "image_3")] {
        let p = dir.join(sub).join("000000.png");
        std::fs::write(&p, img.to_png()?).map_err(|e| Error::io(&p, e))?;
    }
    crate::kitti::write_scan(&dir.join("velodyne").join("000000.bin"), &f.scan)?;
    let cp = dir.join("calib").join("000000.txt");
    std::fs::write(&cp, &f.calib).map_err(|e| Error::io(&cp, e))?;
    Ok(f.truth.data)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kitti::{read_object_calib, read_scan};
    use crate::lidar::{project_to_depth, ProjectionOptions};

    #[test]
    fn scan_projects_onto_the_rendered_depth() {
        let tmp = tempfile::tempdir().unwrap();
        let truth = write_sample(tmp.path(), 640, 256).unwrap();
        let calib = read_object_calib(&tmp.path().join("calib/000000.txt")).unwrap();
        assert!((calib.baseline - BASELINE).abs() < 1e-9);
        let scan = read_scan(&tmp.path().join("velodyne/000000.bin")).unwrap();
        let lidar = project_to_depth(&scan, &calib, 640, 256, ProjectionOptions::default());
        let truth = DepthMap::from_vec(640, 256, truth).unwrap();
        let mut errs: Vec<f32> = Vec::new();
        for (l, t) in lidar.data.iter().zip(&truth.data) {
            if *l > 0.0 && *t > 0.0 {
                errs.push((l - t).abs() / t);
            }
        }
        errs.sort_by(f32::total_cmp);
        assert!(errs.len() > 2000, "{}", errs.len());
        // Rounding to pixels moves a point by at most half a pixel.
        assert!(
            errs[errs.len() / 2] < 0.01,
            "median relative {}",
            errs[errs.len() / 2]
        );
    }
}
