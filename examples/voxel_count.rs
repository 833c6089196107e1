//! How many graph nodes "band + 0.1 m voxels" gives on the reference maps,
//! two ways: ours (one node per voxel of the band's pixels) and the
//! published code's order (one randomly chosen pixel per voxel of the whole
//! region, kept only if that pixel is in the band), with a seeded shuffle.
//! Run: `cargo run --release --example voxel_count`.

use std::collections::HashMap;

use plpp::depth::DepthMap;
use plpp::gdc::{select, GdcOptions};
use plpp::kitti::read_object_calib;

fn median(mut v: Vec<usize>) -> usize {
    v.sort_unstable();
    v.get(v.len() / 2).copied().unwrap_or(0)
}

fn main() {
    let dir = std::path::Path::new("../shared/reference/psmnet_depth");
    let Ok(files) = plpp::protocol::depth_maps(dir) else {
        println!("SKIPPED: {} not found", dir.display());
        return;
    };
    let opts = GdcOptions {
        band: Some([-0.1, 3.0]),
        ..GdcOptions::default()
    };
    let (lo, hi) = ((-0.1f64).to_radians().sin(), 3.0f64.to_radians().sin());
    let r = &opts.region;
    let (mut ours, mut published) = (Vec::new(), Vec::new());
    for f in &files {
        let id = f.file_stem().and_then(|s| s.to_str()).unwrap_or_default();
        let depth = DepthMap::read(f).expect("depth map");
        let calib = read_object_calib(format!("../shared/kitti/odometry/calib/{id}.txt").as_ref())
            .expect("calib");
        let none = DepthMap::zeros(depth.width, depth.height);
        ours.push(select::select_nodes(&depth, &none, &calib, &opts).len());

        // Region pixels with their voxel and band membership.
        let mut region = Vec::new();
        for (i, &z) in depth.data.iter().enumerate() {
            let (u, v) = ((i % depth.width) as f64, (i / depth.width) as f64);
            let p = calib.image_to_rect(u, v, z as f64);
            let inside = DepthMap::valid(z)
                && p[2] > r.z[0]
                && p[2] < r.z[1]
                && p[0] >= r.x[0]
                && p[0] < r.x[1]
                && p[1] >= r.y[0]
                && p[1] < r.y[1];
            if inside {
                let s = p[1] / (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                let key = (
                    (p[0] / 0.1).floor() as i32,
                    (p[1] / 0.1).floor() as i32,
                    (p[2] / 0.1).floor() as i32,
                );
                region.push((key, s >= lo && s < hi));
            }
        }
        // A seeded Fisher-Yates shuffle stands for numpy's permutation; the
        // last pixel written into a voxel wins, as with numpy's fancy
        // assignment.
        let mut state = 0x9e37_79b9_7f4a_7c15u64 ^ id.parse::<u64>().unwrap_or(0);
        for i in (1..region.len()).rev() {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            region.swap(i, (state >> 33) as usize % (i + 1));
        }
        let mut chosen: HashMap<(i32, i32, i32), bool> = HashMap::new();
        for &(key, in_band) in &region {
            chosen.insert(key, in_band);
        }
        published.push(chosen.values().filter(|&&b| b).count());
    }
    println!(
        "{} frames, median nodes a frame: ours (voxels of the band's pixels) {}, published order (a random pixel per region voxel, then the band) {}",
        files.len(),
        median(ours),
        median(published)
    );
}
