//! Choosing GDC settings by leave-one-sequence-out cross-validation: frames
//! of one recording sequence resemble each other (same road, same light),
//! so settings chosen on pooled frames flatter themselves. Each fold holds
//! out every frame of one sequence, picks the candidate with the best
//! [`objective`] on the other sequences, and corrects the held-out frames
//! with it; the held-out corrections of all folds, pooled, are the
//! cross-validated table.
//!
//! * `objective` - the selection criterion on one group of frames;
//! * `pool` - the frames' evaluated pixels, grouped by sequence;
//! * `scores` - every candidate's objective and worst harm per sequence;
//! * `selection` - a fold's choice, under the do-no-harm rule;
//! * `report` - the folds, the pooled held-out table, the in-sample
//!   figures.
//!
//! The candidates are [`super::candidates`]; each frame's sequence is
//! [`super::frames_csv`].

mod objective;
mod pool;
mod report;
mod scores;
mod selection;

use tracing::debug;

use super::candidates::Candidate;
use super::sequences::{predictions, SequenceTable};
use super::EvalFrame;
use crate::error::{Error, Result};
use pool::Pool;
use scores::Scores;
use selection::{select, Selection};

pub use objective::objective;
pub use report::{CandidateScore, CvReport, Fold};
pub use selection::HARM_TOLERANCE;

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
    let pool = Pool::new(frames, sequence)?;
    // Candidates one after another, each using the whole pool inside GDC.
    let predicted = candidates
        .iter()
        .map(|c| {
            c.options
                .validate()
                .map_err(|e| Error::invalid("candidates", format!("{}: {e}", c.name)))?;
            predictions(frames, &c.options)
        })
        .collect::<Result<Vec<_>>>()?;
    let scores = Scores::new(&pool, &predicted);
    let selections: Vec<Selection> = (0..pool.sequences.len())
        .map(|held| select(&scores, held))
        .collect();
    let folds = folds(&pool, candidates, &predicted, &selections);
    let held_out = held_out_predictions(&pool, &predicted, &selections);
    let in_sample = candidates
        .iter()
        .zip(&predicted)
        .enumerate()
        .map(|(c, (candidate, p))| scores.in_sample(&pool, c, &candidate.name, p))
        .collect();
    let baseline_predicted = match baseline {
        Some(b) => Some((b, predictions(frames, &b.options)?)),
        None => None,
    };
    let held_out_by_sequence = baseline_predicted.as_ref().map(|(b, p)| {
        SequenceTable::new(
            ("held-out", &b.name),
            sequence,
            &pool.stereo,
            &pool.reference,
            &held_out,
            p,
        )
    });
    let baseline = baseline_predicted
        .map(|(b, p)| Scores::new(&pool, &[p.as_slice()]).in_sample(&pool, 0, &b.name, &p));
    Ok(CvReport {
        folds,
        before: pool.on_all(&pool.stereo),
        cross_validated: pool.on_all(&held_out),
        baseline,
        in_sample,
        held_out_by_sequence,
        sequences: pool.sequences,
    })
}

/// Each fold's choice (`selections[h]` holds out sequence h) with its
/// held-out sequence's figures before and after.
fn folds(
    pool: &Pool,
    candidates: &[Candidate],
    predicted: &[Vec<Vec<f32>>],
    selections: &[Selection],
) -> Vec<Fold> {
    selections
        .iter()
        .enumerate()
        .map(|(h, s)| {
            let fold = Fold {
                held_out: pool.sequences[h].clone(),
                frames: pool.frames_of(h),
                selected: candidates[s.candidate].name.clone(),
                training_objective: s.training_objective,
                held_out_before: pool.before_by_sequence[h].clone(),
                held_out_after: pool.on_sequence(&predicted[s.candidate], h),
                harmless_in_training: s.harmless,
            };
            debug!(held_out = %fold.held_out, selected = %fold.selected,
                   harmless = fold.harmless_in_training, "cross-validation fold");
            fold
        })
        .collect()
}

/// Every frame's predictions under the choice of the fold that holds its
/// sequence out: what the cross-validated table pools.
fn held_out_predictions(
    pool: &Pool,
    predicted: &[Vec<Vec<f32>>],
    selections: &[Selection],
) -> Vec<Vec<f32>> {
    (0..pool.frames())
        .map(|i| predicted[selections[pool.sequence_of(i)].candidate][i].clone())
        .collect()
}
