//! Per-sequence figures. Pooled medians hide harm: a user who relabels one
//! drive gets that drive's numbers, not the pool's. So the protocol also
//! reports, for every recording sequence and range bin, the stereo's
//! median error and the change a setting makes, beside a baseline (the
//! published code's `paper` mode) on the same frames; and the
//! cross-validation refuses settings that make a training sequence's bin
//! worse than the stereo ([`worst_harm`]).

use std::fmt;

use serde::Serialize;

use super::EvalFrame;
use crate::error::Result;
use crate::gdc::GdcOptions;
use crate::stats::{RangeStats, StatsAccumulator};

/// Bins with fewer evaluated pixels than this are shown but not judged:
/// their medians move by a percent or more from frame noise alone.
pub const JUDGED_PIXELS: usize = 1000;

/// The judged bins end here (m): beyond, the stereo is a few metres off
/// and a percent is noise too.
pub const JUDGED_UP_TO: f64 = 50.0;

/// Corrected depths at each frame's evaluated pixels (mask order).
pub fn predictions(frames: &[EvalFrame], opts: &GdcOptions) -> Result<Vec<Vec<f32>>> {
    frames
        .iter()
        .map(|f| {
            let c = f.correct(opts)?;
            Ok(masked(&c.best(&f.stereo).data, &f.mask))
        })
        .collect()
}

/// The entries of `data` where `mask` is set, in order.
pub fn masked(data: &[f32], mask: &[bool]) -> Vec<f32> {
    data.iter()
        .zip(mask)
        .filter(|(_, &m)| m)
        .map(|(&v, _)| v)
        .collect()
}

/// Pooled statistics of `predicted` over the frames `which` selects.
pub fn pooled(
    predicted: &[Vec<f32>],
    reference: &[Vec<f32>],
    which: impl Fn(usize) -> bool,
) -> RangeStats {
    let mut acc = StatsAccumulator::with_default_edges();
    for (i, (p, r)) in predicted.iter().zip(reference).enumerate() {
        if which(i) {
            for (&p, &r) in p.iter().zip(r) {
                acc.add_pair(p, r);
            }
        }
    }
    acc.finish()
}

/// The relative change of the median from `before` to `after`.
pub fn change(before: Option<f64>, after: Option<f64>) -> Option<f64> {
    match (before, after) {
        (Some(x), Some(y)) if x > 0.0 => Some((y - x) / x),
        _ => None,
    }
}

/// The largest relative increase of a judged bin's median (at least
/// [`JUDGED_PIXELS`] pixels, up to [`JUDGED_UP_TO`] m) from `before` to
/// `after`; 0 or less when no judged bin got worse.
pub fn worst_harm(before: &RangeStats, after: &RangeStats) -> f64 {
    before
        .bins
        .iter()
        .zip(&after.bins)
        .filter(|(b, _)| b.count >= JUDGED_PIXELS && b.hi <= JUDGED_UP_TO)
        .filter_map(|(b, a)| change(b.median, a.median))
        .fold(f64::NEG_INFINITY, f64::max)
}

/// One sequence's figures.
#[derive(Clone, Debug, Serialize)]
pub struct SequenceFigures {
    pub sequence: String,
    pub frames: usize,
    pub stereo: RangeStats,
    pub ours: RangeStats,
    pub baseline: RangeStats,
}

/// Every sequence's figures for one setting beside a baseline.
#[derive(Clone, Debug, Serialize)]
pub struct SequenceTable {
    pub ours: String,
    pub baseline: String,
    pub sequences: Vec<SequenceFigures>,
}

impl SequenceTable {
    /// The table of `ours` and `baseline` (per-frame predictions at the
    /// evaluated pixels, as [`predictions`] gives) against `stereo`.
    pub fn new(
        names: (&str, &str),
        sequence: &[String],
        stereo: &[Vec<f32>],
        reference: &[Vec<f32>],
        ours: &[Vec<f32>],
        baseline: &[Vec<f32>],
    ) -> SequenceTable {
        let mut names_seen: Vec<String> = sequence.to_vec();
        names_seen.sort();
        names_seen.dedup();
        let sequences = names_seen
            .into_iter()
            .map(|q| {
                let which = |i: usize| sequence[i] == q;
                SequenceFigures {
                    frames: sequence.iter().filter(|s| **s == q).count(),
                    stereo: pooled(stereo, reference, which),
                    ours: pooled(ours, reference, which),
                    baseline: pooled(baseline, reference, which),
                    sequence: q,
                }
            })
            .collect();
        SequenceTable {
            ours: names.0.to_string(),
            baseline: names.1.to_string(),
            sequences,
        }
    }

    /// Judged sequence-bins where ours is worse than the stereo by more
    /// than `stereo_margin`, or behind the baseline's change by more than
    /// `baseline_points` (fractions: 0.01 = 1%, 1 point).
    pub fn harms(&self, stereo_margin: f64, baseline_points: f64) -> Vec<(String, f64, f64)> {
        let mut out = Vec::new();
        for s in &self.sequences {
            for (i, b) in s.stereo.bins.iter().enumerate() {
                if b.count < JUDGED_PIXELS || b.hi > JUDGED_UP_TO {
                    continue;
                }
                let ours = change(b.median, s.ours.bins[i].median).unwrap_or(0.0);
                let theirs = change(b.median, s.baseline.bins[i].median).unwrap_or(0.0);
                if ours > stereo_margin || ours > theirs + baseline_points {
                    out.push((s.sequence.clone(), b.lo, b.hi));
                }
            }
        }
        out
    }
}

impl fmt::Display for SequenceTable {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "per sequence: median error of the stereo, change by {} and by {} (* judged bins, ! worse than the stereo by >1% or behind {} by >1 point)",
            self.ours, self.baseline, self.baseline
        )?;
        writeln!(
            f,
            "{:>4} {:>8} {:>8} {:>9} {:>9} {:>9}",
            "seq", "range", "pixels", "stereo", self.ours, self.baseline
        )?;
        let pct = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{:+.1}%", 100.0 * v));
        for s in &self.sequences {
            for (i, b) in s.stereo.bins.iter().enumerate() {
                if b.count == 0 {
                    continue;
                }
                let ours = change(b.median, s.ours.bins[i].median);
                let theirs = change(b.median, s.baseline.bins[i].median);
                let judged = b.count >= JUDGED_PIXELS && b.hi <= JUDGED_UP_TO;
                let bad =
                    judged && ours.is_some_and(|o| o > 0.01 || o > theirs.unwrap_or(0.0) + 0.01);
                let mark = match (judged, bad) {
                    (true, true) => "*!",
                    (true, false) => "*",
                    _ => "",
                };
                writeln!(
                    f,
                    "{:>4} {:>8} {:>8} {:>9} {:>9} {:>9} {}",
                    s.sequence,
                    format!("{}-{}", b.lo, b.hi),
                    b.count,
                    b.median.map_or("-".into(), |v| format!("{v:.3}")),
                    pct(ours),
                    pct(theirs),
                    mark
                )?;
            }
        }
        let harms = self.harms(0.01, 0.01);
        writeln!(
            f,
            "judged sequence-bins worse than the stereo by >1% or behind {} by >1 point: {}",
            self.baseline,
            if harms.is_empty() {
                "none".to_string()
            } else {
                harms
                    .iter()
                    .map(|(q, lo, hi)| format!("{q} {lo}-{hi}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            }
        )
    }
}
