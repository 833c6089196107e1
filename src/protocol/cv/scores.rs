//! Scoring: every candidate's [`objective`] and worst harm
//! ([`worst_harm`]) on every sequence. A fold scores a candidate by its
//! training sequences' figures, so a setting that helps most sequences but
//! harms one pays for the harm there instead of hiding it in a pooled
//! median.

use rayon::prelude::*;

use super::super::sequences::worst_harm;
use super::objective::objective;
use super::pool::Pool;
use super::report::CandidateScore;

/// Per candidate and sequence (both in their pool order): the objective
/// and the worst harm of the candidate on the sequence's frames.
pub(super) struct Scores {
    objective: Vec<Vec<f64>>,
    harm: Vec<Vec<f64>>,
}

impl Scores {
    /// The scores of `predicted` (per candidate, per frame, at the
    /// evaluated pixels) over `pool`.
    pub(super) fn new<P: AsRef<[Vec<f32>]> + Sync>(pool: &Pool, predicted: &[P]) -> Self {
        let (objective, harm) = predicted
            .par_iter()
            .map(|p| {
                let p = p.as_ref();
                pool.before_by_sequence
                    .iter()
                    .enumerate()
                    .map(|(q, before)| {
                        let after = pool.on_sequence(p, q);
                        (objective(before, &after), worst_harm(before, &after))
                    })
                    .unzip()
            })
            .unzip();
        Scores { objective, harm }
    }

    /// How many candidates were scored.
    pub(super) fn candidates(&self) -> usize {
        self.objective.len()
    }

    /// Candidate `c`'s mean objective over the sequences other than `held`.
    pub(super) fn training_objective(&self, c: usize, held: usize) -> f64 {
        self.mean_objective(c, |q| q != held)
    }

    /// Candidate `c`'s figures on every frame, in sample: its mean
    /// objective over every sequence and the pooled errors of `predicted`,
    /// its predictions.
    pub(super) fn in_sample(
        &self,
        pool: &Pool,
        c: usize,
        name: &str,
        predicted: &[Vec<f32>],
    ) -> CandidateScore {
        CandidateScore {
            name: name.to_string(),
            objective: self.mean_objective(c, |_| true),
            after: pool.on_all(predicted),
        }
    }

    /// Candidate `c`'s worst harm over the sequences other than `held`
    /// (negative infinity when none has a judged bin).
    pub(super) fn training_harm(&self, c: usize, held: usize) -> f64 {
        self.harm[c]
            .iter()
            .enumerate()
            .filter(|&(q, _)| q != held)
            .map(|(_, &h)| h)
            .fold(f64::NEG_INFINITY, f64::max)
    }

    fn mean_objective(&self, c: usize, which: impl Fn(usize) -> bool) -> f64 {
        let v: Vec<f64> = self.objective[c]
            .iter()
            .enumerate()
            .filter(|&(q, _)| which(q))
            .map(|(_, &o)| o)
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    }
}
