//! Exact per-range statistics of more samples than memory holds, from two
//! passes over the same samples in the same order (a dataset's files on
//! disk, read twice).
//!
//! Pass one adds every sample to its bin's running sums (the same
//! [`Moments`] as [`StatsAccumulator`](super::StatsAccumulator), so the means
//! are the same bits) and counts its absolute error in a histogram of
//! 1/128-octave buckets from 2^-30 m to 2^20 m (one bucket below, one
//! above), read off the f64's exponent and top mantissa bits: buckets are
//! contiguous value ranges in value order. The counts say which buckets
//! hold each median's rank(s); pass two keeps only the errors in those
//! buckets and selects the median among them exactly. Memory: the
//! histograms (fixed) and the kept errors, a small share of the samples
//! unless most errors are equal (all in one bucket: then all are kept).

use super::moments::{median_at, Moments};
use super::{check_edges, range_stats_of, sample, RangeStats, DEFAULT_EDGES};
use crate::error::{Error, Result};

/// Mantissa bits kept: 2^7 buckets an octave.
const SUB_BITS: u32 = 7;
/// Biased exponents of the octaves with their own buckets: [2^-30, 2^20).
const MIN_EXP: u64 = 1023 - 30;
const MAX_EXP: u64 = 1023 + 20;
const BUCKETS: usize = ((MAX_EXP - MIN_EXP) << SUB_BITS) as usize + 2;

#[inline]
fn bucket(abs_error: f64) -> usize {
    // abs_error >= 0: the sign bit is 0, so the bits order like the value.
    let bits = abs_error.to_bits();
    let exp = bits >> 52;
    if exp < MIN_EXP {
        0
    } else if exp >= MAX_EXP {
        BUCKETS - 1
    } else {
        1 + ((bits >> (52 - SUB_BITS)) - (MIN_EXP << SUB_BITS)) as usize
    }
}

/// The buckets pass two keeps for one group (a bin, or all), and how many
/// errors lie below them.
#[derive(Clone, Debug)]
struct Keep {
    first: usize,
    last: usize,
    below: u64,
    /// How many errors the histogram counted in first..=last.
    expected: u64,
    kept: Vec<f64>,
}

#[derive(Clone, Debug)]
enum Pass {
    First {
        histograms: Vec<Vec<u64>>,
    },
    Second {
        keep: Vec<Option<Keep>>,
        seen: Vec<Moments>,
    },
}

/// Exact statistics in two passes: [`add_pair`](Self::add_pair) for every
/// sample, [`second_pass`](Self::second_pass), `add_pair` again for the same
/// samples, then [`finish`](Self::finish).
#[derive(Clone, Debug)]
pub struct TwoPassStats {
    edges: Vec<f64>,
    /// Per bin, then one over all bins (pass one's).
    moments: Vec<Moments>,
    pass: Pass,
}

impl TwoPassStats {
    pub fn new(edges: &[f64]) -> Result<Self> {
        check_edges(edges)?;
        Ok(TwoPassStats {
            edges: edges.to_vec(),
            moments: vec![Moments::default(); edges.len()],
            pass: Pass::First {
                histograms: vec![vec![0; BUCKETS]; edges.len()],
            },
        })
    }

    /// Bins 0..80 m by 10 m.
    pub fn with_default_edges() -> Self {
        Self::new(&DEFAULT_EDGES).expect("default edges are valid")
    }

    /// Adds one (predicted, reference) pair, in either pass; ignored unless
    /// both are valid depths and the reference falls in a bin.
    #[inline]
    pub fn add_pair(&mut self, predicted: f32, reference: f32) {
        let Some((b, e, r)) = sample(&self.edges, predicted, reference) else {
            return;
        };
        let all = self.edges.len() - 1;
        let key = bucket(e.abs());
        match &mut self.pass {
            Pass::First { histograms } => {
                self.moments[b].add(e, r);
                self.moments[all].add(e, r);
                histograms[b][key] += 1;
                histograms[all][key] += 1;
            }
            Pass::Second { keep, seen } => {
                for g in [b, all] {
                    seen[g].add(e, r);
                    if let Some(k) = &mut keep[g] {
                        if (k.first..=k.last).contains(&key) {
                            k.kept.push(e.abs());
                        }
                    }
                }
            }
        }
    }

    /// Ends pass one: from here on `add_pair` must see the same samples again.
    pub fn second_pass(&mut self) {
        let Pass::First { histograms } = &self.pass else {
            return;
        };
        let keep = histograms
            .iter()
            .zip(&self.moments)
            .map(|(h, m)| keep_for(h, m.n as u64))
            .collect();
        self.pass = Pass::Second {
            keep,
            seen: vec![Moments::default(); self.edges.len()],
        };
    }

    /// The statistics; an error if pass two did not see pass one's samples.
    pub fn finish(self) -> Result<RangeStats> {
        let Pass::Second { keep, seen } = self.pass else {
            return Err(Error::Internal(
                "two-pass statistics finished before the second pass".into(),
            ));
        };
        if seen != self.moments {
            return Err(other_samples());
        }
        let mut medians = Vec::with_capacity(keep.len());
        for (g, k) in keep.into_iter().enumerate() {
            medians.push(match k {
                None => None,
                Some(mut k) => {
                    if k.kept.len() as u64 != k.expected {
                        return Err(other_samples());
                    }
                    Some(median_of_ranks(&mut k, self.moments[g].n as u64))
                }
            });
        }
        Ok(range_stats_of(&self.edges, &self.moments, &medians))
    }
}

