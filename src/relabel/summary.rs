//! The dataset summary: every frame's evaluated pixels pooled per range
//! bin, before and after GDC, as `summary.json`, `summary.csv` and the plot
//! `summary.svg`. It is computed from the files on disk
//! (`stats/ID.samples.bin`) of every frame of the job, those done by this
//! run and those skipped as complete alike, so it is exact and the same
//! whether the job ran in one go or was interrupted and resumed.

use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use super::outputs::Output;
use super::summary_self_check::{self, SelfCheckPooled};
use crate::correction::rig::RigEstimate;
use crate::correction::self_check::SelfCheck;
use crate::correction::Samples;
use crate::error::{Error, Result};
use crate::protocol::EvalReport;
use crate::stats::{median_in_place, BinStats, RangeStats, TwoPassStats};

/// Pooled statistics of a job's frames.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// Frames in the job (its shard of the split).
    pub frames: usize,
    /// Frames with statistics (the others failed or are not done).
    pub frames_with_stats: usize,
    /// Frames with at least one evaluated pixel (a full scan).
    pub frames_evaluated: usize,
    /// The frames without statistics, in order.
    pub frames_missing: Vec<String>,
    /// Before GDC (the model's depth) and after, as `eval-gdc` reports them.
    pub before: RangeStats,
    pub after: RangeStats,
    /// The frames' rig estimates pooled (`None`: no frame had one).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rig: Option<RigPooled>,
    /// The frames' self-checks pooled (`None`: no frame had one).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub self_check: Option<SelfCheckPooled>,
}

/// The rig estimates of a job's frames: their medians and spreads (the
/// median absolute deviation from the median, times 1.4826).
#[derive(Clone, Debug, Serialize)]
pub struct RigPooled {
    pub frames: usize,
    pub offset_px: f64,
    pub offset_spread_px: f64,
    pub fb_scale: f64,
    pub fb_scale_spread: f64,
}

/// Median and robust spread of `v` (not empty).
fn median_spread(mut v: Vec<f64>) -> (f64, f64) {
    let m = median_in_place(&mut v).unwrap_or(f64::NAN);
    let mut dev: Vec<f64> = v.iter().map(|x| (x - m).abs()).collect();
    (m, 1.4826 * median_in_place(&mut dev).unwrap_or(f64::NAN))
}

/// What the summary reads of a frame's `stats/ID.json`.
#[derive(serde::Deserialize)]
struct FrameFigures {
    rig: Option<RigEstimate>,
    #[serde(default)]
    self_check: Option<SelfCheck>,
}

/// The `rig` and `self_check` objects of the frames' `stats/ID.json`
/// files, pooled.
fn pool_figures(
    out: &Path,
    ids: &[String],
) -> Result<(Option<RigPooled>, Option<SelfCheckPooled>)> {
    let (mut offsets, mut scales, mut checks) = (Vec::new(), Vec::new(), Vec::new());
    for id in ids {
        let path = out.join(&Output::Stats.files(id)[0]);
        let bytes = match std::fs::read(&path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(Error::io(&path, e)),
        };
        let f: FrameFigures = serde_json::from_slice(&bytes).map_err(|e| {
            Error::Internal(format!("{}: not a frame's statistics: {e}", path.display()))
        })?;
        if let Some(r) = f.rig {
            offsets.push(r.offset_px);
            scales.push(r.fb_scale);
        }
        checks.extend(f.self_check);
    }
    let checks = summary_self_check::pool(&checks);
    if offsets.is_empty() {
        return Ok((None, checks));
    }
    let frames = offsets.len();
    let (offset_px, offset_spread_px) = median_spread(offsets);
    let (fb_scale, fb_scale_spread) = median_spread(scales);
    let rig = RigPooled {
        frames,
        offset_px,
        offset_spread_px,
        fb_scale,
        fb_scale_spread,
    };
    Ok((Some(rig), checks))
}

