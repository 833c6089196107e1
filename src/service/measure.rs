//! The steps after the depth is known, on a GDC pool worker: the seeded
//! hold-out split, then the frame's correction and evaluation by
//! [`crate::correction`], then the statistics a response carries.

use std::time::Duration;

use super::holdout;
use super::options::Options;
use super::outcome::Statistics;
use crate::correction::rig::{self, RigEstimate, RigSettings};
use crate::correction::self_check::{self, SelfCheck};
use crate::correction::{self, FrameMaps, OnGdcError, Samples, Warning};
use crate::depth::DepthMap;
use crate::error::Result;
use crate::gdc::Diagnostics;
use crate::stats::RangeStats;

/// What [`correct_and_measure`] produces.
#[derive(Debug)]
pub(crate) struct FrameMeasurement {
    pub corrected: Option<DepthMap>,
    pub stats: Statistics,
    pub diagnostics: Option<Diagnostics>,
    /// The rig estimate from the landmarks, whether or not GDC ran.
    pub rig: Option<RigEstimate>,
    /// The correction's estimate of its own error, with the time it took
    /// (part of `gdc`).
    pub self_check: Option<SelfCheck>,
    pub self_check_time: Duration,
    pub warnings: Vec<String>,
    pub gdc: Duration,
}

/// The before (and, with a correction, after) statistics of the
/// evaluated pixels against `reference` ([`correction::evaluation_mask`]).
fn evaluate(
    stereo: &DepthMap,
    corrected: Option<&DepthMap>,
    landmarks: Option<&DepthMap>,
    reference: &DepthMap,
) -> Result<(RangeStats, Option<RangeStats>)> {
    let samples = Samples::of(stereo, corrected.unwrap_or(stereo), landmarks, reference)?;
    let (before, after) = samples.stats();
    Ok((before, corrected.map(|_| after)))
}

/// A run's maps after decoding and the model: the frame's maps (its
/// `landmarks` the request's whole sparse LiDAR, before the hold-out
/// split) and the full scan to evaluate against.
#[derive(Clone, Copy, Debug)]
pub(crate) struct MeasureInput<'a> {
    pub frame: FrameMaps<'a>,
    pub ground_truth: Option<&'a DepthMap>,
}

/// GDC (when `run_gdc` and there are landmarks) and the statistics of the
/// depth before and after it. A GDC failure that is not the caller's fault
/// leaves the depth uncorrected, with a warning; `stop()` ends GDC early
/// (deadline passed, caller gone) with `DeadlineExceeded`.
pub(crate) fn correct_and_measure(
    input: MeasureInput<'_>,
    options: &Options,
    run_gdc: bool,
    stop: &(dyn Fn() -> bool + Sync),
) -> Result<FrameMeasurement> {
    let MeasureInput {
        frame,
        ground_truth,
    } = input;
    let FrameMaps {
        stereo: depth,
        calib,
        landmarks: lidar,
        disparity_std,
        ..
    } = frame;
    let mut stats = Statistics::default();
    let mut warnings = Vec::new();
    // The landmarks: the LiDAR without its held-out pixels.
    let split = lidar.map(|l| holdout::split(l, options.holdout_fraction, options.holdout_seed));
    if let Some(lidar) = lidar {
        if lidar.count_valid() == 0 {
            warnings.push(Warning::NoLidarInImage);
        } else {
            stats.stereo_vs_lidar = Some(evaluate(depth, None, None, lidar)?.0);
        }
    }
    let landmarks = split.as_ref().map(|(keep, _)| keep);
    let to_correct = frame.with_landmarks(landmarks.filter(|_| run_gdc));
    let c = correction::correct_frame(
        to_correct,
        &options.gdc_options,
        OnGdcError::KeepStereo,
        stop,
    )?;
    warnings.extend(c.warnings.iter().cloned());
    let rig = c.rig.or_else(|| {
        let l = landmarks.filter(|_| !run_gdc)?;
        rig::estimate(depth, l, calib.fb(), disparity_std, &RigSettings::default())
    });
    let corrected = c.corrected.as_ref();
    let (self_check, self_check_time) = if options.self_check {
        let ran = corrected.is_some();
        self_check::advisory(to_correct, &options.gdc_options, ran, stop, &mut warnings)?
    } else {
        (None, Duration::ZERO)
    };
    if let Some((keep, held)) = &split {
        if options.holdout_fraction > 0.0 && held.count_valid() > 0 {
            let (before, after) = evaluate(depth, corrected, Some(keep), held)?;
            stats.stereo_vs_holdout = Some(before);
            stats.corrected_vs_holdout = after;
        }
    }
    if let Some(gt) = ground_truth {
        let (before, after) = evaluate(depth, corrected, landmarks, gt)?;
        stats.stereo_vs_ground_truth = Some(before);
        stats.corrected_vs_ground_truth = after;
    }
    Ok(FrameMeasurement {
        stats,
        warnings: warnings.iter().map(|w| w.to_string()).collect(),
        gdc: c.elapsed + self_check_time,
        self_check,
        self_check_time,
        diagnostics: c.diagnostics,
        rig,
        corrected: c.corrected,
    })
}
