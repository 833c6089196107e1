//! The frame's whole correction (`correction::correct_frame`, the path
//! every front end takes) on the reference frames, with the frame's own
//! sweep only and with its neighbouring sweeps (KITTI odometry sequences)
//! at several windows: median over frames of the median of three runs,
//! and the sweeps' landmark counts.
//! Run: `cargo bench --bench sweeps` (frames from `PLPP_KITTI` or
//! `../shared/kitti`, depth maps from `PLPP_REFERENCE` or
//! `../shared/reference`).

use std::time::Instant;

use plpp::correction::sweeps::SweepSettings;
use plpp::gdc::GdcOptions;
use plpp::protocol::EvalFrame;

#[path = "support/reference_frames.rs"]
mod reference_frames;
use reference_frames::median;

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
    let widest = 9;
    let Some(frames) = reference_frames::load(widest) else {
        return;
    };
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
