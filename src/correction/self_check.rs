//! The correction's estimate of its own error, without ground truth.
//!
//! GDC runs a second time with some landmarks held out, and the held-out
//! points say how the stereo and that correction err there:
//!
//! - with other sweeps merged, the frame's **own sweep** is held out and
//!   predicted from the other sweeps alone (its points lie where the
//!   others' do not, as the scored pixels do);
//! - without them, the landmarks of every fourth **block of columns**.
//!
//! The held-out run cuts GDC's elevation band to the kept landmarks'
//! envelope and a margin, where the held-out points are, which makes it
//! cheaper than the correction's own run.
//!
//! Per range bin (by the held-out point's LiDAR depth) it reports the
//! median absolute error of the stereo and of the held-out correction, the
//! relative change with a bootstrap interval, the number of points, and the
//! share of the bin's stereo pixels inside the landmarks' elevation band
//! (outside it GDC extrapolates), and the change spread over the bin's
//! pixels (those outside the band counted as unchanged). The estimate is
//! advisory: its ranking of frames and bins agrees only in part with the
//! truth, the held-out change reads gains too large and the spread one too
//! small (docs/accuracy.md, "Self-check").

use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use super::envelope::{elevation, envelope};
use super::frame::{correct_frame, OnGdcError};
use super::maps::FrameMaps;
use super::sweeps;
use super::warning::Warning;
use crate::camera::Calibration;
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::gdc::GdcOptions;
use crate::stats::moments::median_in_place;
use crate::stats::{bin_of, DEFAULT_EDGES};

/// Fewer held-out points than this in a bin give no estimate there.
pub const MIN_POINTS: usize = 20;
/// Width of a column block (px); every [`BLOCK_PERIOD`]th block is held out.
pub const BLOCK_COLUMNS: usize = 32;
pub const BLOCK_PERIOD: usize = 4;
/// Bootstrap resamples for the interval, and the most points a bin's
/// bootstrap draws from (an even stride of the bin's points beyond it),
/// which bounds its cost whatever the frame.
const RESAMPLES: usize = 200;
const BOOTSTRAP_POINTS: usize = 1000;
/// The interval's coverage: the 5th and 95th percentiles.
const INTERVAL: (f64, f64) = (0.05, 0.95);
/// The landmarks' elevation band leaves this share out at each end (stray
/// points must not widen it).
const BAND_TRIM: f64 = 0.005;
/// Degrees the held-out run's band reaches past the kept landmarks'
/// elevation envelope ([`held_out_options`]).
pub const HELD_OUT_BAND_MARGIN: f64 = 2.0;
/// The band share samples every this many rows and columns.
pub const BAND_STRIDE: usize = 4;

/// Which landmarks the self-check held out.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, utoipa::ToSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum HoldOut {
    /// The frame's own sweep, predicted from the other sweeps alone.
    OwnSweep,
    /// The landmarks in every fourth block of 32 image columns.
    ColumnBlocks,
}

impl HoldOut {
    pub fn name(self) -> &'static str {
        match self {
            HoldOut::OwnSweep => "own_sweep",
            HoldOut::ColumnBlocks => "column_blocks",
        }
    }
}

/// One range bin's estimate. The medians and changes are absent below
/// [`MIN_POINTS`] held-out points.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SelfCheckBin {
    /// The bin [lo, hi) in metres, by the held-out point's LiDAR depth.
    pub lo: f64,
    pub hi: f64,
    /// Held-out LiDAR points in the bin.
    pub points: usize,
    /// Median absolute error of the stereo depth at them (m).
    pub stereo_median: Option<f64>,
    /// Median absolute error of the correction that did not see them (m).
    pub corrected_median: Option<f64>,
    /// Relative change of the median error, corrected against stereo
    /// (-0.2: 20% smaller); positive means the correction did harm there.
    pub change: Option<f64>,
    /// The change's 90% bootstrap interval over the held-out points.
    pub change_low: Option<f64>,
    pub change_high: Option<f64>,
    /// Share of the bin's stereo pixels (by stereo depth) whose point lies
    /// inside the landmarks' elevation band, over a grid of every 4th row
    /// and column; absent below 100 pixels of that grid.
    pub band_share: Option<f64>,
    /// `change` spread over the bin's pixels: `change * band_share`, the
    /// pixels outside the band counted as unchanged. It ranks frames and
    /// bins better than `change`; it reads a gain too small where `change`
    /// reads it too large (docs/accuracy.md, Self-check).
    pub pixel_change: Option<f64>,
    /// The whole interval lies above zero: the held-out points say the
    /// correction made this range worse.
    pub harm: bool,
}

