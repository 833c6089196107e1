//! The relabel summary at dataset scale: writes FRAMES synthetic frames'
//! `stats/ID.samples.bin` (PIXELS evaluated pixels each, seeded) into a
//! temporary folder, pools them as `plpp relabel` does at the end of a job
//! and prints the time and this process's peak resident memory before and
//! after pooling (Linux VmHWM), with the in-memory accumulator's for
//! comparison (`--in-memory`, which holds every error).
//! Run: `cargo run --release --example summary_scale -- [FRAMES] [PIXELS] [--in-memory]`
//! (defaults 7481 frames, KITTI's training split, and 18500 pixels).

use std::time::Instant;

use plpp::correction::Samples;
use plpp::relabel::outputs::Output;
use plpp::stats::StatsAccumulator;

fn peak_rss_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// splitmix64: a fixed sequence, so every run pools the same samples.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let in_memory = args.iter().any(|a| a == "--in-memory");
    let nums: Vec<usize> = args.iter().filter_map(|a| a.parse().ok()).collect();
    let frames = nums.first().copied().unwrap_or(7481);
    let pixels = nums.get(1).copied().unwrap_or(18_500);
    let dir = tempfile::tempdir().expect("temporary folder");
    // where `plpp relabel` keeps a frame's evaluated pixels
    let samples_file = |id: &str| dir.path().join(&Output::Stats.files(id)[1]);
    std::fs::create_dir_all(samples_file("x").parent().expect("a folder")).expect("stats folder");
    let mut rng = Rng(7);
    let ids: Vec<String> = (0..frames).map(|i| format!("{i:06}")).collect();
    for id in &ids {
        let rows = (0..pixels)
            .map(|_| {
                let r = 1.0 + 79.0 * rng.next();
                // Errors growing with range, GDC's smaller: (0.5 + 0.02 r^2 / 10) m wide.
                let w = 0.05 + 0.002 * r * r;
                let s = r + w * (rng.next() - 0.5) * 2.0;
                let c = r + 0.75 * w * (rng.next() - 0.5) * 2.0;
                [s.max(0.5) as f32, c.max(0.5) as f32, r as f32]
            })
            .collect();
        std::fs::write(samples_file(id), Samples { rows }.encode()).expect("write samples");
    }
    let rss_written = peak_rss_mib();
    let t = Instant::now();
    let all = if in_memory {
        let mut before = StatsAccumulator::with_default_edges();
        let mut after = StatsAccumulator::with_default_edges();
        for id in &ids {
            let bytes = std::fs::read(samples_file(id)).expect("read samples");
            Samples::decode("samples", &bytes)
                .expect("decode")
                .add_to(&mut before, &mut after);
        }
        (before.finish().all, after.finish().all)
    } else {
        let s = plpp::relabel::summary::pool(dir.path(), &ids).expect("pool");
        (s.before.all, s.after.all)
    };
    let secs = t.elapsed().as_secs_f64();
    println!(
        "{} frames x {} pixels = {} samples, {}: {:.2} s, peak RSS {:.1} MiB before pooling, {:.1} MiB after",
        frames,
        pixels,
        frames * pixels,
        if in_memory { "in memory" } else { "two passes" },
        secs,
        rss_written,
        peak_rss_mib()
    );
    println!(
        "all: median before {:.6} m, after {:.6} m ({} samples)",
        all.0.median.unwrap_or(f64::NAN),
        all.1.median.unwrap_or(f64::NAN),
        all.0.count
    );
}
