//! Pseudo-LiDAR: depth map -> point cloud, in the rectified camera frame or
//! the LiDAR frame, and writers (KITTI `.bin`, binary PLY).

use serde::{Deserialize, Serialize};

use crate::camera::Calibration;
use crate::depth::DepthMap;
use crate::rgb::RgbImage;

/// The coordinate frame of a cloud.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Frame {
    /// Velodyne frame: x forward, y left, z up (what LiDAR detectors read).
    #[default]
    Lidar,
    /// Rectified camera frame: x right, y down, z forward.
    Camera,
}

/// Points with the pixel each came from (row-major index into the image).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    pub frame: Frame,
    pub xyz: Vec<[f32; 3]>,
    pub pixel: Vec<u32>,
}

impl PointCloud {
    pub fn len(&self) -> usize {
        self.xyz.len()
    }

    pub fn is_empty(&self) -> bool {
        self.xyz.is_empty()
    }

    /// Keeps the points at `indices` (sorted, in range).
    pub fn select(&self, indices: &[usize]) -> PointCloud {
        PointCloud {
            frame: self.frame,
            xyz: indices.iter().map(|&i| self.xyz[i]).collect(),
            pixel: indices.iter().map(|&i| self.pixel[i]).collect(),
        }
    }
}

/// Back-projects every pixel with a depth in `(0, max_depth]` into `frame`.
///
/// The transform is affine in depth along each pixel's ray: with `M` the
/// camera-to-frame transform, point = `z * (r_k(v) + c_k(u)) + (s_k(v) +
/// d_k(u))` per axis k, where the column terms `c`, `d` and the row terms
/// `r`, `s` are computed once (f64) and each point costs three
/// multiply-adds (f32, ample for metres at 80 m).
pub fn depth_to_cloud(
    depth: &DepthMap,
    calib: &Calibration,
    frame: Frame,
    max_depth: f32,
) -> PointCloud {
    let (w, h) = (depth.width, depth.height);
    let m = match frame {
        Frame::Camera => crate::camera::identity(),
        Frame::Lidar => calib.rect_to_velo,
    };
    // Rectified x = z * ax(u) + bx(u), y = z * ay(v) + by(v) (exact inverse
    // of P2, see camera.rs).
    let mut col_c = vec![[0f32; 3]; w];
    let mut col_d = vec![[0f32; 3]; w];
    for u in 0..w {
        let ax = (u as f64 - calib.cu) / calib.fu;
        let bx = (u as f64 * calib.p23 - calib.p03) / calib.fu;
        for k in 0..3 {
            col_c[u][k] = (m[k][0] * ax) as f32;
            col_d[u][k] = (m[k][0] * bx) as f32;
        }
    }
    let n = depth
        .data
        .iter()
        .filter(|&&z| z > 0.0 && z <= max_depth)
        .count();
    let mut cloud = PointCloud {
        frame,
        xyz: Vec::with_capacity(n),
        pixel: Vec::with_capacity(n),
    };
    for v in 0..h {
        let ay = (v as f64 - calib.cv) / calib.fv;
        let by = (v as f64 * calib.p23 - calib.p13) / calib.fv;
        let mut r = [0f32; 3];
        let mut s = [0f32; 3];
        for k in 0..3 {
            r[k] = (m[k][1] * ay + m[k][2]) as f32;
            s[k] = (m[k][1] * by + m[k][3]) as f32;
        }
        let row = &depth.data[v * w..(v + 1) * w];
        for (u, ((&z, c), d)) in row.iter().zip(&col_c).zip(&col_d).enumerate() {
            if !(z > 0.0 && z <= max_depth) {
                continue;
            }
            cloud.xyz.push([
                z * (r[0] + c[0]) + (s[0] + d[0]),
                z * (r[1] + c[1]) + (s[1] + d[1]),
                z * (r[2] + c[2]) + (s[2] + d[2]),
            ]);
            cloud.pixel.push((v * w + u) as u32);
        }
    }
    cloud
}

/// KITTI `.bin` (x, y, z, reflectance); pseudo-LiDAR has no reflectance, so
/// it is written as 1.0, as the Pseudo-LiDAR code does.
pub fn to_kitti_bin(cloud: &PointCloud) -> Vec<u8> {
    let mut out = Vec::with_capacity(cloud.len() * 16);
    for p in &cloud.xyz {
        for v in [p[0], p[1], p[2], 1.0] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

/// Binary little-endian PLY, coloured from `colour` (the left image) if given.
pub fn to_ply(cloud: &PointCloud, colour: Option<&RgbImage>) -> Vec<u8> {
    let mut header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment plpp pseudo-LiDAR, {} frame\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\n",
        match cloud.frame {
            Frame::Lidar => "lidar",
            Frame::Camera => "camera",
        },
        cloud.len()
    );
    if colour.is_some() {
        header.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    }
    header.push_str("end_header\n");
    let stride = 12 + if colour.is_some() { 3 } else { 0 };
    let mut out = Vec::with_capacity(header.len() + cloud.len() * stride);
    out.extend_from_slice(header.as_bytes());
    for (p, &pix) in cloud.xyz.iter().zip(&cloud.pixel) {
        for v in p {
            out.extend_from_slice(&v.to_le_bytes());
        }
        if let Some(img) = colour {
            let pix = pix as usize;
            let i = 3 * pix;
            if i + 2 < img.data.len() {
                out.extend_from_slice(&img.data[i..i + 3]);
            } else {
                out.extend_from_slice(&[0, 0, 0]);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::tests::object_calib;

    #[test]
    fn cloud_matches_per_pixel_projection() {
        let c = object_calib();
        let mut d = DepthMap::zeros(40, 30);
        for (i, v) in d.data.iter_mut().enumerate() {
            *v = if i % 7 == 0 {
                0.0
            } else {
                2.0 + (i % 13) as f32 * 3.7
            };
        }
        d.data[5] = 100.0; // beyond max depth
        for frame in [Frame::Camera, Frame::Lidar] {
            let cloud = depth_to_cloud(&d, &c, frame, 90.0);
            assert_eq!(cloud.len(), d.count_valid() - 1);
            for (p, &pix) in cloud.xyz.iter().zip(&cloud.pixel) {
                let (u, v) = (pix as usize % 40, pix as usize / 40);
                let z = d.get(u, v) as f64;
                let mut q = c.image_to_rect(u as f64, v as f64, z);
                if frame == Frame::Lidar {
                    q = c.rect_to_velo(q);
                }
                for k in 0..3 {
                    assert!((p[k] as f64 - q[k]).abs() < 1e-4, "{p:?} vs {q:?}");
                }
            }
        }
    }

    #[test]
    fn writers_have_expected_sizes() {
        let cloud = PointCloud {
            frame: Frame::Lidar,
            xyz: vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]],
            pixel: vec![0, 1],
        };
        let bin = to_kitti_bin(&cloud);
        assert_eq!(bin.len(), 32);
        assert_eq!(f32::from_le_bytes(bin[12..16].try_into().unwrap()), 1.0);
        let img = RgbImage::from_raw("left", 2, 1, vec![1, 2, 3, 4, 5, 6]).unwrap();
        let ply = to_ply(&cloud, Some(&img));
        let text = String::from_utf8_lossy(&ply);
        let end = text.find("end_header\n").unwrap() + "end_header\n".len();
        assert!(text.contains("element vertex 2") && text.contains("property uchar red"));
        assert_eq!(ply.len() - end, 2 * 15);
        assert_eq!(&ply[end + 12..end + 15], &[1, 2, 3]);
    }
}