/// A frame's self-check.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct SelfCheck {
    pub hold_out: HoldOut,
    /// One per 10 m bin of the default edges (0-80 m).
    pub bins: Vec<SelfCheckBin>,
}

impl SelfCheck {
    /// The bins whose interval says the correction did harm.
    pub fn harmed(&self) -> impl Iterator<Item = &SelfCheckBin> {
        self.bins.iter().filter(|b| b.harm)
    }
}

/// A table of the bins with an estimate, for people.
impl std::fmt::Display for SelfCheck {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let pct = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{:+.1}%", 100.0 * v));
        writeln!(
            f,
            "{:>8} {:>7} {:>8} {:>9} {:>8} {:>18} {:>8}  held out: {}",
            "range",
            "points",
            "stereo",
            "corrected",
            "change",
            "90% interval",
            "pixels",
            self.hold_out.name()
        )?;
        for b in self.bins.iter().filter(|b| b.change.is_some()) {
            let m = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.3}"));
            writeln!(
                f,
                "{:>8} {:>7} {:>8} {:>9} {:>8} {:>18} {:>8}{}",
                format!("{}-{}", b.lo, b.hi),
                b.points,
                m(b.stereo_median),
                m(b.corrected_median),
                pct(b.change),
                format!("{} .. {}", pct(b.change_low), pct(b.change_high)),
                pct(b.pixel_change),
                if b.harm { "  harm" } else { "" }
            )?;
        }
        Ok(())
    }
}

/// The landmarks kept and those held out by `h`; `None` when the frame
/// has nothing to hold out that way (no landmark, or no other sweep for
/// [`HoldOut::OwnSweep`]).
pub fn split(h: HoldOut, maps: &FrameMaps<'_>, opts: &GdcOptions) -> Option<(DepthMap, DepthMap)> {
    let own = maps.landmarks?;
    match h {
        HoldOut::ColumnBlocks => {
            let w = own.width;
            let mut kept = own.clone();
            let mut held = DepthMap::zeros(own.width, own.height);
            for (i, d) in kept.data.iter_mut().enumerate() {
                if (i % w / BLOCK_COLUMNS) % BLOCK_PERIOD == 1 && DepthMap::valid(*d) {
                    held.data[i] = *d;
                    *d = 0.0;
                }
            }
            (held.count_valid() > 0).then_some((kept, held))
        }
        HoldOut::OwnSweep => {
            let settings = opts.sweeps.filter(|_| !maps.sweeps.is_empty())?;
            // The other sweeps become the landmark map on their own, merged
            // into an empty map as they are merged beside an own sweep; with
            // no own landmark, the merge's consistency test has nothing to
            // test against.
            let empty = DepthMap::zeros(own.width, own.height);
            let (merged, _) =
                sweeps::merge(&empty, maps.stereo, maps.calib, maps.sweeps, &settings);
            (merged.count_valid() > 0).then(|| (merged, own.clone()))
        }
    }
}

/// The hold-out a frame gets: its own sweep when other sweeps take part
/// in its correction, else column blocks.
pub fn hold_out_for(maps: &FrameMaps<'_>, opts: &GdcOptions) -> HoldOut {
    if opts.sweeps.is_some() && !maps.sweeps.is_empty() {
        HoldOut::OwnSweep
    } else {
        HoldOut::ColumnBlocks
    }
}

/// The held-out run's settings: the caller's, with GDC's elevation band
/// cut to the kept landmarks' envelope widened by [`HELD_OUT_BAND_MARGIN`].
/// The held-out points lie inside that envelope (the same beams, or the
/// other sweeps' beams around them), and the pixels far above or below it
/// change their correction there little, but they are most of the
/// graph's nodes: the cut makes the run cheaper than the correction's own
/// (docs/measurements.md#self-check has both, and what the cut changes).
fn held_out_options(opts: &GdcOptions, kept: &DepthMap, calib: &Calibration) -> GdcOptions {
    let mut o = opts.clone();
    if let Some(env) = envelope(kept, calib, BAND_TRIM) {
        let [lo, hi] = opts.band.unwrap_or([-90.0, 90.0]);
        let (lo, hi) = (
            lo.max(env[0] - HELD_OUT_BAND_MARGIN),
            hi.min(env[1] + HELD_OUT_BAND_MARGIN),
        );
        if lo < hi {
            o.band = Some([lo, hi]);
        }
    }
    o
}

