//! The moving averages the metrics keep (stereo bias, rig estimate, the
//! self-check per client): exponentially weighted, one weight for all.

/// Weight of a new request: about the last 20 requests count, enough to
/// smooth one bad frame, short enough to see drift.
pub(crate) const ALPHA: f64 = 0.05;

/// Moves `avg` towards `x` (starts it at `x`); returns the new average.
pub(crate) fn step(avg: &mut Option<f64>, x: f64) -> f64 {
    let next = avg.map_or(x, |a| a + ALPHA * (x - a));
    *avg = Some(next);
    next
}

/// One average per range bin. A request with another number of bins
/// starts them all afresh; a bin without a value keeps its average.
#[derive(Debug, Default)]
pub(crate) struct BinAverages(Vec<Option<f64>>);

impl BinAverages {
    /// Folds one request's values in; per bin, the new average where the
    /// request had a value.
    pub(crate) fn update(&mut self, values: &[Option<f64>]) -> Vec<Option<f64>> {
        if self.0.len() != values.len() {
            self.0 = vec![None; values.len()];
        }
        self.0
            .iter_mut()
            .zip(values)
            .map(|(avg, v)| v.map(|x| step(avg, x)))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn averages_start_at_the_first_value_and_move_by_alpha() {
        let mut a = None;
        assert_eq!(step(&mut a, 2.0), 2.0);
        assert!((step(&mut a, 4.0) - (2.0 + ALPHA * 2.0)).abs() < 1e-15);
        let mut bins = BinAverages::default();
        assert_eq!(bins.update(&[Some(1.0), None]), [Some(1.0), None]);
        let second = bins.update(&[Some(3.0), Some(5.0)]);
        assert!((second[0].unwrap() - (1.0 + ALPHA * 2.0)).abs() < 1e-15);
        assert_eq!(second[1], Some(5.0));
        // another bin count starts afresh
        assert_eq!(bins.update(&[Some(7.0)]), [Some(7.0)]);
    }
}
