//! Which pixels become graph nodes: the region and elevation band of the
//! pseudo-LiDAR cloud, optional voxel sub-sampling, and the landmarks.

use std::collections::HashMap;

use super::options::GdcOptions;
use crate::camera::Calibration;
use crate::depth::DepthMap;

/// The graph's nodes and how every kept pixel maps onto them.
#[derive(Debug, Default)]
pub struct Nodes {
    /// Rectified-camera coordinates of each node (its representative pixel).
    pub xyz: Vec<[f32; 3]>,
    /// Stereo depth of each node.
    pub depth: Vec<f64>,
    /// The representative pixel of each node.
    pub pixel: Vec<u32>,
    /// LiDAR depth fixed at the node, if it is a landmark.
    pub landmark: Vec<Option<f64>>,
    /// Every kept pixel and the node it belongs to (itself without voxels).
    pub members: Vec<(u32, u32)>,
    /// Kept pixels with a LiDAR depth rejected by the gate.
    pub gated_out: usize,
    /// LiDAR pixels outside the kept set (not used).
    pub lidar_outside: usize,
}

impl Nodes {
    pub fn len(&self) -> usize {
        self.xyz.len()
    }

    pub fn is_empty(&self) -> bool {
        self.xyz.is_empty()
    }

    pub fn landmark_count(&self) -> usize {
        self.landmark.iter().filter(|l| l.is_some()).count()
    }
}

/// Whether LiDAR depth `g` is trusted against stereo depth `z`.
#[inline]
pub fn passes_gate(z: f64, g: f64, opts: &GdcOptions) -> bool {
    (z - g).abs() < opts.gate + (opts.gate_relative + opts.gate_quadratic * g) * g
}

/// Selects the nodes of the graph.
pub fn select_nodes(
    depth: &DepthMap,
    lidar: &DepthMap,
    calib: &Calibration,
    opts: &GdcOptions,
) -> Nodes {
    let r = &opts.region;
    let band = opts.band.map(|[lo, hi]| (lo, hi));
    let mut nodes = Nodes::default();
    let mut voxels: HashMap<(i32, i32, i32), u32> = HashMap::new();
    for v in 0..depth.height {
        for u in 0..depth.width {
            let i = v * depth.width + u;
            let z = depth.data[i];
            let g = lidar.data[i];
            let has_lidar = DepthMap::valid(g);
            let zf = z as f64;
            // One back-projection per pixel, used by the test and the node.
            let p = calib.image_to_rect(u as f64, v as f64, zf);
            let keep = DepthMap::valid(z)
                && zf > r.z[0]
                && zf < r.z[1]
                && p[0] >= r.x[0]
                && p[0] < r.x[1]
                && p[1] >= r.y[0]
                && p[1] < r.y[1]
                && band.is_none_or(|(lo, hi)| {
                    let norm = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                    let theta = (p[1] / norm).asin().to_degrees();
                    theta >= lo && theta < hi
                });
            if !keep {
                if has_lidar {
                    nodes.lidar_outside += 1;
                }
                continue;
            }
            let landmark = if has_lidar {
                if passes_gate(zf, g as f64, opts) {
                    Some(g as f64)
                } else {
                    nodes.gated_out += 1;
                    None
                }
            } else {
                None
            };
            let xyz = [p[0] as f32, p[1] as f32, p[2] as f32];
            let node = match opts.voxel {
                None => None,
                Some(s) => {
                    let key = (
                        (p[0] / s).floor() as i32,
                        (p[1] / s).floor() as i32,
                        (p[2] / s).floor() as i32,
                    );
                    voxels.get(&key).copied().map(|n| (n, key)).or_else(|| {
                        voxels.insert(key, nodes.xyz.len() as u32);
                        None
                    })
                }
            };
            match node {
                Some((n, _)) => {
                    let n_us = n as usize;
                    // A landmark pixel takes over as representative so that
                    // sub-sampling never discards LiDAR evidence.
                    if landmark.is_some() && nodes.landmark[n_us].is_none() {
                        nodes.xyz[n_us] = xyz;
                        nodes.depth[n_us] = zf;
                        nodes.pixel[n_us] = i as u32;
                        nodes.landmark[n_us] = landmark;
                    }
                    nodes.members.push((i as u32, n));
                }
                None => {
                    let n = nodes.xyz.len() as u32;
                    nodes.xyz.push(xyz);
                    nodes.depth.push(zf);
                    nodes.pixel.push(i as u32);
                    nodes.landmark.push(landmark);
                    nodes.members.push((i as u32, n));
                }
            }
        }
    }
    nodes
}
