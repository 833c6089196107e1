//! Per-fold selection: the candidate a fold applies to its held-out
//! sequence, chosen on its training sequences alone.

use super::scores::Scores;

/// How much worse than the stereo a training sequence's judged bin may get
/// under a setting before the setting is refused: a little above the
/// medians' noise between runs of equivalent settings.
pub const HARM_TOLERANCE: f64 = 0.005;

/// What one fold chose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Selection {
    /// The index of the chosen candidate.
    pub(super) candidate: usize,
    /// Its mean objective over the training sequences.
    pub(super) training_objective: f64,
    /// Whether some candidate (and so the chosen one) harms no training
    /// sequence's judged bin by more than [`HARM_TOLERANCE`].
    pub(super) harmless: bool,
}

/// The choice of the fold that holds out sequence `held`. Do no harm: a
/// candidate that makes a training sequence's judged bin worse than the
/// stereo by more than [`HARM_TOLERANCE`] is refused, and the best
/// training objective among the others wins; when every candidate would
/// be refused, the one of least worst harm wins. Ties go to the earlier
/// candidate (a later one must be strictly better), so the choice is
/// deterministic.
pub(super) fn select(scores: &Scores, held: usize) -> Selection {
    let scored: Vec<(usize, f64, f64)> = (0..scores.candidates())
        .map(|c| {
            (
                c,
                scores.training_objective(c, held),
                scores.training_harm(c, held),
            )
        })
        .collect();
    let harmless = scored.iter().any(|s| s.2 <= HARM_TOLERANCE);
    let (candidate, training_objective, _) = scored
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
    Selection {
        candidate,
        training_objective,
        harmless,
    }
}

#[cfg(test)]
mod tests {
    use super::super::pool::Pool;
    use super::*;

    /// Evaluated pixels of one synthetic frame: every reference depth in
    /// the judged 10-20 m bin, with enough pixels for the bin to be judged.
    const PIXELS: usize = 2000;
    const DEPTH: f32 = 15.0;

    /// A frame whose every pixel is off the reference by `error` m.
    fn frame(error: f32) -> Vec<f32> {
        vec![DEPTH + error; PIXELS]
    }

    /// Three sequences, one frame each, the stereo 1 m off everywhere;
    /// `errors[c][q]`: candidate c's error on sequence q.
    fn scores(errors: &[[f32; 3]]) -> Scores {
        let sequence: Vec<String> = ["a", "b", "c"].map(String::from).to_vec();
        let reference = vec![frame(0.0); 3];
        let stereo = vec![frame(1.0); 3];
        let pool = Pool::of_pixels(&sequence, reference, stereo).unwrap();
        let predicted: Vec<Vec<Vec<f32>>> = errors
            .iter()
            .map(|e| e.iter().map(|&e| frame(e)).collect())
            .collect();
        Scores::new(&pool, &predicted)
    }

    #[test]
    fn a_candidate_that_harms_a_training_sequence_is_refused() {
        // Candidate 0 halves the error on a and b but makes c 1% worse:
        // the best training objective whenever c trains, yet refused then.
        // Candidate 1 gains 10% everywhere; candidate 2 is 0.4% worse on c,
        // within the tolerance, and otherwise no gain.
        let s = scores(&[[0.5, 0.5, 1.01], [0.9, 0.9, 0.9], [1.0, 1.0, 1.004]]);
        assert!(s.training_objective(0, 0) < s.training_objective(1, 0));
        for held in [0, 1] {
            let choice = select(&s, held);
            assert_eq!(choice.candidate, 1, "held out {held}");
            assert!(choice.harmless);
            assert_eq!(choice.training_objective, s.training_objective(1, held));
        }
        // With c held out, candidate 0 harms no training sequence and wins.
        assert_eq!(select(&s, 2).candidate, 0);
    }

    #[test]
    fn when_every_candidate_harms_the_least_harmful_wins() {
        // Both make a training sequence worse by more than the tolerance;
        // candidate 1 by less, despite candidate 0's better objective.
        let s = scores(&[[0.5, 1.03, 0.5], [0.99, 1.01, 0.99]]);
        let choice = select(&s, 2);
        assert_eq!(choice.candidate, 1);
        assert!(!choice.harmless);
        assert!(s.training_objective(0, 2) < s.training_objective(1, 2));
    }

    #[test]
    fn ties_go_to_the_earlier_candidate() {
        let s = scores(&[[0.9, 0.9, 0.9], [0.9, 0.9, 0.9]]);
        assert_eq!(select(&s, 0).candidate, 0);
    }
}