/// The correction of `maps` with `kept` as its landmarks (and, for
/// [`HoldOut::OwnSweep`], no other sweeps: they are in `kept`).
pub fn correct_without(
    h: HoldOut,
    maps: &FrameMaps<'_>,
    kept: &DepthMap,
    opts: &GdcOptions,
    stop: &(dyn Fn() -> bool + Sync),
) -> Result<Option<DepthMap>> {
    let maps = match h {
        HoldOut::OwnSweep => maps.with_landmarks(Some(kept)).with_sweeps(&[]),
        HoldOut::ColumnBlocks => maps.with_landmarks(Some(kept)),
    };
    let opts = held_out_options(opts, kept, maps.calib);
    Ok(correct_frame(maps, &opts, OnGdcError::Fail, stop)?.corrected)
}

/// Absolute errors of the stereo and the held-out correction at the
/// held-out points of one bin.
#[derive(Clone, Debug, Default)]
pub(crate) struct HeldErrors {
    pub before: Vec<f64>,
    pub after: Vec<f64>,
}

impl HeldErrors {
    pub(crate) fn push(&mut self, stereo: f32, corrected: f32, truth: f32) {
        self.before.push(f64::from((stereo - truth).abs()));
        self.after.push(f64::from((corrected - truth).abs()));
    }

    pub(crate) fn extend(&mut self, o: &HeldErrors) {
        self.before.extend_from_slice(&o.before);
        self.after.extend_from_slice(&o.after);
    }

    /// The relative change of the median absolute error; `None` below
    /// `min` points (and at least one).
    pub(crate) fn change(&self, min: usize) -> Option<f64> {
        if self.before.len() < min.max(1) {
            return None;
        }
        change_of(&mut self.before.clone(), &mut self.after.clone()).map(|m| m.2)
    }
}

/// Per bin of `edges`, the errors at the held-out points (by their depth).
pub(crate) fn held_errors(
    stereo: &DepthMap,
    corrected: &DepthMap,
    held: &DepthMap,
    edges: &[f64],
) -> Vec<HeldErrors> {
    let mut bins = vec![HeldErrors::default(); edges.len() - 1];
    for (i, &t) in held.data.iter().enumerate() {
        let s = stereo.data[i];
        if DepthMap::valid(t) && DepthMap::valid(s) {
            if let Some(b) = bin_of(edges, f64::from(t)) {
                bins[b].push(s, corrected.data[i], t);
            }
        }
    }
    bins
}

fn change_of(before: &mut [f64], after: &mut [f64]) -> Option<(f64, f64, f64)> {
    let b = median_in_place(before)?;
    let a = median_in_place(after)?;
    (b > 0.0).then(|| (b, a, (a - b) / b))
}

/// The relative change's bootstrap interval: resampled pairs, a fixed
/// seed per bin, so a frame's answer is the same on every run.
fn interval(e: &HeldErrors, seed: u64) -> Option<(f64, f64)> {
    let n = e.before.len();
    let stride = n.div_ceil(BOOTSTRAP_POINTS).max(1);
    let idx: Vec<usize> = (0..n).step_by(stride).collect();
    let mut rng = fastrand::Rng::with_seed(seed);
    let (mut b, mut a) = (vec![0.0; idx.len()], vec![0.0; idx.len()]);
    let mut changes = Vec::with_capacity(RESAMPLES);
    for _ in 0..RESAMPLES {
        for k in 0..idx.len() {
            let j = idx[rng.usize(..idx.len())];
            b[k] = e.before[j];
            a[k] = e.after[j];
        }
        if let Some((_, _, c)) = change_of(&mut b, &mut a) {
            changes.push(c);
        }
    }
    if changes.len() < RESAMPLES / 2 {
        return None;
    }
    changes.sort_by(f64::total_cmp);
    let at = |q: f64| changes[((changes.len() - 1) as f64 * q).round() as usize];
    Some((at(INTERVAL.0), at(INTERVAL.1)))
}

