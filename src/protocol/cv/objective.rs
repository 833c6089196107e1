//! The selection criterion of the cross-validation: how much a setting
//! improves one group of frames over the stereo, in one number.

use crate::stats::RangeStats;

/// Bins with fewer evaluated pixels than this do not enter the objective:
/// their medians are noise.
const MIN_BIN_PIXELS: usize = 200;

/// How much a bin made worse counts against a setting, relative to a bin
/// made better by the same factor: "do no harm" is a near-constraint.
const HARM_WEIGHT: f64 = 10.0;

/// The selection criterion (lower is better): the mean over bins of the
/// log ratio of the median error after to before, plus `HARM_WEIGHT`
/// times every bin's increase. Log ratios weigh a bin halved at 5 m like
/// one halved at 50 m, which the metres of the far bins would drown.
pub fn objective(before: &RangeStats, after: &RangeStats) -> f64 {
    let mut sum = 0.0;
    let mut n = 0usize;
    for (b, a) in before.bins.iter().zip(&after.bins) {
        if b.count < MIN_BIN_PIXELS {
            continue;
        }
        if let (Some(x), Some(y)) = (b.median, a.median) {
            if x > 0.0 && y > 0.0 {
                let r = (y / x).ln();
                sum += r + HARM_WEIGHT * r.max(0.0);
                n += 1;
            }
        }
    }
    if n == 0 {
        f64::INFINITY
    } else {
        sum / n as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::BinStats;

    fn stats(medians: &[f64]) -> RangeStats {
        let bin = |i: usize, m: f64| BinStats {
            lo: 10.0 * i as f64,
            hi: 10.0 * (i + 1) as f64,
            count: 1000,
            mae: Some(m),
            median: Some(m),
            rmse: Some(m),
            bias: Some(0.0),
            rel: Some(0.0),
        };
        RangeStats {
            bins: medians
                .iter()
                .enumerate()
                .map(|(i, &m)| bin(i, m))
                .collect(),
            all: bin(0, 1.0),
        }
    }

    #[test]
    fn objective_rewards_gains_and_punishes_harm_more() {
        let before = stats(&[1.0, 1.0]);
        let better = objective(&before, &stats(&[0.5, 1.0]));
        let worse = objective(&before, &stats(&[2.0, 1.0]));
        assert!((better - 0.5f64.ln() / 2.0).abs() < 1e-12);
        assert!((worse - 11.0 * 2f64.ln() / 2.0).abs() < 1e-12);
        // Halving one bin does not pay for doubling another.
        assert!(objective(&before, &stats(&[0.5, 2.0])) > 0.0);
    }
}
