//! How well a correction can judge itself without ground truth: LiDAR
//! points held out of GDC predict the correction's change of error, and
//! the frame's full scan says what the change really was.
//!
//! Per frame, GDC runs once with every landmark (the correction a caller
//! gets) and once per hold-out without the held-out points. The true
//! change of a range bin is the relative change of the median absolute
//! error at the evaluated pixels (full scan); the estimated change is the
//! same at the held-out points, with the correction that did not see them.
//! The report gives the rank correlation of the two over frames and bins,
//! and per sequence the pooled changes, with the flag a self-check would
//! raise ("the correction makes this range worse").

use std::collections::BTreeMap;
use std::fmt;

use serde::Serialize;

use super::EvalFrame;
use crate::correction::self_check as check;
use crate::correction::{self, landmarks, OnGdcError};
use crate::depth::DepthMap;
use crate::error::Result;
use crate::gdc::GdcOptions;
use crate::kitti::{read_scan, Dataset};
use crate::lidar::BeamFilter;
use crate::stats::moments::median_in_place;
use crate::stats::{self, DEFAULT_EDGES};

/// The range bins the check is scored on (m).
pub const BINS: [(f64, f64); 5] = [
    (0.0, 10.0),
    (10.0, 20.0),
    (20.0, 30.0),
    (30.0, 40.0),
    (40.0, 50.0),
];

/// The bins of [`BINS`] pooled as "20-50 m".
const FAR: [usize; 3] = [2, 3, 4];

/// Which landmarks a hold-out keeps out of GDC.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize)]
pub enum HoldOut {
    /// One inner beam of the four (the third from the bottom): its points
    /// lie between kept beams, as the scored pixels do.
    InnerBeam,
    /// The landmarks in every fourth block of 32 image columns.
    ColumnBlocks,
    /// The frame's own sweep, predicted from its neighbours' sweeps alone
    /// (frames without other sweeps are left out).
    OwnSweep,
}

impl HoldOut {
    pub const ALL: [HoldOut; 3] = [HoldOut::InnerBeam, HoldOut::ColumnBlocks, HoldOut::OwnSweep];

    /// The same hold-out of a response's self-check, when it has it.
    fn served(self) -> Option<check::HoldOut> {
        match self {
            HoldOut::InnerBeam => None,
            HoldOut::ColumnBlocks => Some(check::HoldOut::ColumnBlocks),
            HoldOut::OwnSweep => Some(check::HoldOut::OwnSweep),
        }
    }

    fn name(self) -> &'static str {
        match self {
            HoldOut::InnerBeam => "inner beam",
            HoldOut::ColumnBlocks => "column blocks",
            HoldOut::OwnSweep => "own sweep from the others",
        }
    }
}

/// Absolute errors before (stereo) and after (corrected) at some points.
type Errors = check::HeldErrors;

/// The bin of [`BINS`] of a valid depth: the stats' binning, on the first
/// of the default edges.
fn bin_of(depth: f32) -> Option<usize> {
    stats::bin_of(&DEFAULT_EDGES[..=BINS.len()], f64::from(depth))
}

/// One frame's errors per bin: at the evaluated pixels (the truth) and,
/// per hold-out, at the held-out points.
struct FrameErrors {
    sequence: String,
    truth: Vec<Errors>,
    /// Per bin, the share of the bin's stereo pixels inside the beams'
    /// elevation band (by the stereo depth: no ground truth), where
    /// [`BINS`] has at least 100 of them.
    inside: Vec<Option<f64>>,
    held: BTreeMap<HoldOut, Vec<Errors>>,
    /// What a response would carry for the frame.
    served: Option<check::SelfCheck>,
}

/// The landmarks `h` keeps and those it holds out; `None` when the frame
/// has nothing to hold out that way.
fn split(
    h: HoldOut,
    f: &EvalFrame,
    dataset: &Dataset,
    beams: &BeamFilter,
    opts: &GdcOptions,
) -> Result<Option<(DepthMap, DepthMap)>> {
    let size = (f.stereo.width, f.stereo.height);
    match h {
        HoldOut::InnerBeam => {
            if beams.intervals.len() < 3 {
                return Ok(None);
            }
            let scan = read_scan(&dataset.frame(&f.id).velodyne)?;
            let held = BeamFilter {
                intervals: vec![beams.intervals[2]],
            };
            let kept = BeamFilter {
                intervals: beams
                    .intervals
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| *i != 2)
                    .map(|(_, iv)| *iv)
                    .collect(),
            };
            Ok(Some((
                landmarks::landmarks(&scan, Some(&kept), &f.calib, size),
                landmarks::landmarks(&scan, Some(&held), &f.calib, size),
            )))
        }
        HoldOut::ColumnBlocks | HoldOut::OwnSweep => {
            Ok(h.served().and_then(|h| check::split(h, &f.maps(), opts)))
        }
    }
}