/// Per bin of `edges`, the share of the stereo pixels inside `band`
/// (elevation, degrees), over every [`BAND_STRIDE`]th row and column (a
/// share needs no more, and every pixel's elevation would cost a third of
/// a GDC run); `None` below 100 pixels sampled.
pub(crate) fn band_shares(maps: &FrameMaps<'_>, band: [f64; 2], edges: &[f64]) -> Vec<Option<f64>> {
    let stereo = maps.stereo;
    let mut counts = vec![(0usize, 0usize); edges.len() - 1];
    for v in (0..stereo.height).step_by(BAND_STRIDE) {
        for u in (0..stereo.width).step_by(BAND_STRIDE) {
            let i = v * stereo.width + u;
            let z = stereo.data[i];
            if !DepthMap::valid(z) {
                continue;
            }
            let Some(b) = bin_of(edges, f64::from(z)) else {
                continue;
            };
            let e = elevation(maps.calib, stereo.width, i, f64::from(z));
            counts[b].0 += usize::from(e >= band[0] && e < band[1]);
            counts[b].1 += 1;
        }
    }
    counts
        .into_iter()
        .map(|(inside, all)| (all >= 100).then(|| inside as f64 / all as f64))
        .collect()
}

/// The bins' figures from the held-out errors and band shares.
fn bins(errors: Vec<HeldErrors>, shares: &[Option<f64>], edges: &[f64]) -> Vec<SelfCheckBin> {
    errors
        .into_iter()
        .enumerate()
        .map(|(k, mut e)| {
            let points = e.before.len();
            // The interval first: the medians reorder the errors in place,
            // which would unpair them.
            let (ci, medians) = if points >= MIN_POINTS {
                let ci = interval(&e, k as u64 + 1);
                (ci, change_of(&mut e.before, &mut e.after))
            } else {
                (None, None)
            };
            let band_share = shares.get(k).copied().flatten();
            SelfCheckBin {
                lo: edges[k],
                hi: edges[k + 1],
                points,
                stereo_median: medians.map(|m| m.0),
                corrected_median: medians.map(|m| m.1),
                change: medians.map(|m| m.2),
                change_low: ci.map(|c| c.0),
                change_high: ci.map(|c| c.1),
                band_share,
                pixel_change: medians.zip(band_share).map(|(m, s)| m.2 * s),
                harm: medians.is_some() && ci.is_some_and(|c| c.0 > 0.0),
            }
        })
        .collect()
}

/// The self-check of a frame whose correction used `maps` and `opts`:
/// one more GDC run, on the landmarks [`hold_out_for`] keeps. `None` when
/// the frame has no landmark to hold out. Returns the time it took beside
/// it.
pub fn self_check(
    maps: FrameMaps<'_>,
    opts: &GdcOptions,
    stop: &(dyn Fn() -> bool + Sync),
) -> Result<(Option<SelfCheck>, Duration)> {
    let t0 = Instant::now();
    let h = hold_out_for(&maps, opts);
    let Some((kept, held)) = split(h, &maps, opts) else {
        return Ok((None, t0.elapsed()));
    };
    let check = correct_without(h, &maps, &kept, opts, stop)?
        .map(|corrected| estimate(h, &maps, &corrected, &held));
    Ok((check, t0.elapsed()))
}

/// [`self_check`] as a front end takes it: advisory, so a failure other
/// than a passed deadline leaves it out, with a warning in `warnings`, and
/// the correction stands. Nothing to check when GDC did not run
/// (`corrected` false).
pub fn advisory(
    maps: FrameMaps<'_>,
    opts: &GdcOptions,
    corrected: bool,
    stop: &(dyn Fn() -> bool + Sync),
    warnings: &mut Vec<Warning>,
) -> Result<(Option<SelfCheck>, Duration)> {
    if !corrected {
        return Ok((None, Duration::ZERO));
    }
    match self_check(maps, opts, stop) {
        Ok(c) => Ok(c),
        Err(e @ Error::DeadlineExceeded(_)) => Err(e),
        Err(e) => {
            tracing::warn!(error = %e, "self-check failed; left out");
            warnings.push(Warning::SelfCheckFailed(e.to_string()));
            Ok((None, Duration::ZERO))
        }
    }
}

