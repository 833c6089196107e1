//! Choosing GDC settings by leave-one-sequence-out cross-validation: frames
//! of one recording sequence resemble each other (same road, same light),
//! so settings chosen on pooled frames flatter themselves. Each fold holds
//! out every frame of one sequence, picks the candidate with the best
//! [`objective`] on the other sequences, and corrects the held-out frames
//! with it; the held-out corrections of all folds, pooled, are the
//! cross-validated table.

use std::collections::BTreeMap;
use std::fmt;

use rayon::prelude::*;
use serde::Serialize;

use super::sequences::{change, masked, pooled, predictions, worst_harm, SequenceTable};
use super::EvalFrame;
use crate::error::{Error, Result};
use crate::gdc::GdcOptions;
use crate::stats::RangeStats;

/// One setting tried.
#[derive(Clone, Debug, Serialize)]
pub struct Candidate {
    pub name: String,
    pub options: GdcOptions,
}

/// Bins with fewer evaluated pixels than this do not enter the objective:
/// their medians are noise.
const MIN_BIN_PIXELS: usize = 200;

/// How much a bin made worse counts against a setting, relative to a bin
/// made better by the same factor: "do no harm" is a near-constraint.
const HARM_WEIGHT: f64 = 10.0;

/// The selection criterion (lower is better): the mean over bins of the
/// log ratio of the median error after to before, plus `HARM_WEIGHT`
/// times every bin's increase. Log ratios weigh a bin halved at 5 m like
/// one halved at 50 m, which the metres of the far bins would drown.
pub fn objective(before: &RangeStats, after: &RangeStats) -> f64 {
    let mut sum = 0.0;
    let mut n = 0usize;
    for (b, a) in before.bins.iter().zip(&after.bins) {
        if b.count < MIN_BIN_PIXELS {
            continue;
        }
        if let (Some(x), Some(y)) = (b.median, a.median) {
            if x > 0.0 && y > 0.0 {
                let r = (y / x).ln();
                sum += r + HARM_WEIGHT * r.max(0.0);
                n += 1;
            }
        }
    }
    if n == 0 {
        f64::INFINITY
    } else {
        sum / n as f64
    }
}

/// What one fold chose.
#[derive(Clone, Debug, Serialize)]
pub struct Fold {
    pub held_out: String,
    pub frames: usize,
    pub selected: String,
    /// The chosen candidate's objective on the training sequences.
    pub training_objective: f64,
    /// The held-out frames before and after, by range.
    pub held_out_before: RangeStats,
    pub held_out_after: RangeStats,
    /// Whether the choice makes no training sequence's judged bin worse
    /// than the stereo by more than [`HARM_TOLERANCE`] (when no candidate
    /// does, the least harmful is chosen and this is false).
    pub harmless_in_training: bool,
}

/// A candidate's figures on every frame (in sample).
#[derive(Clone, Debug, Serialize)]
pub struct CandidateScore {
    pub name: String,
    /// The mean over sequences of each sequence's [`objective`].
    pub objective: f64,
    pub after: RangeStats,
}

/// The cross-validation's result.
#[derive(Clone, Debug, Serialize)]
pub struct CvReport {
    pub sequences: Vec<String>,
    pub folds: Vec<Fold>,
    /// The stereo input on every frame.
    pub before: RangeStats,
    /// Every frame corrected by its fold's choice.
    pub cross_validated: RangeStats,
    /// A fixed reference setting (e.g. the published code's) on every
    /// frame, when given.
    pub baseline: Option<CandidateScore>,
    /// Every candidate on every frame.
    pub in_sample: Vec<CandidateScore>,
    /// Each held-out sequence under its fold's choice, beside the
    /// baseline on the same frames (with a baseline).
    pub held_out_by_sequence: Option<SequenceTable>,
}

/// How much worse than the stereo a training sequence's judged bin may get
/// under a setting before the setting is refused: a little above the
/// medians' noise between runs of equivalent settings.
pub const HARM_TOLERANCE: f64 = 0.005;

