//! The cross-validation's report: what each fold chose and how its
//! held-out sequence fared, the pooled held-out table beside a baseline,
//! and every candidate in sample.

use std::fmt;

use serde::Serialize;

use super::super::sequences::{change, SequenceTable};
use crate::stats::RangeStats;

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
    /// than the stereo by more than [`super::HARM_TOLERANCE`] (when no
    /// candidate does, the least harmful is chosen and this is false).
    pub harmless_in_training: bool,
}

/// A candidate's figures on every frame (in sample).
#[derive(Clone, Debug, Serialize)]
pub struct CandidateScore {
    pub name: String,
    /// The mean over sequences of each sequence's [`super::objective`].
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

/// A relative change as a signed percentage, `-` when there is none.
fn percent(x: Option<f64>) -> String {
    x.map_or("-".to_string(), |v| format!("{:+.1}%", 100.0 * v))
}

impl Fold {
    /// The fold's two lines: its choice, then the held-out change by bin.
    fn write(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "  held out {:>4} ({} frames): selected {} (training objective {:.4}{})",
            self.held_out,
            self.frames,
            self.selected,
            self.training_objective,
            if self.harmless_in_training {
                ""
            } else {
                "; every candidate harms a training sequence: the least harmful"
            }
        )?;
        let changes: Vec<String> = self
            .held_out_before
            .bins
            .iter()
            .zip(&self.held_out_after.bins)
            .map(|(b, a)| percent(change(b.median, a.median)))
            .collect();
        writeln!(f, "    held-out change by bin: {}", changes.join(" "))
    }
}

impl CvReport {
    /// The pooled table: per range bin, the stereo's median error, the
    /// cross-validated one and its change, the baseline's change, and how
    /// many times the baseline's reduction the cross-validated one is.
    fn write_table(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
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
                percent(ours),
                percent(theirs),
                ratio
            )?;
        }
        Ok(())
    }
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
            fold.write(f)?;
        }
        self.write_table(f)?;
        if let Some(t) = &self.held_out_by_sequence {
            write!(f, "{t}")?;
        }
        Ok(())
    }
}
