//! The frames as the cross-validation sees them: each frame's evaluated
//! pixels (stereo and reference depths, [`masked`]) and the sequence it
//! belongs to, with the stereo's figures per sequence.

use super::super::sequences::{masked, pooled};
use super::super::EvalFrame;
use crate::error::{Error, Result};
use crate::stats::RangeStats;

/// Frames grouped by sequence. Invariants: at least two sequences;
/// `sequences` is sorted and distinct (the folds' order); `reference`,
/// `stereo` and `of_frame` have one entry per frame.
pub(super) struct Pool {
    /// The distinct sequences, sorted.
    pub(super) sequences: Vec<String>,
    /// Each frame's index into `sequences`.
    of_frame: Vec<usize>,
    /// The reference depth at each frame's evaluated pixels.
    pub(super) reference: Vec<Vec<f32>>,
    /// The stereo depth at the same pixels.
    pub(super) stereo: Vec<Vec<f32>>,
    /// The stereo's figures on each sequence, in `sequences` order.
    pub(super) before_by_sequence: Vec<RangeStats>,
}

impl Pool {
    /// The evaluated pixels of `frames`, `sequence[i]` naming frame i's
    /// sequence.
    pub(super) fn new(frames: &[EvalFrame], sequence: &[String]) -> Result<Self> {
        if frames.len() != sequence.len() {
            return Err(Error::invalid("sequence", "one sequence per frame needed"));
        }
        let reference = frames
            .iter()
            .map(|f| masked(&f.full.data, &f.mask))
            .collect();
        let stereo = frames
            .iter()
            .map(|f| masked(&f.stereo.data, &f.mask))
            .collect();
        Self::of_pixels(sequence, reference, stereo)
    }

    /// A pool of frames given by their evaluated pixels' depths.
    pub(super) fn of_pixels(
        sequence: &[String],
        reference: Vec<Vec<f32>>,
        stereo: Vec<Vec<f32>>,
    ) -> Result<Self> {
        if reference.len() != sequence.len() || stereo.len() != sequence.len() {
            return Err(Error::invalid("sequence", "one sequence per frame needed"));
        }
        let mut sequences = sequence.to_vec();
        sequences.sort();
        sequences.dedup();
        if sequences.len() < 2 {
            return Err(Error::invalid(
                "sequence",
                format!(
                    "cross-validation by sequence needs frames of two or more sequences, got {}",
                    sequences.len()
                ),
            ));
        }
        // Every name is in `sequences`, which is sorted: the search finds it.
        let of_frame = sequence
            .iter()
            .map(|s| sequences.binary_search(s).unwrap_or_default())
            .collect();
        let mut pool = Pool {
            sequences,
            of_frame,
            reference,
            stereo,
            before_by_sequence: Vec::new(),
        };
        pool.before_by_sequence = (0..pool.sequences.len())
            .map(|q| pool.on_sequence(&pool.stereo, q))
            .collect();
        Ok(pool)
    }

    /// The frames' count.
    pub(super) fn frames(&self) -> usize {
        self.of_frame.len()
    }

    /// The index into `sequences` of frame `i`'s sequence.
    pub(super) fn sequence_of(&self, i: usize) -> usize {
        self.of_frame[i]
    }

    /// How many frames sequence `q` has.
    pub(super) fn frames_of(&self, q: usize) -> usize {
        self.of_frame.iter().filter(|&&s| s == q).count()
    }

    /// The pooled figures of `predicted` (per frame, at the evaluated
    /// pixels) over the frames of sequence `q`.
    pub(super) fn on_sequence(&self, predicted: &[Vec<f32>], q: usize) -> RangeStats {
        pooled(predicted, &self.reference, |i| self.of_frame[i] == q)
    }

    /// The pooled figures of `predicted` over every frame.
    pub(super) fn on_all(&self, predicted: &[Vec<f32>]) -> RangeStats {
        pooled(predicted, &self.reference, |_| true)
    }
}
