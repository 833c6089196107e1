//! The steps after the depth is known: hold-out split, GDC, and the
//! per-range statistics. Runs on a GDC pool worker.

use std::time::{Duration, Instant};

use tracing::warn;

use super::holdout;
use super::options::Options;
use super::outcome::Statistics;
use crate::camera::Calibration;
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::gdc::{self, Diagnostics};
use crate::stats::{range_stats, DEFAULT_EDGES};

/// What [`correct_and_measure`] produces.
#[derive(Debug)]
pub struct Measured {
    pub corrected: Option<DepthMap>,
    pub stats: Statistics,
    pub diagnostics: Option<Diagnostics>,
    pub warnings: Vec<String>,
    pub gdc: Duration,
}

/// GDC (when `run_gdc` and there are landmarks) and the statistics of the
/// depth before and after it. A GDC failure that is not the caller's fault
/// leaves the depth uncorrected, with a warning; `stop()` ends GDC early
/// (deadline passed, caller gone) with `DeadlineExceeded`.
pub fn correct_and_measure(
    depth: &DepthMap,
    calib: &Calibration,
    lidar: Option<&DepthMap>,
    ground_truth: Option<&DepthMap>,
    options: &Options,
    run_gdc: bool,
    stop: &(dyn Fn() -> bool + Sync),
) -> Result<Measured> {
    let mut out = Measured {
        corrected: None,
        stats: Statistics::default(),
        diagnostics: None,
        warnings: Vec::new(),
        gdc: Duration::ZERO,
    };
    let mut landmarks = None;
    if let Some(lidar) = lidar {
        if lidar.count_valid() == 0 {
            out.warnings
                .push("no LiDAR point falls inside the image".into());
        } else {
            out.stats.stereo_vs_lidar = Some(range_stats(depth, lidar, None, &DEFAULT_EDGES)?);
        }
        let (keep, held) = holdout::split(lidar, options.holdout_fraction, options.holdout_seed);
        if run_gdc {
            if keep.count_valid() == 0 {
                out.warnings
                    .push("GDC skipped: no LiDAR landmark in the image".into());
            } else {
                let t0 = Instant::now();
                match gdc::correct_until(depth, calib, &keep, &options.gdc_options, stop) {
                    Ok(c) => {
                        if c.diagnostics.landmarks_used == 0 {
                            out.warnings
                                .push("GDC: no landmark in range: depth unchanged".into());
                        }
                        out.diagnostics = Some(c.diagnostics);
                        out.corrected = Some(c.depth);
                    }
                    Err(e @ (Error::Invalid { .. } | Error::DeadlineExceeded(_))) => return Err(e),
                    Err(e) => {
                        warn!(error = %e, "GDC failed; returning the stereo depth");
                        out.warnings.push(format!("GDC skipped: {e}"));
                    }
                }
                out.gdc = t0.elapsed();
            }
        }
        if options.holdout_fraction > 0.0 && held.count_valid() > 0 {
            out.stats.stereo_vs_holdout = Some(range_stats(depth, &held, None, &DEFAULT_EDGES)?);
            if let Some(c) = &out.corrected {
                out.stats.corrected_vs_holdout = Some(range_stats(c, &held, None, &DEFAULT_EDGES)?);
            }
        }
        landmarks = Some(keep);
    }
    if let Some(gt) = ground_truth {
        // Landmark pixels are excluded: GDC pins them, so they say nothing
        // about the correction (the reference protocol does the same).
        let mask: Option<Vec<bool>> = landmarks
            .as_ref()
            .filter(|_| out.corrected.is_some())
            .map(|l| l.data.iter().map(|&v| v <= 0.0).collect());
        out.stats.stereo_vs_ground_truth =
            Some(range_stats(depth, gt, mask.as_deref(), &DEFAULT_EDGES)?);
        if let Some(c) = &out.corrected {
            out.stats.corrected_vs_ground_truth =
                Some(range_stats(c, gt, mask.as_deref(), &DEFAULT_EDGES)?);
        }
    }
    Ok(out)
}
