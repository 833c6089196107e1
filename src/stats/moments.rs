//! Running sums of one range bin's errors, in the order they are added:
//! the one place the mean figures are computed, so that the in-memory and
//! the two-pass statistics give the same bits for the same samples.

use super::BinStats;

/// Count and sums of errors `e` (predicted minus reference) at references `r`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct Moments {
    pub n: usize,
    abs: f64,
    sq: f64,
    signed: f64,
    rel: f64,
}

impl Moments {
    #[inline]
    pub(super) fn add(&mut self, e: f64, r: f64) {
        self.n += 1;
        self.abs += e.abs();
        self.sq += e * e;
        self.signed += e;
        self.rel += e.abs() / r;
    }

    /// The bin's figures, with its median computed elsewhere (`None` with
    /// no samples).
    pub(super) fn stats(&self, lo: f64, hi: f64, median: Option<f64>) -> BinStats {
        if self.n == 0 {
            return BinStats {
                lo,
                hi,
                count: 0,
                mae: None,
                median: None,
                rmse: None,
                bias: None,
                rel: None,
            };
        }
        let n = self.n as f64;
        BinStats {
            lo,
            hi,
            count: self.n,
            mae: Some(self.abs / n),
            median,
            rmse: Some((self.sq / n).sqrt()),
            bias: Some(self.signed / n),
            rel: Some(self.rel / n),
        }
    }
}

/// The median of `v` (reordered in place); `None` when empty.
pub(crate) fn median_in_place(v: &mut [f64]) -> Option<f64> {
    let n = v.len();
    (n > 0).then(|| median_at(v, n / 2, n % 2 == 0))
}

/// A median from part of the values: `v` holds the values of a run of
/// consecutive ranks, and `i` is the upper middle rank counted within `v`. The value
/// there, or with `even` (an even count in all, so the lower middle is
/// `i - 1`, also in `v`) the mean of the two. `v` is reordered in place.
pub(crate) fn median_at(v: &mut [f64], i: usize, even: bool) -> f64 {
    let (below, &mut upper, _) = v.select_nth_unstable_by(i, f64::total_cmp);
    if even {
        0.5 * (below.iter().copied().fold(f64::MIN, f64::max) + upper)
    } else {
        upper
    }
}