fn frame_errors(
    f: &EvalFrame,
    sequence: &str,
    dataset: &Dataset,
    beams: &BeamFilter,
    opts: &GdcOptions,
) -> Result<FrameErrors> {
    let stop = || false;
    let full = f.correct(opts)?;
    let samples = f.samples(&full)?;
    let mut truth = vec![Errors::default(); BINS.len()];
    for [s, c, r] in &samples.rows {
        if let Some(b) = bin_of(*r) {
            truth[b].push(*s, *c, *r);
        }
    }
    let inside = band_share(f, beams);
    let maps = f.maps();
    // The hold-out a response would use; its run below is the response's.
    let answered = check::hold_out_for(&maps, opts);
    let mut served = None;
    let mut held_errors = BTreeMap::new();
    for h in HoldOut::ALL {
        let Some((kept, held)) = split(h, f, dataset, beams, opts)? else {
            continue;
        };
        let corrected = match h.served() {
            Some(s) => check::correct_without(s, &maps, &kept, opts, &stop)?,
            None => {
                let maps = maps.with_landmarks(Some(&kept));
                correction::correct_frame(maps, opts, OnGdcError::Fail, &stop)?.corrected
            }
        };
        if let (Some(c), true) = (&corrected, h.served() == Some(answered)) {
            served = Some(check::estimate(answered, &maps, c, &held));
        }
        let corrected = corrected.as_ref().unwrap_or(&f.stereo);
        let edges = &DEFAULT_EDGES[..=BINS.len()];
        held_errors.insert(h, check::held_errors(&f.stereo, corrected, &held, edges));
    }
    Ok(FrameErrors {
        sequence: sequence.to_string(),
        truth,
        inside,
        held: held_errors,
        served,
    })
}

/// Per bin, the share of the stereo pixels whose point lies inside the
/// band of `beams`, by the stereo depth.
fn band_share(f: &EvalFrame, beams: &BeamFilter) -> Vec<Option<f64>> {
    let (lo, hi) = beams.band();
    check::band_shares(&f.maps(), [lo, hi], &DEFAULT_EDGES[..=BINS.len()])
}

/// The ranks of `v` from 0, ties taking their mean rank.
fn ranks(v: &[f64]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..v.len()).collect();
    idx.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut r = vec![0.0; v.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && v[idx[j + 1]] == v[idx[i]] {
            j += 1;
        }
        let mean = (i + j) as f64 / 2.0;
        for &k in &idx[i..=j] {
            r[k] = mean;
        }
        i = j + 1;
    }
    r
}

/// Spearman's rank correlation (ties take their mean rank); `None` for
/// fewer than 3 pairs or a constant side.
pub fn spearman(pairs: &[(f64, f64)]) -> Option<f64> {
    if pairs.len() < 3 {
        return None;
    }
    let x = ranks(&pairs.iter().map(|p| p.0).collect::<Vec<_>>());
    let y = ranks(&pairs.iter().map(|p| p.1).collect::<Vec<_>>());
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(&y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
        syy += (b - my) * (b - my);
    }
    (sxx > 0.0 && syy > 0.0).then(|| sxy / (sxx * syy).sqrt())
}

/// Rank correlations, per bin of [`BINS`] and over 20-50 m, of the
/// (true, estimated) pairs `pairs_in(bins)` gives for those bins, each with
/// its number of pairs.
type Correlations = (Vec<(Option<f64>, usize)>, (Option<f64>, usize));

fn correlations(pairs_in: impl Fn(&[usize]) -> Vec<(f64, f64)>) -> Correlations {
    let corr = |bins: &[usize]| {
        let p = pairs_in(bins);
        (spearman(&p), p.len())
    };
    ((0..BINS.len()).map(|b| corr(&[b])).collect(), corr(&FAR))
}

