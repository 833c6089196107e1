//! GDC speed on the reference frames: median over frames of the median of
//! three runs per frame, time per stage, a scaling curve, the exact k-NN
//! alone against kiddo, and peak memory. It times `gdc::correct` alone,
//! not the frame's whole correction (`correction::correct_frame`: the rig
//! estimate, other sweeps, the elevation bound), which `benches/sweeps.rs`
//! times.
//! Run: `cargo bench --bench gdc` (frames from `PLPP_KITTI` or
//! `../shared/kitti/odometry`, depth maps from `PLPP_REFERENCE` or
//! `../shared/reference/psmnet_depth`).

use std::num::NonZeroUsize;
use std::path::PathBuf;
use std::time::Instant;

use kiddo::dist::SquaredEuclidean;
use kiddo::kd_tree::KdTree;
use kiddo::leaf_strategy::FlatVec;
use kiddo::stem_strategy::Eytzinger;
use plpp::depth::DepthMap;
use plpp::gdc::{correct, kdtree, select, Diagnostics, GdcOptions, Mode};
use plpp::kitti::{read_object_calib, read_scan, Dataset};
use plpp::lidar::{project_to_depth, BeamFilter, ProjectionOptions};
use rayon::prelude::*;

struct Frame {
    depth: DepthMap,
    calib: plpp::camera::Calibration,
    landmarks: DepthMap,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    v[v.len() / 2]
}

fn load() -> Option<Vec<Frame>> {
    let kitti = std::env::var("PLPP_KITTI")
        .map(|p| PathBuf::from(p).join("odometry"))
        .unwrap_or_else(|_| PathBuf::from("../shared/kitti/odometry"));
    let refs = std::env::var("PLPP_REFERENCE")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from("../shared/reference/psmnet_depth"));
    let ds = Dataset::new(&kitti);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&refs)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    files.sort();
    let mut frames = Vec::new();
    for f in files {
        let id = f.file_stem()?.to_str()?.to_string();
        let paths = ds.frame(&id);
        let depth = DepthMap::read(&f).ok()?;
        let calib = read_object_calib(&paths.calib).ok()?;
        let scan = BeamFilter::four_beam().apply(&read_scan(&paths.velodyne).ok()?);
        let landmarks = project_to_depth(
            &scan,
            &calib,
            depth.width,
            depth.height,
            ProjectionOptions::default(),
        );
        frames.push(Frame {
            depth,
            calib,
            landmarks,
        });
    }
    Some(frames)
}

fn run(frames: &[Frame], opts: &GdcOptions) -> Vec<Diagnostics> {
    frames
        .iter()
        .map(|f| {
            let mut runs: Vec<Diagnostics> = (0..3)
                .map(|_| {
                    correct(&f.depth, &f.calib, &f.landmarks, opts)
                        .expect("valid options")
                        .diagnostics
                })
                .collect();
            runs.sort_by(|a, b| a.ms_total.total_cmp(&b.ms_total));
            runs.swap_remove(1)
        })
        .collect()
}

fn peak_rss_mb() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn main() {
    let Some(frames) = load() else {
        println!("SKIPPED: KITTI frames or reference depth maps not found (set PLPP_KITTI / PLPP_REFERENCE)");
        return;
    };
    let threads = rayon::current_num_threads();
    println!(
        "GDC on {} frames, {threads} threads; medians over frames (each the median of 3 runs)",
        frames.len()
    );
    println!(
        "{:<44} {:>7} {:>6} {:>7} {:>7} {:>7} {:>7} {:>8}",
        "setting", "points", "iters", "select", "graph", "weights", "solve", "total ms"
    );
    let paper_band = Some([-0.1, 3.0]);
    let settings: Vec<(&str, GdcOptions)> = vec![
        (
            "diffuse, paper band + 0.1 m voxels",
            GdcOptions {
                band: paper_band,
                ..GdcOptions::default()
            },
        ),
        (
            "diffuse, paper band, full resolution",
            GdcOptions {
                band: paper_band,
                voxel: None,
                ..GdcOptions::default()
            },
        ),
        ("diffuse, default settings", GdcOptions::default()),
        (
            "diffuse, whole image, full resolution",
            GdcOptions {
                band: None,
                voxel: None,
                ..GdcOptions::default()
            },
        ),
        (
            "paper, its settings (band, full resolution)",
            GdcOptions::paper(),
        ),
        (
            "paper, paper band + 0.1 m voxels",
            GdcOptions {
                voxel: Some(0.1),
                ..GdcOptions::paper()
            },
        ),
    ];
    for (name, opts) in &settings {
        let d = run(&frames, opts);
        let m = |f: fn(&Diagnostics) -> f64| median(d.iter().map(f).collect());
        println!(
            "{:<44} {:>7.0} {:>6.0} {:>7.1} {:>7.1} {:>7.1} {:>7.1} {:>8.1}",
            name,
            m(|x| x.points as f64),
            m(|x| x.iterations as f64),
            m(|x| x.ms_select),
            m(|x| x.ms_graph),
            m(|x| x.ms_weights),
            m(|x| x.ms_solve),
            m(|x| x.ms_total)
        );
    }
    println!("\nscaling (diffuse, whole image, voxel size varied): points -> median total ms");
    for voxel in [Some(0.8), Some(0.4), Some(0.2), Some(0.1), Some(0.05), None] {
        let opts = GdcOptions {
            band: None,
            voxel,
            mode: Mode::Diffuse,
            ..GdcOptions::default()
        };
        let d = run(&frames, &opts);
        println!(
            "  voxel {:>6}: {:>7.0} points  {:>7.1} ms",
            voxel.map_or("off".to_string(), |v| format!("{v} m")),
            median(d.iter().map(|x| x.points as f64).collect()),
            median(d.iter().map(|x| x.ms_total).collect())
        );
    }
    knn_comparison(&frames, threads);
    println!(
        "\npeak resident memory of this process: {:.0} MB (all frames loaded)",
        peak_rss_mb()
    );
}