/// Leave-one-sequence-out cross-validation of `candidates` over `frames`,
/// `sequence[i]` naming frame i's sequence. Deterministic: candidates are
/// corrected in a fixed order and ties go to the earlier candidate.
pub fn cross_validate(
    frames: &[EvalFrame],
    sequence: &[String],
    candidates: &[Candidate],
    baseline: Option<&Candidate>,
) -> Result<CvReport> {
    if candidates.is_empty() {
        return Err(Error::invalid("candidates", "no candidate settings"));
    }
    if frames.len() != sequence.len() {
        return Err(Error::invalid("sequence", "one sequence per frame needed"));
    }
    let sequences: Vec<String> = sequence
        .iter()
        .cloned()
        .collect::<std::collections::BTreeSet<_>>()
        .into_iter()
        .collect();
    if sequences.len() < 2 {
        return Err(Error::invalid(
            "sequence",
            format!(
                "cross-validation by sequence needs frames of two or more sequences, got {}",
                sequences.len()
            ),
        ));
    }
    let reference: Vec<Vec<f32>> = frames
        .iter()
        .map(|f| masked(&f.full.data, &f.mask))
        .collect();
    let stereo: Vec<Vec<f32>> = frames
        .iter()
        .map(|f| masked(&f.stereo.data, &f.mask))
        .collect();
    // Candidates one after another, each using the whole pool inside GDC.
    let mut predicted = Vec::with_capacity(candidates.len());
    for c in candidates {
        c.options
            .validate()
            .map_err(|e| Error::invalid("candidates", format!("{}: {e}", c.name)))?;
        predicted.push(predictions(frames, &c.options)?);
    }
    // Per candidate and sequence: that sequence's objective. A fold scores
    // a candidate by the mean over its training sequences, so a setting
    // that helps most sequences but harms one pays for the harm there
    // instead of hiding it in a pooled median.
    let before_by_sequence: Vec<RangeStats> = sequences
        .iter()
        .map(|q| pooled(&stereo, &reference, |i| &sequence[i] == q))
        .collect();
    let (per_sequence, harm): (Vec<Vec<f64>>, Vec<Vec<f64>>) = predicted
        .par_iter()
        .map(|p| {
            sequences
                .iter()
                .zip(&before_by_sequence)
                .map(|(q, before)| {
                    let after = pooled(p, &reference, |i| &sequence[i] == q);
                    (objective(before, &after), worst_harm(before, &after))
                })
                .unzip()
        })
        .unzip();
    let mean_except = |c: usize, held: usize| {
        let v: Vec<f64> = (0..sequences.len())
            .filter(|&q| q != held)
            .map(|q| per_sequence[c][q])
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    // Do no harm: a candidate that makes any training sequence's judged bin
    // worse than the stereo is refused; its worst harm over the training
    // sequences decides when every candidate would be.
    let harm_except = |c: usize, held: usize| {
        (0..sequences.len())
            .filter(|&q| q != held)
            .map(|q| harm[c][q])
            .fold(f64::NEG_INFINITY, f64::max)
    };
    let folds_out: Vec<(Fold, usize)> = sequences
        .iter()
        .enumerate()
        .map(|(h, held)| {
            let scored: Vec<(usize, f64, f64)> = (0..candidates.len())
                .map(|c| (c, mean_except(c, h), harm_except(c, h)))
                .collect();
            let harmless = scored.iter().any(|s| s.2 <= HARM_TOLERANCE);
            // Ties go to the earlier candidate.
            let (best, score, _) = scored
                .iter()
                .copied()
                .filter(|s| !harmless || s.2 <= HARM_TOLERANCE)
                .fold((0, f64::INFINITY, f64::INFINITY), |acc, x| {
                    let better = if harmless { x.1 < acc.1 } else { x.2 < acc.2 };
                    if better {
                        x
                    } else {
                        acc
                    }
                });
            let test = |i: usize| &sequence[i] == held;
            (
                Fold {
                    held_out: held.clone(),
                    frames: sequence.iter().filter(|s| *s == held).count(),
                    selected: candidates[best].name.clone(),
                    training_objective: score,
                    held_out_before: before_by_sequence[h].clone(),
                    held_out_after: pooled(&predicted[best], &reference, test),
                    harmless_in_training: harmless,
                },
                best,
            )
        })
        .collect();
    let choice: BTreeMap<&str, usize> = folds_out
        .iter()
        .map(|(f, c)| (f.held_out.as_str(), *c))
        .collect();
    let held_out_predictions: Vec<Vec<f32>> = (0..frames.len())
        .map(|i| predicted[choice[sequence[i].as_str()]][i].clone())
        .collect();
    let before = pooled(&stereo, &reference, |_| true);
    let cross_validated = pooled(&held_out_predictions, &reference, |_| true);
    let score = |name: &str, p: &[Vec<f32>]| {
        let by_sequence: f64 = sequences
            .iter()
            .zip(&before_by_sequence)
            .map(|(q, b)| objective(b, &pooled(p, &reference, |i| &sequence[i] == q)))
            .sum();
        CandidateScore {
            name: name.to_string(),
            objective: by_sequence / sequences.len() as f64,
            after: pooled(p, &reference, |_| true),
        }
    };
    let in_sample = candidates
        .iter()
        .zip(&predicted)
        .map(|(c, p)| score(&c.name, p))
        .collect();
    let baseline_predicted = match baseline {
        Some(b) => Some((b, predictions(frames, &b.options)?)),
        None => None,
    };
    let held_out_by_sequence = baseline_predicted.as_ref().map(|(b, p)| {
        SequenceTable::new(
            ("held-out", &b.name),
            sequence,
            &stereo,
            &reference,
            &held_out_predictions,
            p,
        )
    });
    let baseline = baseline_predicted.map(|(b, p)| score(&b.name, &p));
    Ok(CvReport {
        sequences,
        folds: folds_out.into_iter().map(|(f, _)| f).collect(),
        before,
        cross_validated,
        baseline,
        in_sample,
        held_out_by_sequence,
    })
}

/// Candidates from JSON: `[{"name": ..., "options": {...}}]`, each
/// `options` object overriding `base`'s fields.
pub fn parse_candidates(base: &GdcOptions, text: &str) -> Result<Vec<Candidate>> {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Entry {
        name: String,
        #[serde(default)]
        options: serde_json::Map<String, serde_json::Value>,
    }
    let entries: Vec<Entry> = serde_json::from_str(text).map_err(|e| {
        Error::invalid("candidates", format!("not a JSON array of candidates: {e}"))
    })?;
    entries
        .into_iter()
        .map(|e| {
            Ok(Candidate {
                options: base
                    .overridden(e.options)
                    .map_err(|err| Error::invalid("candidates", format!("{}: {err}", e.name)))?,
                name: e.name,
            })
        })
        .collect()
}

/// The built-in grid: soft landmarks (off or three LiDAR noise levels),
/// three elevation bands, three depth-dependent and three fixed gate
/// terms around `base` (108 settings). Names list each setting.
pub fn default_candidates(base: &GdcOptions) -> Vec<Candidate> {
    let mut out = Vec::new();
    for noise in [None, Some(0.01), Some(0.02), Some(0.05)] {
        for band in [[-1.0, 6.0], [-2.0, 8.0], [-2.0, 12.0]] {
            for gate_quadratic in [0.002, 0.003, 0.004] {
                for gate in [0.25, 0.5, 1.0] {
                    let options = GdcOptions {
                        lidar_noise: noise,
                        band: Some(band),
                        gate_quadratic,
                        gate,
                        ..base.clone()
                    };
                    let noise = noise.map_or("off".to_string(), |v| format!("{v}"));
                    out.push(Candidate {
                        name: format!(
                            "lidar_noise={noise} band={:?} gate={gate}+{gate_quadratic}G^2",
                            band
                        ),
                        options,
                    });
                }
            }
        }
    }
    out
}

impl fmt::Display for CvReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "leave-one-sequence-out over {} sequences ({} folds)",
            self.sequences.len(),
            self.folds.len()
        )?;
        for fold in &self.folds {
            writeln!(
                f,
                "  held out {:>4} ({} frames): selected {} (training objective {:.4}{})",
                fold.held_out,
                fold.frames,
                fold.selected,
                fold.training_objective,
                if fold.harmless_in_training {
                    ""
                } else {
                    "; every candidate harms a training sequence: the least harmful"
                }
            )?;
            let changes: Vec<String> = fold
                .held_out_before
                .bins
                .iter()
                .zip(&fold.held_out_after.bins)
                .map(|(b, a)| {
                    change(b.median, a.median).map_or("-".into(), |v| format!("{:+.1}%", 100.0 * v))
                })
                .collect();
            writeln!(f, "    held-out change by bin: {}", changes.join(" "))?;
        }
        let base = self.baseline.as_ref();
        writeln!(
            f,
            "{:>8} {:>8} {:>9} {:>9} {:>8} {:>10} {:>8}",
            "range",
            "pixels",
            "med_bef",
            "med_cv",
            "change",
            base.map_or("baseline", |b| b.name.as_str()),
            "ratio"
        )?;
        let pct = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{:+.1}%", 100.0 * v));
        for (i, (b, a)) in self
            .before
            .bins
            .iter()
            .zip(&self.cross_validated.bins)
            .enumerate()
        {
            let ours = change(b.median, a.median);
            let theirs = base.and_then(|s| change(b.median, s.after.bins[i].median));
            let ratio = match (ours, theirs) {
                (Some(o), Some(t)) if t < 0.0 => format!("{:.1}x", o / t),
                _ => "-".into(),
            };
            writeln!(
                f,
                "{:>8} {:>8} {:>9} {:>9} {:>8} {:>10} {:>8}",
                format!("{}-{}", b.lo, b.hi),
                b.count,
                b.median.map_or("-".into(), |v| format!("{v:.3}")),
                a.median.map_or("-".into(), |v| format!("{v:.3}")),
                pct(ours),
                pct(theirs),
                ratio
            )?;
        }
        if let Some(t) = &self.held_out_by_sequence {
            write!(f, "{t}")?;
        }
        Ok(())
    }
}