/// One hold-out's figures.
#[derive(Clone, Debug, Serialize)]
pub struct HoldOutReport {
    pub hold_out: HoldOut,
    /// Per bin of [`BINS`]: the rank correlation of estimated and true
    /// change over the frames with at least `min_points` held-out points
    /// there, and how many frames that is.
    pub rank_correlation: Vec<(Option<f64>, usize)>,
    /// The same over the 20-50 m bins together.
    pub rank_correlation_20_50: (Option<f64>, usize),
    /// Per sequence and bin: pooled true change, pooled estimated change,
    /// evaluated pixels, held-out points.
    pub sequences: Vec<SequenceBin>,
    /// Every frame and bin: (true change, estimated change), for a scatter
    /// plot.
    pub pairs: Vec<(usize, f64, f64)>,
    /// At 20-50 m, two signals derived from the hold-out (no ground
    /// truth): each frame's bin given the median estimate of its drive's
    /// frames there, and the mean of the estimate's rank and the band
    /// share's (less share, higher rank).
    pub drive_pooled_20_50: (Option<f64>, usize),
    pub with_band_share_20_50: (Option<f64>, usize),
}

#[derive(Clone, Debug, Serialize)]
pub struct SequenceBin {
    pub sequence: String,
    pub bin: usize,
    pub truth: Option<f64>,
    pub estimate: Option<f64>,
    pub pixels: usize,
    pub points: usize,
}

/// The self-check report over a set of frames.
#[derive(Clone, Debug, Serialize)]
pub struct SelfCheckReport {
    pub min_points: usize,
    pub hold_outs: Vec<HoldOutReport>,
    /// No hold-out: the share of a bin's pixels outside the beams' band as
    /// the estimate (more outside, less gain), ranked against the truth
    /// per bin of [`BINS`], and over 20-50 m.
    pub band_support: Vec<(Option<f64>, usize)>,
    pub band_support_20_50: (Option<f64>, usize),
    /// The self-check a response carries (`correction::self_check`), its
    /// `change` and its `pixel_change` ranked against the truth.
    pub served: Vec<ServedSignal>,
    /// Every frame's figures, for analyses beyond the report's.
    pub frames: Vec<FrameFigures>,
}

/// One field of the served self-check against the truth: per bin of
/// [`BINS`] and over 20-50 m, the rank correlation and the frames.
#[derive(Clone, Debug, Serialize)]
pub struct ServedSignal {
    pub field: &'static str,
    pub rank_correlation: Vec<(Option<f64>, usize)>,
    pub rank_correlation_20_50: (Option<f64>, usize),
}

fn served_signal(
    field: &'static str,
    frames: &[FrameErrors],
    get: impl Fn(&check::SelfCheckBin) -> Option<f64>,
) -> ServedSignal {
    let (rank_correlation, rank_correlation_20_50) = correlations(|bins| {
        frames
            .iter()
            .flat_map(|f| {
                bins.iter().filter_map(|&b| {
                    let served = f.served.as_ref()?.bins.get(b)?;
                    Some((f.truth[b].change(100)?, get(served)?))
                })
            })
            .collect()
    });
    ServedSignal {
        field,
        rank_correlation,
        rank_correlation_20_50,
    }
}

/// One frame's figures per bin of [`BINS`]: the true change (at least 100
/// evaluated pixels), the band share, and per hold-out the estimated change
/// (at least `min_points` held-out points) with its point count.
#[derive(Clone, Debug, Serialize)]
pub struct FrameFigures {
    pub id: String,
    pub sequence: String,
    pub truth: Vec<Option<f64>>,
    pub pixels: Vec<usize>,
    pub band_share: Vec<Option<f64>>,
    pub hold_outs: BTreeMap<HoldOut, Vec<(Option<f64>, usize)>>,
    /// The self-check a response would carry.
    pub served: Option<check::SelfCheck>,
}

