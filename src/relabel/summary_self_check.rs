//! The frames' self-checks pooled over a job (a drive): per range bin, the
//! median of the frames' estimated changes, how many frames and held-out
//! points are behind it, and how many frames' intervals said harm. Read
//! from the frames' `stats/ID.json`, so a resumed or sharded job pools the
//! same frames as one that ran in one go.

use serde::Serialize;

use crate::correction::self_check::SelfCheck;
use crate::stats::median_in_place;

/// One bin of the pooled self-check.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PooledBin {
    pub lo: f64,
    pub hi: f64,
    /// Frames with an estimate in the bin, and their held-out points.
    pub frames: usize,
    pub points: usize,
    /// The median of those frames' estimated changes, and of their
    /// changes spread over the pixels (`pixel_change`).
    pub median_change: Option<f64>,
    pub median_pixel_change: Option<f64>,
    /// Frames whose interval lay above zero.
    pub harmed_frames: usize,
}

/// The pooled self-check of a job's frames.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SelfCheckPooled {
    /// Frames that had a self-check.
    pub frames: usize,
    pub bins: Vec<PooledBin>,
}

/// Pools `checks` (one a frame that had one); `None` without any.
pub fn pool(checks: &[SelfCheck]) -> Option<SelfCheckPooled> {
    let first = checks.first()?;
    let bins = first
        .bins
        .iter()
        .enumerate()
        .map(|(k, b0)| {
            let in_bin = || checks.iter().filter_map(|c| c.bins.get(k));
            let mut changes: Vec<f64> = in_bin().filter_map(|b| b.change).collect();
            let mut spread: Vec<f64> = in_bin().filter_map(|b| b.pixel_change).collect();
            PooledBin {
                lo: b0.lo,
                hi: b0.hi,
                frames: changes.len(),
                points: in_bin()
                    .filter(|b| b.change.is_some())
                    .map(|b| b.points)
                    .sum(),
                median_change: median_in_place(&mut changes),
                median_pixel_change: median_in_place(&mut spread),
                harmed_frames: in_bin().filter(|b| b.harm).count(),
            }
        })
        .collect();
    Some(SelfCheckPooled {
        frames: checks.len(),
        bins,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::correction::self_check::{HoldOut, SelfCheckBin};

    fn check(change: Option<f64>, harm: bool) -> SelfCheck {
        let pixel_change = change.map(|c| c / 2.0);
        SelfCheck {
            hold_out: HoldOut::OwnSweep,
            bins: vec![SelfCheckBin {
                lo: 20.0,
                hi: 30.0,
                points: 40,
                stereo_median: None,
                corrected_median: None,
                change,
                change_low: None,
                change_high: None,
                band_share: change.map(|_| 0.5),
                pixel_change,
                harm,
            }],
        }
    }

    #[test]
    fn the_median_change_counts_only_frames_with_an_estimate() {
        assert_eq!(pool(&[]), None);
        let p = pool(&[
            check(Some(-0.5), false),
            check(None, false),
            check(Some(0.2), true),
            check(Some(-0.1), false),
        ])
        .unwrap();
        assert_eq!(p.frames, 4);
        let b = &p.bins[0];
        assert_eq!((b.frames, b.points, b.harmed_frames), (3, 120, 1));
        assert_eq!(b.median_change, Some(-0.1));
        assert_eq!(b.median_pixel_change, Some(-0.05));
    }
}