/// What `corrected`, made without the `held` landmarks by hold-out `h`,
/// says of the correction of `maps`.
pub(crate) fn estimate(
    h: HoldOut,
    maps: &FrameMaps<'_>,
    corrected: &DepthMap,
    held: &DepthMap,
) -> SelfCheck {
    let edges = &DEFAULT_EDGES[..];
    let errors = held_errors(maps.stereo, corrected, held, edges);
    let band = maps
        .landmarks
        .and_then(|l| envelope(l, maps.calib, BAND_TRIM));
    let shares = band.map_or_else(
        || vec![None; edges.len() - 1],
        |b| band_shares(maps, b, edges),
    );
    SelfCheck {
        hold_out: h,
        bins: bins(errors, &shares, edges),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn errors(pairs: &[(f64, f64)]) -> HeldErrors {
        HeldErrors {
            before: pairs.iter().map(|p| p.0).collect(),
            after: pairs.iter().map(|p| p.1).collect(),
        }
    }

    #[test]
    fn a_bin_halved_everywhere_has_change_minus_half_and_a_tight_interval() {
        let pairs: Vec<(f64, f64)> = (1..=50).map(|i| (i as f64, i as f64 / 2.0)).collect();
        let b = bins(vec![errors(&pairs)], &[Some(0.5)], &[0.0, 10.0]);
        let b = &b[0];
        assert_eq!(b.points, 50);
        assert!((b.change.unwrap() + 0.5).abs() < 1e-12);
        // every resample halves its median too
        assert!((b.change_low.unwrap() + 0.5).abs() < 1e-12);
        assert!((b.change_high.unwrap() + 0.5).abs() < 1e-12);
        assert!(!b.harm);
        assert_eq!(b.band_share, Some(0.5));
        assert!((b.pixel_change.unwrap() + 0.25).abs() < 1e-12);
    }

    #[test]
    fn harm_needs_the_whole_interval_above_zero_and_enough_points() {
        let worse: Vec<(f64, f64)> = (1..=40).map(|i| (1.0, 1.0 + i as f64 / 10.0)).collect();
        let b = &bins(vec![errors(&worse)], &[], &[0.0, 10.0])[0];
        assert!(b.change.unwrap() > 0.0 && b.change_low.unwrap() > 0.0 && b.harm);
        let few = &bins(vec![errors(&worse[..MIN_POINTS - 1])], &[], &[0.0, 10.0])[0];
        assert_eq!((few.change, few.change_low, few.harm), (None, None, false));
        // half better, half worse: the interval straddles zero
        let mixed: Vec<(f64, f64)> = (0..200)
            .map(|i| if i % 2 == 0 { (1.0, 0.5) } else { (1.0, 1.5) })
            .collect();
        let m = &bins(vec![errors(&mixed)], &[], &[0.0, 10.0])[0];
        assert!(m.change_low.unwrap() < 0.0 && m.change_high.unwrap() > 0.0 && !m.harm);
    }

    #[test]
    fn the_interval_is_deterministic_and_contains_the_estimate() {
        let pairs: Vec<(f64, f64)> = (0..3000)
            .map(|i| (1.0 + (i % 17) as f64, 0.5 + (i % 13) as f64))
            .collect();
        let e = errors(&pairs);
        let a = interval(&e, 3).unwrap();
        assert_eq!(a, interval(&e, 3).unwrap());
        let c = bins(vec![e], &[], &[0.0, 10.0])[0].change.unwrap();
        assert!(a.0 <= c && c <= a.1, "{a:?} {c}");
    }

    use crate::camera::Calibration;
    use crate::correction::landmarks;
    use crate::kitti::parse_object_calib;
    use crate::lidar::{BeamFilter, Scan};
    use crate::synthetic::{disparity_biased, render_frame};

    /// A synthetic frame: stereo biased by 0.5 px of disparity, its
    /// calibration, and the exact 4-beam landmarks.
    fn frame() -> (DepthMap, Calibration, DepthMap) {
        let f = render_frame(320, 160).unwrap();
        let calib = parse_object_calib("calib", &f.calib).unwrap();
        let stereo = disparity_biased(&f.truth, calib.fb(), 0.5);
        let scan = Scan {
            points: f.scan.clone(),
            dropped_non_finite: 0,
        };
        let size = (stereo.width, stereo.height);
        let sparse = landmarks::landmarks(&scan, Some(&BeamFilter::four_beam()), &calib, size);
        (stereo, calib, sparse)
    }

    #[test]
    fn the_held_out_run_cuts_the_band_to_the_landmarks_envelope() {
        let (_, calib, sparse) = frame();
        let opts = GdcOptions::default();
        let env = envelope(&sparse, &calib, BAND_TRIM).unwrap();
        let cut = held_out_options(&opts, &sparse, &calib);
        let [lo, hi] = cut.band.unwrap();
        let [olo, ohi] = opts.band.unwrap();
        assert_eq!(lo, olo.max(env[0] - HELD_OUT_BAND_MARGIN));
        assert_eq!(hi, ohi.min(env[1] + HELD_OUT_BAND_MARGIN));
        // 4 beams span under 3 degrees: the cut is narrower than the band
        assert!(hi - lo < ohi - olo, "{lo} {hi}");
        // only the band changes
        assert_eq!(
            GdcOptions {
                band: opts.band,
                ..cut
            },
            opts
        );
        // without landmarks there is nothing to cut to
        let empty = DepthMap::zeros(sparse.width, sparse.height);
        assert_eq!(held_out_options(&opts, &empty, &calib), opts);
    }

    #[test]
    fn column_blocks_hold_out_every_fourth_block_and_keep_the_rest() {
        let (stereo, calib, _) = frame();
        let (w, h) = (stereo.width, stereo.height);
        let own = DepthMap::from_vec(w, h, vec![10.0; w * h]).unwrap();
        let maps = FrameMaps::new(&stereo, &calib).with_landmarks(Some(&own));
        let (kept, held) = split(HoldOut::ColumnBlocks, &maps, &GdcOptions::default()).unwrap();
        // 320 columns: blocks 1, 5 and 9 (of 32 columns) are held out
        assert_eq!(held.count_valid(), 3 * BLOCK_COLUMNS * h);
        assert_eq!(kept.count_valid() + held.count_valid(), w * h);
        for u in 0..w {
            let is_held = (u / BLOCK_COLUMNS) % BLOCK_PERIOD == 1;
            assert_eq!(DepthMap::valid(held.data[u]), is_held, "column {u}");
            assert_eq!(DepthMap::valid(kept.data[u]), !is_held, "column {u}");
        }
        // without other sweeps there is no own-sweep hold-out
        assert!(split(HoldOut::OwnSweep, &maps, &GdcOptions::default()).is_none());
        assert_eq!(
            hold_out_for(&maps, &GdcOptions::default()),
            HoldOut::ColumnBlocks
        );
    }

    #[test]
    fn a_biased_stereo_gets_a_gain_that_an_independent_gdc_run_confirms() {
        let (stereo, calib, sparse) = frame();
        let opts = GdcOptions::default();
        let maps = FrameMaps::new(&stereo, &calib).with_landmarks(Some(&sparse));
        let (check, _) = self_check(maps, &opts, &|| false).unwrap();
        let check = check.unwrap();
        assert_eq!(check.hold_out, HoldOut::ColumnBlocks);
        assert_eq!(check.bins.len(), DEFAULT_EDGES.len() - 1);
        // The same figures from GDC itself on the kept landmarks, in f64.
        let (kept, held) = split(HoldOut::ColumnBlocks, &maps, &opts).unwrap();
        let cut = held_out_options(&opts, &kept, &calib);
        let direct = crate::gdc::correct(&stereo, &calib, &kept, &cut)
            .unwrap()
            .depth;
        let mut estimated = 0;
        for b in &check.bins {
            let (mut before, mut after) = (Vec::new(), Vec::new());
            for (i, &t) in held.data.iter().enumerate() {
                let z = f64::from(t);
                if DepthMap::valid(t) && DepthMap::valid(stereo.data[i]) && z >= b.lo && z < b.hi {
                    before.push((f64::from(stereo.data[i]) - z).abs());
                    after.push((f64::from(direct.data[i]) - z).abs());
                }
            }
            assert_eq!(b.points, before.len());
            let Some(change) = b.change else { continue };
            estimated += 1;
            let (mb, ma) = (
                median_in_place(&mut before).unwrap(),
                median_in_place(&mut after).unwrap(),
            );
            assert!((change - (ma - mb) / mb).abs() < 1e-6, "{b:?}");
            // exact landmarks of a 0.5 px bias: a large gain, and no harm
            assert!(change < -0.3 && !b.harm, "{b:?}");
            assert!(b.change_low.unwrap() <= change && change <= b.change_high.unwrap());
            // a 320x160 frame samples few pixels per bin for the share
            if let Some(share) = b.band_share {
                assert!((0.0..=1.0).contains(&share));
            }
        }
        assert!(
            check.bins.iter().any(|b| b.band_share.is_some()),
            "{check:?}"
        );
        assert!(estimated >= 2, "{check:?}");
        assert_eq!(check.harmed().count(), 0);
        // the table: a header and one line per bin with an estimate
        let table = check.to_string();
        assert_eq!(table.lines().count(), 1 + estimated, "{table}");
        assert!(table
            .lines()
            .next()
            .unwrap()
            .ends_with("held out: column_blocks"));
        assert!(!table.contains("harm\n"), "{table}");
        // no landmark, no self-check
        let bare = FrameMaps::new(&stereo, &calib);
        assert!(self_check(bare, &opts, &|| false).unwrap().0.is_none());
    }
}