/// Runs every hold-out on `frames` (their sequences in `sequences`).
pub fn self_check(
    frames: &[EvalFrame],
    sequences: &[String],
    dataset: &Dataset,
    beams: &BeamFilter,
    opts: &GdcOptions,
    min_points: usize,
) -> Result<SelfCheckReport> {
    let per_frame: Vec<FrameErrors> = frames
        .iter()
        .zip(sequences)
        .map(|(f, s)| frame_errors(f, s, dataset, beams, opts))
        .collect::<Result<_>>()?;
    let figures: Vec<FrameFigures> = frames
        .iter()
        .zip(&per_frame)
        .map(|(f, e)| FrameFigures {
            id: f.id.clone(),
            sequence: e.sequence.clone(),
            truth: e.truth.iter().map(|t| t.change(100)).collect(),
            pixels: e.truth.iter().map(|t| t.before.len()).collect(),
            band_share: e.inside.clone(),
            served: e.served.clone(),
            hold_outs: e
                .held
                .iter()
                .map(|(h, bins)| {
                    let v = bins
                        .iter()
                        .map(|b| (b.change(min_points), b.before.len()))
                        .collect();
                    (*h, v)
                })
                .collect(),
        })
        .collect();
    let hold_outs = HoldOut::ALL
        .iter()
        .map(|&h| report(h, &per_frame, &figures, min_points))
        .collect();
    let (band_support, band_support_20_50) = correlations(|bins| {
        per_frame
            .iter()
            .flat_map(|f| {
                bins.iter()
                    .filter_map(|&b| Some((f.truth[b].change(100)?, -f.inside[b]?)))
            })
            .collect()
    });
    Ok(SelfCheckReport {
        min_points,
        hold_outs,
        band_support,
        band_support_20_50,
        served: vec![
            served_signal("change", &per_frame, |b| b.change),
            served_signal("pixel_change", &per_frame, |b| b.pixel_change),
        ],
        frames: figures,
    })
}

/// The hold-out's derived signals at 20-50 m (see [`HoldOutReport`]).
fn derived(h: HoldOut, frames: &[FrameFigures]) -> ((Option<f64>, usize), (Option<f64>, usize)) {
    let est = |f: &FrameFigures, b: usize| f.hold_outs.get(&h).and_then(|v| v[b].0);
    let mut drive: BTreeMap<(&str, usize), Vec<f64>> = BTreeMap::new();
    for f in frames {
        for b in FAR {
            drive.entry((&f.sequence, b)).or_default().extend(est(f, b));
        }
    }
    let drive: BTreeMap<_, _> = drive
        .into_iter()
        .filter_map(|(k, mut v)| Some((k, median_in_place(&mut v)?)))
        .collect();
    let mut pooled = Vec::new();
    let mut joint = Vec::new();
    for f in frames {
        for b in FAR {
            let Some(t) = f.truth[b] else { continue };
            if let Some(&d) = drive.get(&(f.sequence.as_str(), b)) {
                pooled.push((t, d));
            }
            if let (Some(e), Some(s)) = (est(f, b), f.band_share[b]) {
                joint.push((t, e, -s));
            }
        }
    }
    let re = ranks(&joint.iter().map(|j| j.1).collect::<Vec<_>>());
    let rs = ranks(&joint.iter().map(|j| j.2).collect::<Vec<_>>());
    let mixed: Vec<(f64, f64)> = joint
        .iter()
        .zip(re.iter().zip(&rs))
        .map(|(j, (a, b))| (j.0, (a + b) / 2.0))
        .collect();
    (
        (spearman(&pooled), pooled.len()),
        (spearman(&mixed), mixed.len()),
    )
}

fn report(
    h: HoldOut,
    frames: &[FrameErrors],
    figures: &[FrameFigures],
    min_points: usize,
) -> HoldOutReport {
    let mut pairs = Vec::new();
    let mut pooled: BTreeMap<(String, usize), (Errors, Errors)> = BTreeMap::new();
    for f in frames {
        let Some(held) = f.held.get(&h) else {
            continue;
        };
        for b in 0..BINS.len() {
            let entry = pooled.entry((f.sequence.clone(), b)).or_default();
            entry.0.extend(&f.truth[b]);
            entry.1.extend(&held[b]);
            if let (Some(t), Some(e)) = (f.truth[b].change(100), held[b].change(min_points)) {
                pairs.push((b, t, e));
            }
        }
    }
    let (rank_correlation, rank_correlation_20_50) = correlations(|bins| {
        pairs
            .iter()
            .filter(|(b, ..)| bins.contains(b))
            .map(|&(_, t, e)| (t, e))
            .collect()
    });
    let (drive_pooled_20_50, with_band_share_20_50) = derived(h, figures);
    HoldOutReport {
        hold_out: h,
        rank_correlation,
        rank_correlation_20_50,
        sequences: pooled
            .into_iter()
            .map(|((sequence, bin), (t, e))| SequenceBin {
                sequence,
                bin,
                truth: t.change(1000),
                estimate: e.change(min_points),
                pixels: t.before.len(),
                points: e.before.len(),
            })
            .collect(),
        pairs,
        drive_pooled_20_50,
        with_band_share_20_50,
    }
}