/// The sequence of each frame id: from `frames.csv` (`id,sequence,...`,
/// as `../shared/kitti/odometry` has it) when given, else the id's first
/// two characters (KITTI odometry ids `SSFFFF`).
pub fn sequences_of(ids: &[String], frames_csv: Option<&str>) -> Result<Vec<String>> {
    let table: BTreeMap<String, String> = match frames_csv {
        None => BTreeMap::new(),
        Some(text) => {
            let mut lines = text.lines();
            let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
            let col = |name: &str| header.iter().position(|h| h.trim() == name);
            let (Some(ci), Some(cs)) = (col("id"), col("sequence")) else {
                return Err(Error::invalid(
                    "frames.csv",
                    "needs an `id` and a `sequence` column",
                ));
            };
            lines
                .filter(|l| !l.trim().is_empty())
                .filter_map(|l| {
                    let cells: Vec<&str> = l.split(',').collect();
                    Some((
                        cells.get(ci)?.trim().to_string(),
                        cells.get(cs)?.trim().to_string(),
                    ))
                })
                .collect()
        }
    };
    ids.iter()
        .map(|id| match table.get(id) {
            Some(s) => Ok(s.clone()),
            None if frames_csv.is_some() => Err(Error::invalid(
                "frames.csv",
                format!("frame {id} is not listed"),
            )),
            None => Ok(id.chars().take(2).collect()),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::BinStats;

    fn stats(medians: &[f64]) -> RangeStats {
        let bin = |i: usize, m: f64| BinStats {
            lo: 10.0 * i as f64,
            hi: 10.0 * (i + 1) as f64,
            count: 1000,
            mae: Some(m),
            median: Some(m),
            rmse: Some(m),
            bias: Some(0.0),
            rel: Some(0.0),
        };
        RangeStats {
            bins: medians
                .iter()
                .enumerate()
                .map(|(i, &m)| bin(i, m))
                .collect(),
            all: bin(0, 1.0),
        }
    }

    #[test]
    fn objective_rewards_gains_and_punishes_harm_more() {
        let before = stats(&[1.0, 1.0]);
        let better = objective(&before, &stats(&[0.5, 1.0]));
        let worse = objective(&before, &stats(&[2.0, 1.0]));
        assert!((better - 0.5f64.ln() / 2.0).abs() < 1e-12);
        assert!((worse - 11.0 * 2f64.ln() / 2.0).abs() < 1e-12);
        // Halving one bin does not pay for doubling another.
        assert!(objective(&before, &stats(&[0.5, 2.0])) > 0.0);
    }

    #[test]
    fn sequences_from_csv_or_id_prefix() {
        let ids = vec!["000002".to_string(), "050004".to_string()];
        let csv = "id,sequence,frame\n000002,00,2\n050004,05,4\n";
        assert_eq!(sequences_of(&ids, Some(csv)).unwrap(), ["00", "05"]);
        assert_eq!(sequences_of(&ids, None).unwrap(), ["00", "05"]);
        let err = sequences_of(&ids, Some("id,sequence\n000002,00\n")).unwrap_err();
        assert!(err.to_string().contains("050004"), "{err}");
        assert!(sequences_of(&ids, Some("id,seq\n")).is_err());
    }
}
