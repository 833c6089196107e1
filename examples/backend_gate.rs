//! The accuracy gate and model timings of the stereo backends, on the
//! public KITTI frames: every frame through ONNX Runtime fp32 and through
//! OpenVINO (alternating, one process, the same model file), then per 10 m
//! bin the median absolute error against the projected 64-beam scan for
//! each backend, the relative change, the depth maps' relative difference,
//! and the model time per frame (the first frame of each backend counted
//! apart: it includes one-off set-up). For a contract-2 model the same
//! table follows for the depth from the mode-centred disparity
//! (`depth_mode`), and the backends' difference of `disparity_std`.
//!
//! `cargo run --release --example backend_gate -- [KITTI_ODOMETRY_DIR] [MODEL] [PRECISION] [MAX_FRAMES] [OPENVINO_MODEL]`
//! (defaults: ../shared/kitti/odometry, the default model, bf16, all, and
//! for OpenVINO the file the backend itself picks for MODEL: a variant
//! named by the model's metadata, else MODEL). An OPENVINO_MODEL measures
//! a candidate variant against MODEL on ONNX Runtime.

use std::path::PathBuf;
use std::time::Instant;

use plpp::kitti::{read_object_calib, read_scan, Dataset};
use plpp::lidar::{project_to_depth, ProjectionOptions};
use plpp::rgb::RgbImage;
use plpp::stats::{RangeStats, StatsAccumulator};
use plpp::stereo::{resolve_model_path, BackendChoice, BackendFlags, Precision, StereoPair};

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Median and 99th percentile of `v` (sorted in place).
fn median_p99(v: &mut [f64]) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[v.len() * 99 / 100])
}

fn print_table(what: &str, a: &RangeStats, b: &RangeStats) {
    println!("{what}:");
    println!("| range (m) | pixels | ORT fp32 median (m) | OpenVINO median (m) | change |");
    println!("| --- | --- | --- | --- | --- |");
    for (x, y) in a.bins.iter().zip(&b.bins) {
        let (mx, my) = (x.median.unwrap_or(f64::NAN), y.median.unwrap_or(f64::NAN));
        println!(
            "| {}-{} | {} | {mx:.3} | {my:.3} | {:+.2}% |",
            x.lo,
            x.hi,
            x.count,
            100.0 * (my - mx) / mx
        );
    }
}

/// Per output (depth, depth_mode): one accumulator a backend, and the
/// relative differences of the maps.
struct Compared {
    acc: [StatsAccumulator; 2],
    rel: Vec<f64>,
}

impl Compared {
    fn new() -> Self {
        Compared {
            acc: [
                StatsAccumulator::with_default_edges(),
                StatsAccumulator::with_default_edges(),
            ],
            rel: Vec::new(),
        }
    }

    fn add(
        &mut self,
        maps: [&plpp::depth::DepthMap; 2],
        lidar: &plpp::depth::DepthMap,
    ) -> anyhow::Result<()> {
        for (acc, m) in self.acc.iter_mut().zip(maps) {
            acc.add_maps(m, lidar, None)?;
        }
        for (a, b) in maps[1].data.iter().zip(&maps[0].data) {
            if *b > 0.0 {
                self.rel.push(((a - b) / b).abs() as f64);
            }
        }
        Ok(())
    }

    fn print(mut self, what: &str) {
        let [a, b] = self.acc.each_ref().map(StatsAccumulator::finish);
        print_table(what, &a, &b);
        let (med, p99) = median_p99(&mut self.rel);
        println!("{what}: relative difference: median {med:.2e}, 99th percentile {p99:.2e}");
    }
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let dir = PathBuf::from(
        args.get(1)
            .map_or("../shared/kitti/odometry", String::as_str),
    );
    let model = resolve_model_path(args.get(2).filter(|s| !s.is_empty()).map(PathBuf::from));
    let precision = match args.get(3).map(String::as_str) {
        Some("f32") => Precision::F32,
        _ => Precision::Bf16,
    };
    let max: usize = args
        .get(4)
        .and_then(|s| s.parse().ok())
        .unwrap_or(usize::MAX);
    let ort = BackendFlags {
        backend: BackendChoice::Ort,
        ..BackendFlags::default()
    };
    let ov = BackendFlags {
        backend: BackendChoice::Openvino,
        precision: Some(precision),
        ..BackendFlags::default()
    };
    let ov_model = args
        .get(5)
        .filter(|s| !s.is_empty())
        .map_or_else(|| model.clone(), PathBuf::from);
    let mut backends = [ort.load(&model)?, ov.load(&ov_model)?];
    let ds = Dataset::new(&dir);
    let ids: Vec<String> = ds.frame_ids()?.into_iter().take(max).collect();
    let mut depth = Compared::new();
    let mut mode = Compared::new();
    let mut std_diff = Vec::new();
    let mut times: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
    for id in &ids {
        let f = ds.frame(id);
        let (left, right) = (RgbImage::read(&f.left)?, RgbImage::read(&f.right)?);
        let calib = read_object_calib(&f.calib)?;
        let lidar = project_to_depth(
            &read_scan(&f.velodyne)?,
            &calib,
            left.width,
            left.height,
            ProjectionOptions::default(),
        );
        let pair = StereoPair {
            left: &left,
            right: &right,
            fb: calib.fb() as f32,
        };
        let mut outs = Vec::new();
        for (b, backend) in backends.iter_mut().enumerate() {
            let t0 = Instant::now();
            let o = backend.infer_outputs(&[pair], &|| false)?.remove(0);
            times[b].push(t0.elapsed().as_secs_f64());
            outs.push(o);
        }
        depth.add([&outs[0].depth, &outs[1].depth], &lidar)?;
        if let (Some(m0), Some(m1)) = (&outs[0].depth_mode, &outs[1].depth_mode) {
            mode.add([m0, m1], &lidar)?;
        }
        if let (Some(s0), Some(s1)) = (&outs[0].disparity_std, &outs[1].disparity_std) {
            std_diff.extend(
                s0.data
                    .iter()
                    .zip(&s1.data)
                    .map(|(a, b)| (a - b).abs() as f64),
            );
        }
        eprintln!(
            "{id}: ort {:.2} s, openvino {:.2} s",
            times[0].last().unwrap_or(&0.0),
            times[1].last().unwrap_or(&0.0)
        );
    }
    println!(
        "{} frames, OpenVINO {precision:?} (running {}) against ONNX Runtime fp32 (running {})",
        ids.len(),
        backends[1].backend().model_file,
        backends[0].backend().model_file
    );
    depth.print("depth");
    if !mode.rel.is_empty() {
        mode.print("depth_mode");
        let (med, p99) = median_p99(&mut std_diff);
        println!(
            "disparity_std: absolute difference (px): median {med:.2e}, 99th percentile {p99:.2e}"
        );
    }
    for (b, name) in ["ort fp32", "openvino"].iter().enumerate() {
        let first = times[b][0];
        let mut rest = times[b][1..].to_vec();
        if !rest.is_empty() {
            let (lo, hi) = (
                rest.iter().cloned().fold(f64::MAX, f64::min),
                rest.iter().cloned().fold(0.0, f64::max),
            );
            println!(
                "{name}: model time first frame {first:.2} s, then median {:.2} s (min {lo:.2}, max {hi:.2}) over {} frames",
                median(&mut rest),
                times[b].len() - 1
            );
        }
    }
    Ok(())
}