/// One line of rank correlations: per bin of [`BINS`], then 20-50 m.
fn write_correlations(
    f: &mut fmt::Formatter<'_>,
    per_bin: &[(Option<f64>, usize)],
    pooled: (Option<f64>, usize),
) -> fmt::Result {
    let rho = |r: Option<f64>| r.map_or("-".to_string(), |v| format!("{v:+.2}"));
    write!(f, " rank correlation (frames):")?;
    for ((lo, hi), (r, n)) in BINS.iter().zip(per_bin) {
        write!(f, "  {lo}-{hi} m {} ({n})", rho(*r))?;
    }
    writeln!(f, "  20-50 m {} ({})", rho(pooled.0), pooled.1)
}

impl fmt::Display for SelfCheckReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let pct = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{:+.1}%", 100.0 * v));
        write!(f, "band support:")?;
        write_correlations(f, &self.band_support, self.band_support_20_50)?;
        for s in &self.served {
            write!(f, "served {}:", s.field)?;
            write_correlations(f, &s.rank_correlation, s.rank_correlation_20_50)?;
        }
        for r in &self.hold_outs {
            writeln!(f, "hold-out: {}", r.hold_out.name())?;
            write!(f, " ")?;
            write_correlations(f, &r.rank_correlation, r.rank_correlation_20_50)?;
            let rho = |r: (Option<f64>, usize)| {
                r.0.map_or("-".to_string(), |v| format!("{v:+.2} ({})", r.1))
            };
            writeln!(
                f,
                "  20-50 m: pooled over the drive {}, with the band share {}",
                rho(r.drive_pooled_20_50),
                rho(r.with_band_share_20_50)
            )?;
            writeln!(
                f,
                "  {:>8} {:>6} {:>9} {:>9} {:>8} {:>7}  flag",
                "sequence", "range", "truth", "estimate", "pixels", "points"
            )?;
            for s in &r.sequences {
                let (lo, hi) = BINS[s.bin];
                let flag = match (s.truth, s.estimate) {
                    (Some(t), Some(e)) if t > 0.01 && e > 0.0 => "harm, flagged",
                    (Some(t), _) if t > 0.01 => "harm, MISSED",
                    (Some(t), Some(e)) if t < -0.05 && e > 0.0 => "gain, FALSE FLAG",
                    _ => "",
                };
                writeln!(
                    f,
                    "  {:>8} {:>6} {:>9} {:>9} {:>8} {:>7}  {flag}",
                    s.sequence,
                    format!("{lo}-{hi}"),
                    pct(s.truth),
                    pct(s.estimate),
                    s.pixels,
                    s.points
                )?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spearman_is_one_for_monotone_pairs_and_handles_ties() {
        let up: Vec<(f64, f64)> = (0..10).map(|i| (i as f64, (i * i) as f64)).collect();
        assert!((spearman(&up).unwrap() - 1.0).abs() < 1e-12);
        let down: Vec<(f64, f64)> = (0..10).map(|i| (i as f64, -(i as f64).exp())).collect();
        assert!((spearman(&down).unwrap() + 1.0).abs() < 1e-12);
        // Pearson's r of the ranks [0, 1.5, 1.5, 3] against [0, 1, 2, 3],
        // computed by hand: 4.5 / sqrt(4.5 * 5) = 0.9487
        let ties = [(0.0, 0.0), (1.0, 1.0), (1.0, 2.0), (2.0, 3.0)];
        assert!((spearman(&ties).unwrap() - 4.5 / (4.5f64 * 5.0).sqrt()).abs() < 1e-12);
        assert_eq!(spearman(&[(1.0, 1.0), (1.0, 2.0), (1.0, 3.0)]), None);
        assert_eq!(spearman(&up[..2]), None);
    }

    #[test]
    fn the_bins_are_the_default_edges_first_five() {
        for (i, &(lo, hi)) in BINS.iter().enumerate() {
            assert_eq!((lo, hi), (DEFAULT_EDGES[i], DEFAULT_EDGES[i + 1]));
            assert_eq!(bin_of(lo as f32), Some(i));
            assert_eq!(bin_of((hi - 0.01) as f32), Some(i));
        }
        assert_eq!(bin_of(50.0), None);
    }

    #[test]
    fn a_change_is_relative_to_the_median_error_before() {
        let mut e = Errors::default();
        for (s, c) in [(11.0, 10.5), (12.0, 10.5), (13.0, 11.0)] {
            e.push(s, c, 10.0);
        }
        // medians: before 2.0, after 0.5
        assert!((e.change(3).unwrap() + 0.75).abs() < 1e-12);
        assert_eq!(e.change(4), None);
    }
}
