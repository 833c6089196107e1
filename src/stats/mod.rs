//! Per-range depth error statistics: the figure this product reports
//! everywhere. Errors are binned by the reference (LiDAR) depth.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::depth::DepthMap;
use crate::error::{Error, Result};

pub(crate) mod moments;
pub(crate) use moments::median_in_place;
mod two_pass;

use moments::Moments;
pub use two_pass::TwoPassStats;

/// The default bin edges, 0 to 80 m in 10 m steps.
pub const DEFAULT_EDGES: [f64; 9] = [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0];

/// Error figures of one range bin. Metrics are `None` when the bin is empty.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BinStats {
    pub lo: f64,
    pub hi: f64,
    pub count: usize,
    /// Mean absolute error (m).
    pub mae: Option<f64>,
    /// Median absolute error (m).
    pub median: Option<f64>,
    /// Root mean square error (m).
    pub rmse: Option<f64>,
    /// Mean signed error, predicted minus reference (m).
    pub bias: Option<f64>,
    /// Mean of |error| / reference depth.
    pub rel: Option<f64>,
}

/// Statistics per range bin, plus one row over all bins.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RangeStats {
    pub bins: Vec<BinStats>,
    pub all: BinStats,
}

/// Collects errors, possibly over many frames, and summarises them. Holds
/// every absolute error (8 bytes a sample) for the exact medians; for more
/// samples than memory allows, [`TwoPassStats`] gives the same figures.
#[derive(Clone, Debug)]
pub struct StatsAccumulator {
    edges: Vec<f64>,
    /// Per bin, then one over all bins, in the order the samples came.
    moments: Vec<Moments>,
    /// Per bin: the absolute errors.
    abs: Vec<Vec<f64>>,
}

/// Checks bin edges: at least two, finite, strictly increasing.
fn check_edges(edges: &[f64]) -> Result<()> {
    if edges.len() < 2
        || edges.windows(2).any(|w| !(w[0] < w[1]))
        || edges.iter().any(|e| !e.is_finite())
    {
        return Err(Error::invalid(
            "bin_edges",
            "need at least two finite, strictly increasing edges",
        ));
    }
    Ok(())
}

/// The bin of reference depth `r` under `edges`, if any (`r` a valid
/// depth: not NaN).
pub(crate) fn bin_of(edges: &[f64], r: f64) -> Option<usize> {
    if r < edges[0] || r >= *edges.last()? {
        return None;
    }
    Some(edges.partition_point(|&e| e <= r) - 1)
}

/// The (bin, signed error, reference) of a (predicted, reference) pair,
/// unless either is not a valid depth or the reference is in no bin.
#[inline]
fn sample(edges: &[f64], predicted: f32, reference: f32) -> Option<(usize, f64, f64)> {
    if !DepthMap::valid(predicted) || !DepthMap::valid(reference) {
        return None;
    }
    let r = reference as f64;
    bin_of(edges, r).map(|b| (b, predicted as f64 - r, r))
}

/// The figures of every bin and of all, from their moments and medians.
fn range_stats_of(edges: &[f64], moments: &[Moments], medians: &[Option<f64>]) -> RangeStats {
    let nb = edges.len() - 1;
    let bins = (0..nb)
        .map(|b| moments[b].stats(edges[b], edges[b + 1], medians[b]))
        .collect();
    RangeStats {
        bins,
        all: moments[nb].stats(edges[0], edges[nb], medians[nb]),
    }
}

/// What takes (predicted, reference) depth pairs one at a time.
pub trait PairSink {
    fn add_pair(&mut self, predicted: f32, reference: f32);
}

impl PairSink for StatsAccumulator {
    #[inline]
    fn add_pair(&mut self, predicted: f32, reference: f32) {
        StatsAccumulator::add_pair(self, predicted, reference)
    }
}

impl PairSink for TwoPassStats {
    #[inline]
    fn add_pair(&mut self, predicted: f32, reference: f32) {
        TwoPassStats::add_pair(self, predicted, reference)
    }
}

impl StatsAccumulator {
    /// Bins with the given increasing edges (at least two).
    pub fn new(edges: &[f64]) -> Result<Self> {
        check_edges(edges)?;
        Ok(StatsAccumulator {
            edges: edges.to_vec(),
            moments: vec![Moments::default(); edges.len()],
            abs: vec![Vec::new(); edges.len() - 1],
        })
    }

    /// Bins 0..80 m by 10 m.
    pub fn with_default_edges() -> Self {
        Self::new(&DEFAULT_EDGES).expect("default edges are valid")
    }

