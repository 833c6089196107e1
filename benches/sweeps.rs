//! The frame's whole correction (`correction::correct_frame`, the path
//! every front end takes) on the reference frames, with the frame's own
//! sweep only and with its neighbouring sweeps (KITTI odometry sequences)
//! at several windows: median over frames of the median of three runs,
//! and the sweeps' landmark counts.
//! Run: `cargo bench --bench sweeps` (frames from `PLPP_KITTI` or
//! `../shared/kitti`, depth maps from `PLPP_REFERENCE` or
//! `../shared/reference`).

use std::path::PathBuf;
use std::time::Instant;

use plpp::correction::sweeps::SweepSettings;
use plpp::gdc::GdcOptions;
use plpp::lidar::BeamFilter;
use plpp::protocol::{load_frames, EvalFrame, Source, SweepSource};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// Per frame the median of three timed corrections (ms), and the median
/// number of landmarks the sweeps added.
fn time(frames: &[EvalFrame], opts: &GdcOptions) -> (f64, f64) {
    let mut per_frame = Vec::new();
    let mut added = Vec::new();
    for f in frames {
        let runs: Vec<f64> = (0..3)
            .map(|_| {
                let t = Instant::now();
                let c = f.correct(opts).expect("the reference frames correct");
                if let Some(s) = &c.sweeps {
                    added.push(s.added as f64);
                }
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        per_frame.push(median(runs));
    }
    (median(per_frame), median(added))
}

fn main() {
    let root = std::env::var("PLPP_KITTI")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from("../shared/kitti"));
    let refs = std::env::var("PLPP_REFERENCE")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from("../shared/reference"));
    let (kitti, sequences) = (root.join("odometry"), root.join("sequences"));
    let depth_dir = refs.join("psmnet_depth");
    if !(kitti.is_dir() && sequences.is_dir() && depth_dir.is_dir()) {
        println!(
            "SKIPPED: {}, {} or {} not found (set PLPP_KITTI / PLPP_REFERENCE)",
            kitti.display(),
            sequences.display(),
            depth_dir.display()
        );
        return;
    }
    let beams = BeamFilter::four_beam();
    let widest = 9;
    let frames = load_frames(&Source {
        kitti: &kitti,
        depth_dir: &depth_dir,
        std_dir: None,
        beams: &beams,
        sweeps: Some(SweepSource {
            sequences: &sequences,
            window: widest,
        }),
    })
    .expect("the reference frames load");
    println!(
        "correct_frame on {} frames, {} threads; medians over frames (each the median of 3 runs)",
        frames.len(),
        rayon::current_num_threads()
    );
    println!(
        "{:<36} {:>10} {:>12} {:>8}",
        "setting", "ms/frame", "added/frame", "x single"
    );
    let single = GdcOptions {
        sweeps: None,
        ..GdcOptions::default()
    };
    let (base, _) = time(&frames, &single);
    println!(
        "{:<36} {:>10.1} {:>12} {:>8.2}",
        "own sweep only", base, "-", 1.0
    );
    let default_window = SweepSettings::default().window;
    for (name, window, future) in [
        ("default window", default_window, true),
        ("default window, causal", default_window, false),
        ("window 4", 4, true),
    ] {
        let opts = GdcOptions {
            sweeps: Some(SweepSettings {
                window,
                future,
                ..SweepSettings::default()
            }),
            ..GdcOptions::default()
        };
        let (ms, added) = time(&frames, &opts);
        println!(
            "{:<36} {:>10.1} {:>12.0} {:>8.2}",
            format!(
                "{name} ({window}{})",
                if future { ", two-sided" } else { "" }
            ),
            ms,
            added,
            ms / base
        );
    }
}
