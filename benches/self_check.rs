//! The self-check's cost against the correction it checks, on the
//! reference frames: per frame the median of three timed corrections
//! (`correct_frame`, the path every front end takes) and of three timed
//! self-checks (`correction::self_check`, one more GDC run with some
//! landmarks held out), with the frame's own sweep only (column blocks
//! held out) and with the default window of neighbouring sweeps (the own
//! sweep held out). The target: at most 1x the correction's time.
//! Run: `cargo bench --bench self_check` (frames from `PLPP_KITTI` or
//! `../shared/kitti`, depth maps from `PLPP_REFERENCE` or
//! `../shared/reference`).

use std::time::Instant;

use plpp::correction::self_check::self_check;
use plpp::gdc::GdcOptions;
use plpp::protocol::EvalFrame;

#[path = "support/reference_frames.rs"]
mod reference_frames;
use reference_frames::median;

fn ms_of(f: impl FnMut()) -> f64 {
    let mut f = f;
    let runs: Vec<f64> = (0..3)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    median(runs)
}

/// Medians over frames: correction ms, self-check ms, and the per-frame
/// ratio of the two.
fn time(frames: &[EvalFrame], opts: &GdcOptions) -> (f64, f64, f64, f64) {
    let (mut gdc, mut check, mut ratio) = (Vec::new(), Vec::new(), Vec::new());
    for f in frames {
        let g = ms_of(|| {
            f.correct(opts).expect("the reference frames correct");
        });
        let c = ms_of(|| {
            self_check(f.maps(), opts, &|| false).expect("the self-check runs");
        });
        gdc.push(g);
        check.push(c);
        ratio.push(c / g);
    }
    let worst = ratio.iter().copied().fold(f64::NAN, f64::max);
    (median(gdc), median(check), median(ratio), worst)
}

fn main() {
    let defaults = GdcOptions::default();
    let Some(frames) = reference_frames::load(defaults.sweep_window()) else {
        return;
    };
    println!(
        "{} frames, {} threads; medians over frames (each the median of 3 runs)",
        frames.len(),
        rayon::current_num_threads()
    );
    println!(
        "{:<28} {:>12} {:>14} {:>14} {:>12}",
        "landmarks", "correct ms", "self-check ms", "ratio median", "ratio max"
    );
    let single = GdcOptions {
        sweeps: None,
        ..GdcOptions::default()
    };
    for (name, opts) in [
        ("own sweep only", &single),
        ("default window of sweeps", &defaults),
    ] {
        let (g, c, r, worst) = time(&frames, opts);
        println!("{name:<28} {g:>12.1} {c:>14.1} {r:>14.2} {worst:>12.2}");
    }
}