type KiddoTree = KdTree<f32, u32, Eytzinger, FlatVec<f32, u32, 3, 32>, 3, 32>;

/// The same all-points 10-NN by kiddo's per-query search (tree built
/// once, queries in parallel), the way the graph was built before.
fn kiddo_knn(xyz: &[[f32; 3]], k: usize) -> Vec<u32> {
    let tree: KiddoTree = KdTree::new_from_slice(xyz).expect("finite points");
    let want = NonZeroUsize::new(k + 1).unwrap_or(NonZeroUsize::MIN);
    let mut out = vec![u32::MAX; xyz.len() * k];
    out.par_chunks_mut(k).enumerate().for_each(|(i, row)| {
        let found = tree
            .query(&xyz[i])
            .nearest_n::<SquaredEuclidean<f32>>(want)
            .execute();
        let mut near: Vec<(f32, u32)> = found
            .iter()
            .map(|nn| (nn.distance, nn.item))
            .filter(|&(_, j)| j as usize != i)
            .collect();
        near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for (slot, (_, j)) in row.iter_mut().zip(near) {
            *slot = j;
        }
    });
    out
}

/// Exact k-NN alone on the clouds of the paper band with 0.1 m voxels:
/// the leaf-batched search the graph uses against kiddo, both timed over
/// all frames (median of 5 passes), one thread and all threads.
fn knn_comparison(frames: &[Frame], threads: usize) {
    let opts = GdcOptions {
        band: Some([-0.1, 3.0]),
        ..GdcOptions::default()
    };
    let clouds: Vec<Vec<[f32; 3]>> = frames
        .iter()
        .map(|f| select::select_nodes(&f.depth, &f.landmarks, &f.calib, &opts).xyz)
        .collect();
    let points: usize = clouds.iter().map(Vec::len).sum();
    let mut agree = 0usize;
    for c in &clouds {
        let (a, b) = (kdtree::all_knn(c, 10), kiddo_knn(c, 10));
        agree += a.iter().zip(&b).filter(|(x, y)| x == y).count();
    }
    println!(
        "\nexact 10-NN alone, paper band + 0.1 m voxels ({} points a frame on average; slots equal to kiddo's: {:.4}%)",
        points / clouds.len().max(1),
        100.0 * agree as f64 / (10 * points).max(1) as f64
    );
    let time = |f: &dyn Fn(&[[f32; 3]]) -> Vec<u32>| {
        let mut passes: Vec<f64> = (0..5)
            .map(|_| {
                let t = Instant::now();
                for c in &clouds {
                    std::hint::black_box(f(c));
                }
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        passes.sort_by(f64::total_cmp);
        passes[2]
    };
    for t in [1, threads] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build()
            .expect("thread pool");
        let (ours, theirs) = pool.install(|| {
            (
                time(&|c| kdtree::all_knn(c, 10)),
                time(&|c| kiddo_knn(c, 10)),
            )
        });
        let per = |ms: f64| ms * 1e3 / points.max(1) as f64;
        let frames = clouds.len().max(1) as f64;
        println!(
            "  {t} thread(s): leaf-batched {:.2} ms a frame ({:.3} us a point), kiddo {:.2} ms a frame ({:.3} us a point)",
            ours / frames,
            per(ours),
            theirs / frames,
            per(theirs)
        );
    }
}