    /// Adds one (predicted, reference) pair; ignored unless both are valid
    /// depths and the reference falls in a bin.
    #[inline]
    pub fn add_pair(&mut self, predicted: f32, reference: f32) {
        if let Some((b, e, r)) = sample(&self.edges, predicted, reference) {
            let all = self.abs.len();
            self.moments[b].add(e, r);
            self.moments[all].add(e, r);
            self.abs[b].push(e.abs());
        }
    }

    /// Adds every pixel where both maps have a depth and `mask` (if given)
    /// is true.
    pub fn add_maps(
        &mut self,
        predicted: &DepthMap,
        reference: &DepthMap,
        mask: Option<&[bool]>,
    ) -> Result<()> {
        Error::check_size(
            "reference",
            ("reference depth", (reference.width, reference.height)),
            ("predicted", (predicted.width, predicted.height)),
        )?;
        if let Some(m) = mask {
            if m.len() != predicted.data.len() {
                return Err(Error::invalid(
                    "mask",
                    "mask size differs from the depth map",
                ));
            }
        }
        for (i, (&p, &r)) in predicted.data.iter().zip(&reference.data).enumerate() {
            if mask.is_none_or(|m| m[i]) {
                self.add_pair(p, r);
            }
        }
        Ok(())
    }

    /// The summary.
    pub fn finish(&self) -> RangeStats {
        let mut medians: Vec<Option<f64>> = self
            .abs
            .iter()
            .map(|v| median_in_place(&mut v.clone()))
            .collect();
        let mut all: Vec<f64> = self.abs.iter().flatten().copied().collect();
        medians.push(median_in_place(&mut all));
        range_stats_of(&self.edges, &self.moments, &medians)
    }
}

/// Statistics of one predicted map against one reference map.
pub fn range_stats(
    predicted: &DepthMap,
    reference: &DepthMap,
    mask: Option<&[bool]>,
    edges: &[f64],
) -> Result<RangeStats> {
    let mut acc = StatsAccumulator::new(edges)?;
    acc.add_maps(predicted, reference, mask)?;
    Ok(acc.finish())
}

impl fmt::Display for RangeStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{:>9} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
            "range(m)", "count", "median", "mean", "rmse", "bias", "rel"
        )?;
        for b in self.bins.iter().chain(std::iter::once(&self.all)) {
            let label = if std::ptr::eq(b, &self.all) {
                "all".to_string()
            } else {
                format!("{}-{}", b.lo, b.hi)
            };
            let g = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.3}"));
            writeln!(
                f,
                "{:>9} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
                label,
                b.count,
                g(b.median),
                g(b.mae),
                g(b.rmse),
                g(b.bias),
                g(b.rel)
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn figures_match_hand_computation() {
        let pred = DepthMap::from_vec(3, 2, vec![5.5, 4.0, 15.0, 30.0, 0.0, 12.0]).unwrap();
        let refd = DepthMap::from_vec(3, 2, vec![5.0, 5.0, 14.0, 85.0, 3.0, 11.0]).unwrap();
        let s = range_stats(&pred, &refd, None, &DEFAULT_EDGES).unwrap();
        let b0 = &s.bins[0];
        assert_eq!(b0.count, 2);
        assert_eq!(b0.median, Some(0.75));
        assert_eq!(b0.mae, Some(0.75));
        assert_eq!(b0.bias, Some(-0.25));
        assert!((b0.rmse.unwrap() - ((0.25 + 1.0) / 2.0f64).sqrt()).abs() < 1e-12);
        assert!((b0.rel.unwrap() - (0.1 + 0.2) / 2.0).abs() < 1e-12);
        assert_eq!(s.bins[1].count, 2);
        assert_eq!(s.bins[1].median, Some(1.0));
        assert_eq!(s.all.count, 4);
        assert_eq!(s.bins[7].count, 0);
        assert_eq!(s.bins[7].median, None);
        let mask = [true, false, true, true, true, true];
        let s = range_stats(&pred, &refd, Some(&mask), &DEFAULT_EDGES).unwrap();
        assert_eq!(s.bins[0].count, 1);
        let table = s.to_string();
        assert!(table.contains("0-10") && table.contains("all"));
        let json = serde_json::to_string(&s).unwrap();
        assert!(json.contains("\"median\":null"));
    }

    #[test]
    fn rejects_bad_edges_and_sizes() {
        assert!(StatsAccumulator::new(&[0.0]).is_err());
        assert!(StatsAccumulator::new(&[0.0, 10.0, 5.0]).is_err());
        let a = DepthMap::zeros(2, 2);
        let b = DepthMap::zeros(3, 2);
        assert!(range_stats(&a, &b, None, &DEFAULT_EDGES).is_err());
    }
}
