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

/// Whether any pixel of row `v` with a depth above `z_lo` can have an
/// elevation sine in `[lo, hi)`. A pixel back-projects to `z d + delta`,
/// with `d = ((u - cu) / fu, (v - cv) / fv, 1)` and a small offset `delta`
/// from the camera-2 terms of `P2`; the sine `y / |p|` is monotone in `z`
/// between `z_lo` and infinity, so bounding it at both ends, with the
/// extremes of `|d|` and `|delta|` over the row, bounds it for every
/// pixel. The band covers a few dozen of KITTI's 375 rows, so most rows
/// are rejected without touching their pixels.
fn row_may_meet_band(
    calib: &Calibration,
    width: usize,
    v: usize,
    z_lo: f64,
    lo: f64,
    hi: f64,
) -> bool {
    let z = z_lo.max(1e-3);
    let ty = (v as f64 - calib.cv) / calib.fv;
    let dy = ((v as f64 * calib.p23 - calib.p13) / calib.fv).abs();
    let (mut d_min, mut d_max, mut delta) = (f64::INFINITY, 0.0f64, 0.0f64);
    // |d| and |delta| are convex in u: the extremes are at the row's ends
    // and, for the minimum of |d|, at the principal point.
    let ends = [0.0, (width.max(1) - 1) as f64];
    for u in ends {
        let tx = (u - calib.cu) / calib.fu;
        let d = (tx * tx + ty * ty + 1.0).sqrt();
        let dx = (u * calib.p23 - calib.p03) / calib.fu;
        d_max = d_max.max(d);
        d_min = d_min.min(d);
        delta = delta.max((dx * dx + dy * dy).sqrt());
    }
    if calib.cu > ends[0] && calib.cu < ends[1] {
        d_min = d_min.min((ty * ty + 1.0).sqrt());
    }
    // With y in [z ty - dy, z ty + dy] and |p| in [z |d| - delta, z |d| +
    // delta], a bound on y / |p| for a fixed z divides the y bound by the
    // largest norm when it is positive and by the smallest when negative;
    // as a function of z it is monotone, so its extremes over [z_lo, inf)
    // are at z_lo and in the limit.
    let smallest_norm = z * d_min - delta;
    // The lowest sine of a row whose rays have slope `ty`; mirroring the row
    // (y -> -y) turns the highest sine into minus the lowest.
    let lowest_for = |ty: f64| {
        let y = z * ty - dy;
        let near = if y >= 0.0 {
            y / (z * d_max + delta)
        } else if smallest_norm > 0.0 {
            y / smallest_norm
        } else {
            f64::NEG_INFINITY
        };
        near.min(ty / if ty >= 0.0 { d_max } else { d_min })
    };
    let (lowest, highest) = (lowest_for(ty), -lowest_for(-ty));
    lowest < hi && highest >= lo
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
    /// With voxels: the block's voxels in order of their first pixel, and
    /// the local voxel of each kept pixel.
    voxels: Vec<LocalVoxel>,
    voxel_of: Vec<u32>,
}

type VoxelKey = (i32, i32, i32);

/// A voxel as one block of rows sees it (indices into the block's `kept`).
struct LocalVoxel {
    key: VoxelKey,
    first: u32,
    first_landmark: Option<u32>,
}

fn voxel_key(p: &[f64; 3], s: f64) -> VoxelKey {
    (
        (p[0] / s).floor() as i32,
        (p[1] / s).floor() as i32,
        (p[2] / s).floor() as i32,
    )
}