fn other_samples() -> Error {
    Error::Internal("the second pass saw other samples than the first".into())
}

/// The buckets holding the median's rank(s) of `n` errors counted in `h`.
fn keep_for(h: &[u64], n: u64) -> Option<Keep> {
    if n == 0 {
        return None;
    }
    // 0-based ranks: n odd, n/2; n even, n/2 - 1 and n/2.
    let (lo_rank, hi_rank) = if n % 2 == 1 {
        (n / 2, n / 2)
    } else {
        (n / 2 - 1, n / 2)
    };
    let mut below = 0u64;
    let mut first = None;
    for (key, &count) in h.iter().enumerate() {
        if first.is_none() && lo_rank < below + count {
            first = Some((key, below));
        }
        if hi_rank < below + count {
            let (first, below_first) = first.unwrap_or((key, below));
            return Some(Keep {
                first,
                last: key,
                below: below_first,
                expected: below + count - below_first,
                kept: Vec::new(),
            });
        }
        below += count;
    }
    None
}

/// The median from the kept errors: the value the in-memory median of all
/// `n` errors gives. The kept buckets start at the bucket of rank
/// (n - 1) / 2, so every rank asked for is at or after `k.below` (for an
/// even `n`, rank n/2 - 1 is kept too).
fn median_of_ranks(k: &mut Keep, n: u64) -> f64 {
    median_at(&mut k.kept, (n / 2 - k.below) as usize, n % 2 == 0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::StatsAccumulator;
    use proptest::prelude::*;

    fn both(pairs: &[(f32, f32)]) -> (RangeStats, RangeStats) {
        let mut mem = StatsAccumulator::with_default_edges();
        let mut two = TwoPassStats::with_default_edges();
        for &(p, r) in pairs {
            mem.add_pair(p, r);
            two.add_pair(p, r);
        }
        two.second_pass();
        for &(p, r) in pairs {
            two.add_pair(p, r);
        }
        (mem.finish(), two.finish().expect("same samples"))
    }

    #[test]
    fn medians_across_bucket_edges_duplicates_and_empty_bins() {
        // n = 2 in bin 0 with the two ranks in far-apart buckets; bin 1
        // all equal errors; bin 2 odd; bin 7 empty; invalid pairs ignored.
        let pairs = [
            (6.0, 5.0),
            (5.0, 3.0),
            (12.5, 12.0),
            (13.5, 13.0),
            (14.5, 14.0),
            (15.5, 15.0),
            (21.0, 25.0),
            (26.0, 25.0),
            (25.0, 25.0),
            (0.0, 5.0),
            (f32::NAN, 5.0),
            (5.0, 95.0),
            // Bin 3: errors below and above the histogram's octaves.
            (35.0, 35.0),
            (35.0 + 1e-5, 35.0),
            (3.0e6, 35.0),
        ];
        let (mem, two) = both(&pairs);
        assert_eq!(mem, two);
        assert_eq!(two.bins[0].median, Some(1.5));
        assert_eq!(two.bins[1].median, Some(0.5));
        assert_eq!(two.bins[2].median, Some(1.0));
        assert_eq!(two.bins[3].median, mem.bins[3].median);
        assert_eq!(two.bins[3].count, 3);
        assert_eq!(two.bins[7].count, 0);
        assert_eq!(two.all.count, 12);
        assert_eq!(both(&[]).1, both(&[]).0);
    }

    #[test]
    fn a_second_pass_over_other_samples_is_an_error() {
        let mut two = TwoPassStats::with_default_edges();
        two.add_pair(6.0, 5.0);
        two.add_pair(7.0, 5.0);
        two.second_pass();
        two.add_pair(6.0, 5.0);
        assert!(two.finish().is_err());
        let mut two = TwoPassStats::with_default_edges();
        two.add_pair(6.0, 5.0);
        assert!(two.clone().finish().is_err(), "no second pass");
        two.second_pass();
        two.add_pair(6.5, 5.0);
        assert!(two.finish().is_err(), "same count, other sample");
    }

    proptest! {
        // Exactly the in-memory figures, to the bit, whatever the samples:
        // few distinct values (ties, shared buckets) or spread ones.
        #[test]
        fn equals_the_in_memory_statistics(
            refs in prop::collection::vec(0.5f32..85.0, 0..400),
            errs in prop::collection::vec(prop_oneof![
                (-3i32..4).prop_map(|k| k as f32 * 0.25),
                -20.0f32..20.0,
                -1e-3f32..1e-3,
            ], 400),
        ) {
            let pairs: Vec<(f32, f32)> = refs.iter().zip(&errs).map(|(&r, &e)| (r + e, r)).collect();
            let (mem, two) = both(&pairs);
            prop_assert_eq!(mem, two);
        }
    }
}