/// Pools the samples of `ids` found under `out`: exact medians over the
/// whole job in bounded memory, reading the files twice (pass one counts,
/// pass two keeps the errors near each median; [`TwoPassStats`]).
pub fn pool(out: &Path, ids: &[String]) -> Result<Summary> {
    let mut before = TwoPassStats::with_default_edges();
    let mut after = TwoPassStats::with_default_edges();
    let mut evaluated = 0;
    let mut present = Vec::with_capacity(ids.len());
    for id in ids {
        let samples = read_samples(out, id)?;
        present.push(samples.is_some());
        if let Some(samples) = samples {
            if !samples.is_empty() {
                evaluated += 1;
            }
            samples.add_to(&mut before, &mut after);
        }
    }
    before.second_pass();
    after.second_pass();
    let (with_stats, missing): (Vec<_>, Vec<_>) = ids.iter().zip(&present).partition(|(_, &p)| p);
    for (id, _) in &with_stats {
        let samples = read_samples(out, id)?.ok_or_else(|| changed(out, id))?;
        samples.add_to(&mut before, &mut after);
    }
    let changed_any = |_| changed(out, "some frame");
    let (rig, self_check) = pool_figures(out, ids)?;
    Ok(Summary {
        frames: ids.len(),
        frames_with_stats: with_stats.len(),
        frames_evaluated: evaluated,
        frames_missing: missing.into_iter().map(|(id, _)| id.clone()).collect(),
        before: before.finish().map_err(changed_any)?,
        after: after.finish().map_err(changed_any)?,
        rig,
        self_check,
    })
}

/// A frame's samples, `None` when it has none on disk.
fn read_samples(out: &Path, id: &str) -> Result<Option<Samples>> {
    let path = out.join(&Output::Stats.files(id)[1]);
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(Error::io(&path, e)),
    };
    Samples::decode(&path.display().to_string(), &bytes).map(Some)
}

fn changed(out: &Path, id: &str) -> Error {
    Error::Internal(format!(
        "the statistics under {} ({id}) changed while the summary was computed; run it again",
        out.display()
    ))
}

impl Summary {
    /// The rows of the table: each bin, then `all`, with its label.
    pub fn rows(&self) -> Vec<(String, &BinStats, &BinStats)> {
        self.before
            .bins
            .iter()
            .zip(&self.after.bins)
            .map(|(b, a)| (format!("{}-{}", b.lo, b.hi), b, a))
            .chain(std::iter::once((
                "all".to_string(),
                &self.before.all,
                &self.after.all,
            )))
            .collect()
    }

    /// The table `eval-gdc` prints, for the logs.
    pub fn table(&self) -> String {
        let mut t = EvalReport {
            before: self.before.clone(),
            after: self.after.clone(),
            split: None,
            frames: Vec::new(),
        }
        .to_string();
        if let Some(c) = &self.self_check {
            let _ = write!(
                t,
                "self-check over {} frames (median estimated change; advisory):",
                c.frames
            );
            for b in c.bins.iter().filter(|b| b.median_change.is_some()) {
                let m = b.median_change.unwrap_or_default();
                let _ = write!(t, " {}-{} m {:+.1}%", b.lo, b.hi, 100.0 * m);
                match b.harmed_frames {
                    0 => {}
                    1 => t.push_str(" (1 frame harmed)"),
                    n => {
                        let _ = write!(t, " ({n} frames harmed)");
                    }
                }
            }
            let _ = writeln!(t);
        }
        if let Some(r) = &self.rig {
            let _ = writeln!(
                t,
                "rig estimate over {} frames (median, spread): disparity offset {:+.3} px ({:.3}), fb scale {:.4} ({:.4})",
                r.frames, r.offset_px, r.offset_spread_px, r.fb_scale, r.fb_scale_spread
            );
        }
        t
    }

    pub fn to_json(&self) -> Result<Vec<u8>> {
        let mut b = serde_json::to_vec_pretty(self)
            .map_err(|e| Error::Internal(format!("summary JSON: {e}")))?;
        b.push(b'\n');
        Ok(b)
    }

    /// One row per bin and one for all: medians, means, RMSE and bias
    /// before and after, in metres; empty cells for empty bins.
    pub fn to_csv(&self) -> Vec<u8> {
        let mut s = String::from(
            "range,lo,hi,pixels,median_before,median_after,median_change_pct,mae_before,mae_after,rmse_before,rmse_after,bias_before,bias_after\n",
        );
        let g = |x: Option<f64>| x.map_or(String::new(), |v| format!("{v:.6}"));
        for (label, b, a) in self.rows() {
            let change = match (b.median, a.median) {
                (Some(x), Some(y)) if x > 0.0 => format!("{:.2}", 100.0 * (y - x) / x),
                _ => String::new(),
            };
            let _ = writeln!(
                s,
                "{label},{},{},{},{},{},{change},{},{},{},{},{},{}",
                b.lo,
                b.hi,
                b.count,
                g(b.median),
                g(a.median),
                g(b.mae),
                g(a.mae),
                g(b.rmse),
                g(a.rmse),
                g(b.bias),
                g(a.bias)
            );
        }
        s.into_bytes()
    }
}