/// Groups a block's kept pixels by voxel, in parallel with the other
/// blocks; the merge then looks up each block's voxels once instead of
/// every pixel.
fn group_block(block: &mut RowBlock, s: f64) {
    let mut local: HashMap<VoxelKey, u32, FixedState> =
        HashMap::with_capacity_and_hasher(block.kept.len(), FixedState::default());
    let mut last: Option<(VoxelKey, u32)> = None;
    block.voxel_of.reserve(block.kept.len());
    for (k, kept) in block.kept.iter().enumerate() {
        let key = voxel_key(&kept.xyz, s);
        // Neighbouring pixels of a row often share a voxel at short range:
        // the previous pixel's voxel is checked first.
        let v = match last {
            Some((lk, v)) if lk == key => v,
            _ => {
                let next = block.voxels.len() as u32;
                let v = *local.entry(key).or_insert(next);
                if v == next {
                    block.voxels.push(LocalVoxel {
                        key,
                        first: k as u32,
                        first_landmark: None,
                    });
                }
                v
            }
        };
        last = Some((key, v));
        let voxel = &mut block.voxels[v as usize];
        if kept.landmark.is_some() && voxel.first_landmark.is_none() {
            voxel.first_landmark = Some(k as u32);
        }
        block.voxel_of.push(v);
    }
}

/// Rows per parallel task.
const ROWS_PER_TASK: usize = 16;

/// Selects the nodes of the graph. The per-pixel test (back-projection,
/// region, band, gate) and the grouping of a block's pixels by voxel run
/// in parallel over blocks of rows; a merge over the blocks in scan order
/// then numbers the nodes by first pixel, so numbering and representatives
/// are the same for any thread count.
pub fn select_nodes(
    depth: &DepthMap,
    lidar: &DepthMap,
    calib: &Calibration,
    opts: &GdcOptions,
) -> Nodes {
    // theta = asin(y / |p|) is monotone in y / |p|, so the band test
    // compares sines instead of taking an arcsine per pixel.
    let band = opts
        .band
        .map(|[lo, hi]| (lo.to_radians().sin(), hi.to_radians().sin()));
    let width = depth.width;
    let row_in_band = |v: usize| {
        band.is_none_or(|(lo, hi)| row_may_meet_band(calib, width, v, opts.region.z[0], lo, hi))
    };
    let row_starts: Vec<usize> = (0..depth.height).step_by(ROWS_PER_TASK).collect();
    let blocks: Vec<RowBlock> = row_starts
        .par_iter()
        .map(|&v0| select_rows(v0, depth, lidar, calib, opts, band, &row_in_band))
        .collect();

    merge_blocks(blocks, opts)
}

