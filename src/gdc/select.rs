//! Which pixels become graph nodes: the region and elevation band of the
//! pseudo-LiDAR cloud, optional voxel sub-sampling, and the landmarks.

use std::collections::HashMap;

use foldhash::fast::FixedState;
use rayon::prelude::*;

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

/// A kept pixel, from the parallel per-pixel pass.
struct Kept {
    pixel: u32,
    xyz: [f64; 3],
    landmark: Option<f64>,
}

/// Per-pixel results of one block of rows, in scan order.
#[derive(Default)]
struct RowBlock {
    kept: Vec<Kept>,
    gated_out: usize,
    lidar_outside: usize,
}

/// Rows per parallel task.
const ROWS_PER_TASK: usize = 16;

/// Selects the nodes of the graph. The per-pixel test (back-projection,
/// region, band, gate) runs in parallel over rows; voxel assignment then
/// runs once over the kept pixels in scan order, so node numbering (by
/// first pixel) is the same for any thread count.
pub fn select_nodes(
    depth: &DepthMap,
    lidar: &DepthMap,
    calib: &Calibration,
    opts: &GdcOptions,
) -> Nodes {
    let r = &opts.region;
    // theta = asin(y / |p|) is monotone in y / |p|, so the band test
    // compares sines instead of taking an arcsine per pixel.
    let band = opts
        .band
        .map(|[lo, hi]| (lo.to_radians().sin(), hi.to_radians().sin()));
    let width = depth.width;
    let row_starts: Vec<usize> = (0..depth.height).step_by(ROWS_PER_TASK).collect();
    let blocks: Vec<RowBlock> = row_starts
        .par_iter()
        .map(|&v0| {
            let mut block = RowBlock::default();
            for v in v0..(v0 + ROWS_PER_TASK).min(depth.height) {
                for u in 0..width {
                    let i = v * width + u;
                    let z = depth.data[i];
                    let g = lidar.data[i];
                    let has_lidar = DepthMap::valid(g);
                    let zf = z as f64;
                    let p = calib.image_to_rect(u as f64, v as f64, zf);
                    let keep = DepthMap::valid(z)
                        && zf > r.z[0]
                        && zf < r.z[1]
                        && p[0] >= r.x[0]
                        && p[0] < r.x[1]
                        && p[1] >= r.y[0]
                        && p[1] < r.y[1]
                        && band.is_none_or(|(lo, hi)| {
                            let s = p[1] / (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                            s >= lo && s < hi
                        });
                    if !keep {
                        if has_lidar {
                            block.lidar_outside += 1;
                        }
                        continue;
                    }
                    let landmark = if has_lidar {
                        if passes_gate(zf, g as f64, opts) {
                            Some(g as f64)
                        } else {
                            block.gated_out += 1;
                            None
                        }
                    } else {
                        None
                    };
                    block.kept.push(Kept {
                        pixel: i as u32,
                        xyz: p,
                        landmark,
                    });
                }
            }
            block
        })
        .collect();

    let kept_total: usize = blocks.iter().map(|b| b.kept.len()).sum();
    let mut nodes = Nodes {
        members: Vec::with_capacity(kept_total),
        ..Nodes::default()
    };
    let mut voxels: HashMap<(i32, i32, i32), u32, FixedState> = HashMap::default();
    for block in blocks {
        nodes.gated_out += block.gated_out;
        nodes.lidar_outside += block.lidar_outside;
        for Kept {
            pixel,
            xyz: p,
            landmark,
        } in block.kept
        {
            let xyz = [p[0] as f32, p[1] as f32, p[2] as f32];
            let zf = p[2];
            let existing = opts.voxel.and_then(|s| {
                let key = (
                    (p[0] / s).floor() as i32,
                    (p[1] / s).floor() as i32,
                    (p[2] / s).floor() as i32,
                );
                let next = nodes.xyz.len() as u32;
                let n = *voxels.entry(key).or_insert(next);
                (n != next).then_some(n)
            });
            match existing {
                Some(n) => {
                    let n_us = n as usize;
                    // A landmark pixel takes over as representative so that
                    // sub-sampling never discards LiDAR evidence.
                    if landmark.is_some() && nodes.landmark[n_us].is_none() {
                        nodes.xyz[n_us] = xyz;
                        nodes.depth[n_us] = zf;
                        nodes.pixel[n_us] = pixel;
                        nodes.landmark[n_us] = landmark;
                    }
                    nodes.members.push((pixel, n));
                }
                None => {
                    let n = nodes.xyz.len() as u32;
                    nodes.xyz.push(xyz);
                    nodes.depth.push(zf);
                    nodes.pixel.push(pixel);
                    nodes.landmark.push(landmark);
                    nodes.members.push((pixel, n));
                }
            }
        }
    }
    nodes
}
