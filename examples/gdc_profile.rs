//! Runs one GDC setting over the reference frames many times, for a
//! profiler (`gdc::correct` alone, not the frame-level steps of
//! `correction::correct_frame`): `cargo run --release --example gdc_profile -- voxel|band|whole [reps] [threads] [tolerance]`.

use std::path::PathBuf;

use plpp::depth::DepthMap;
use plpp::gdc::{correct, GdcOptions};
use plpp::kitti::{read_object_calib, read_scan, Dataset};
use plpp::lidar::{project_to_depth, BeamFilter, ProjectionOptions};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let setting = args.get(1).map_or("voxel", String::as_str);
    let reps: usize = args.get(2).and_then(|r| r.parse().ok()).unwrap_or(5);
    let threads: Option<usize> = args.get(3).and_then(|r| r.parse().ok());
    let mut opts = match setting {
        "voxel" => GdcOptions {
            band: Some([-0.1, 3.0]),
            ..GdcOptions::default()
        },
        "band" => GdcOptions {
            band: Some([-0.1, 3.0]),
            voxel: None,
            ..GdcOptions::default()
        },
        "whole" => GdcOptions {
            band: None,
            voxel: None,
            ..GdcOptions::default()
        },
        other => panic!("unknown setting {other}"),
    };
    if let Some(t) = args.get(4).and_then(|r| r.parse().ok()) {
        opts.tolerance = t;
    }
    let ds = Dataset::new(PathBuf::from("../shared/kitti/odometry"));
    let mut files: Vec<PathBuf> = std::fs::read_dir("../shared/reference/psmnet_depth")
        .expect("reference maps")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    files.sort();
    let frames: Vec<_> = files
        .iter()
        .map(|f| {
            let id = f.file_stem().unwrap().to_str().unwrap().to_string();
            let p = ds.frame(&id);
            let depth = DepthMap::read(f).unwrap();
            let calib = read_object_calib(&p.calib).unwrap();
            let scan = BeamFilter::four_beam().apply(&read_scan(&p.velodyne).unwrap());
            let lm = project_to_depth(
                &scan,
                &calib,
                depth.width,
                depth.height,
                ProjectionOptions::default(),
            );
            (depth, calib, lm)
        })
        .collect();
    let mut pool = rayon::ThreadPoolBuilder::new();
    if let Some(t) = threads {
        pool = pool.num_threads(t);
    }
    let pool = pool.build().expect("thread pool");
    let mut sums = [0.0f64; 5];
    for _ in 0..reps {
        for (d, c, l) in &frames {
            let r = pool.install(|| correct(d, c, l, &opts).unwrap().diagnostics);
            sums[0] += r.ms_select;
            sums[1] += r.ms_graph;
            sums[2] += r.ms_solve;
            sums[3] += r.ms_total;
            sums[4] += r.iterations as f64;
        }
    }
    let n = (reps * frames.len()) as f64;
    println!(
        "mean ms: select {:.1} graph {:.1} solve {:.1} total {:.1}, iterations {:.1}",
        sums[0] / n,
        sums[1] / n,
        sums[2] / n,
        sums[3] / n,
        sums[4] / n
    );
}
