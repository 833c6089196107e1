//! Pseudo-LiDAR: depth map -> point cloud, in the rectified camera frame or
//! the LiDAR frame, and writers (KITTI `.bin`, binary PLY).

use serde::{Deserialize, Serialize};

use crate::camera::Calibration;
use crate::depth::DepthMap;
use crate::rgb::RgbImage;

/// The coordinate frame of a cloud.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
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
/// The transform is affine in depth along each pixel's ray, so each point is
/// `z * a + b` with `a`, `b` from a per-column and a per-row term: three
/// multiply-adds per point instead of two matrix products.
pub fn depth_to_cloud(
    depth: &DepthMap,
    calib: &Calibration,
    frame: Frame,
    max_depth: f32,
) -> PointCloud {
    let (w, h) = (depth.width, depth.height);
    // rect x = z * (u - cu + u*p23/z ...) : exact form x = z*ax(u) + bx(u)
    // with ax = (u - cu)/fu, bx = (u*p23 - p03)/fu, likewise y.
    let ax: Vec<f64> = (0..w).map(|u| (u as f64 - calib.cu) / calib.fu).collect();
    let bx: Vec<f64> = (0..w)
        .map(|u| (u as f64 * calib.p23 - calib.p03) / calib.fu)
        .collect();
    let m = match frame {
        Frame::Camera => crate::camera::identity(),
        Frame::Lidar => calib.rect_to_velo,
    };
    let mut cloud = PointCloud {
        frame,
        xyz: Vec::with_capacity(depth.count_valid()),
        pixel: Vec::with_capacity(depth.count_valid()),
    };
    for v in 0..h {
        let ay = (v as f64 - calib.cv) / calib.fv;
        let by = (v as f64 * calib.p23 - calib.p13) / calib.fv;
        // Per row, point = z * (A0 + A1 ax) + (B0 + B1 bx) for each output axis.
        let mut a0 = [0f64; 3];
        let mut a1 = [0f64; 3];
        let mut b0 = [0f64; 3];
        for i in 0..3 {
            a0[i] = m[i][1] * ay + m[i][2];
            a1[i] = m[i][0];
            b0[i] = m[i][1] * by + m[i][3];
        }
        let row = &depth.data[v * w..(v + 1) * w];
        for (u, &z) in row.iter().enumerate() {
            if !(z > 0.0 && z <= max_depth) {
                continue;
            }
            let z = z as f64;
            let (axu, bxu) = (ax[u], bx[u]);
            let p = [
                (z * (a0[0] + a1[0] * axu) + b0[0] + a1[0] * bxu) as f32,
                (z * (a0[1] + a1[1] * axu) + b0[1] + a1[1] * bxu) as f32,
                (z * (a0[2] + a1[2] * axu) + b0[2] + a1[2] * bxu) as f32,
            ];
            cloud.xyz.push(p);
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