/// The kept pixels of rows `v0..v0 + ROWS_PER_TASK`: the per-pixel test
/// (back-projection, region, band, gate), then, with voxels, the grouping
/// of the block's pixels by voxel.
fn select_rows(
    v0: usize,
    depth: &DepthMap,
    lidar: &DepthMap,
    calib: &Calibration,
    opts: &GdcOptions,
    band: Option<(f64, f64)>,
    row_in_band: &(dyn Fn(usize) -> bool + Sync),
) -> RowBlock {
    let r = &opts.region;
    let width = depth.width;
    let mut block = RowBlock::default();
    for v in v0..(v0 + ROWS_PER_TASK).min(depth.height) {
        if !row_in_band(v) {
            let row = &lidar.data[v * width..(v + 1) * width];
            block.lidar_outside += row.iter().filter(|&&g| DepthMap::valid(g)).count();
            continue;
        }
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
    if let Some(s) = opts.voxel {
        group_block(&mut block, s);
    }
    block
}

/// Numbers the nodes over the blocks in scan order, each voxel by its
/// first pixel, so that numbering and representatives do not depend on
/// how the rows were split among threads.
fn merge_blocks(blocks: Vec<RowBlock>, opts: &GdcOptions) -> Nodes {
    let kept_total: usize = blocks.iter().map(|b| b.kept.len()).sum();
    let mut nodes = Nodes {
        members: Vec::with_capacity(kept_total),
        ..Nodes::default()
    };
    // Sized for the worst case (every kept pixel its own voxel): growing
    // the table rehashed it several times a frame.
    let mut voxels: HashMap<VoxelKey, u32, FixedState> = HashMap::with_capacity_and_hasher(
        if opts.voxel.is_some() { kept_total } else { 0 },
        FixedState::default(),
    );
    let push = |nodes: &mut Nodes, k: &Kept| {
        nodes
            .xyz
            .push([k.xyz[0] as f32, k.xyz[1] as f32, k.xyz[2] as f32]);
        nodes.depth.push(k.xyz[2]);
        nodes.pixel.push(k.pixel);
        nodes.landmark.push(k.landmark);
        (nodes.xyz.len() - 1) as u32
    };
    let mut node_of_voxel = Vec::new();
    for block in blocks {
        nodes.gated_out += block.gated_out;
        nodes.lidar_outside += block.lidar_outside;
        if opts.voxel.is_none() {
            for k in &block.kept {
                let n = push(&mut nodes, k);
                nodes.members.push((k.pixel, n));
            }
            continue;
        }
        // Blocks in scan order and each block's voxels by first pixel: a
        // voxel's node is numbered by its first pixel, and its first
        // landmark pixel, if any, becomes its representative so that
        // sub-sampling never discards LiDAR evidence.
        node_of_voxel.clear();
        for v in &block.voxels {
            let n = match voxels.get(&v.key) {
                Some(&n) => {
                    let nu = n as usize;
                    if let (Some(l), None) = (v.first_landmark, nodes.landmark[nu]) {
                        let k = &block.kept[l as usize];
                        nodes.xyz[nu] = [k.xyz[0] as f32, k.xyz[1] as f32, k.xyz[2] as f32];
                        nodes.depth[nu] = k.xyz[2];
                        nodes.pixel[nu] = k.pixel;
                        nodes.landmark[nu] = k.landmark;
                    }
                    n
                }
                None => {
                    let rep = v.first_landmark.unwrap_or(v.first);
                    let n = push(&mut nodes, &block.kept[rep as usize]);
                    voxels.insert(v.key, n);
                    n
                }
            };
            node_of_voxel.push(n);
        }
        for (k, &v) in block.kept.iter().zip(&block.voxel_of) {
            nodes.members.push((k.pixel, node_of_voxel[v as usize]));
        }
    }
    nodes
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every pixel whose back-projection lies in the band belongs to a row
    /// the row test keeps, for random pixels and depths, on KITTI's camera
    /// and on one with large offset terms.
    #[test]
    fn row_test_never_drops_a_pixel_in_the_band() {
        let kitti = crate::camera::tests::object_calib();
        let mut skewed = kitti.clone();
        skewed.p03 = -400.0;
        skewed.p13 = 30.0;
        skewed.p23 = 0.4;
        let mut rng = crate::gdc::test_rng::Lcg::new(7);
        let mut next = || rng.f64();
        let (width, height) = (1242usize, 375usize);
        for calib in [&kitti, &skewed] {
            for &(lo_deg, hi_deg, z_lo) in &[
                (-0.1, 3.0, 1.0),
                (-1.0, 6.0, 0.5),
                (-8.0, -2.0, 1.0),
                (2.0, 20.0, 0.1),
            ] {
                let (lo, hi) = (f64::sin(lo_deg * 0.0174533), f64::sin(hi_deg * 0.0174533));
                let kept: Vec<bool> = (0..height)
                    .map(|v| row_may_meet_band(calib, width, v, z_lo, lo, hi))
                    .collect();
                assert!(
                    kept.iter().filter(|&&k| k).count() < height,
                    "{lo_deg}..{hi_deg}"
                );
                let mut inside = 0;
                for _ in 0..200_000 {
                    let u = (next() * width as f64) as usize;
                    let v = (next() * height as f64) as usize;
                    let z = z_lo + (80.0 - z_lo) * next().powi(3);
                    let p = calib.image_to_rect(u as f64, v as f64, z);
                    let sine = p[1] / (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                    if sine >= lo && sine < hi {
                        inside += 1;
                        assert!(kept[v], "row {v} dropped: u {u} z {z} sine {sine}");
                    }
                }
                assert!(inside > 100, "{inside}");
            }
        }
    }
}
