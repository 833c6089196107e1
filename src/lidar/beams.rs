//! Sparse LiDAR simulation (paper, appendix): keep the points whose elevation
//! angle falls in a few of the HDL-64E's 0.4-degree beam bands.

use std::str::FromStr;

use serde::{Deserialize, Serialize};

use super::{elevation_deg, Scan};
use crate::error::{Error, Result};

/// A union of half-open elevation intervals `[lo, hi)` in degrees.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BeamFilter {
    pub intervals: Vec<(f64, f64)>,
}

impl BeamFilter {
    /// The paper's 4-beam signal.
    pub fn four_beam() -> Self {
        BeamFilter {
            intervals: vec![(-2.4, -2.0), (-1.6, -1.2), (-0.8, -0.4), (0.0, 0.4)],
        }
    }

    /// The paper's 2-beam signal.
    pub fn two_beam() -> Self {
        BeamFilter {
            intervals: vec![(-2.4, -2.0), (-0.8, -0.4)],
        }
    }

    /// The preset for a beam count (2 or 4).
    pub fn preset(beams: u32) -> Result<Self> {
        match beams {
            4 => Ok(Self::four_beam()),
            2 => Ok(Self::two_beam()),
            other => Err(Error::invalid(
                "beams",
                format!("{other} beams: the presets are 2 and 4 (give intervals for others)"),
            )),
        }
    }

    /// Validated custom intervals.
    pub fn new(intervals: Vec<(f64, f64)>) -> Result<Self> {
        if intervals.is_empty() {
            return Err(Error::invalid("beams", "no interval given"));
        }
        for &(lo, hi) in &intervals {
            if !lo.is_finite() || !hi.is_finite() || lo >= hi || lo < -90.0 || hi > 90.0 {
                return Err(Error::invalid(
                    "beams",
                    format!("interval [{lo}, {hi}) must have -90 <= lo < hi <= 90"),
                ));
            }
        }
        Ok(BeamFilter { intervals })
    }

    /// The band the intervals span: the lowest `lo` and the highest `hi`
    /// (degrees).
    pub fn band(&self) -> (f64, f64) {
        let lo = self
            .intervals
            .iter()
            .map(|i| i.0)
            .fold(f64::INFINITY, f64::min);
        let hi = self
            .intervals
            .iter()
            .map(|i| i.1)
            .fold(f64::NEG_INFINITY, f64::max);
        (lo, hi)
    }

    /// Whether an elevation (degrees) is kept.
    #[inline]
    pub fn keeps(&self, theta_deg: f64) -> bool {
        self.intervals
            .iter()
            .any(|&(lo, hi)| theta_deg >= lo && theta_deg < hi)
    }

    /// The points of `scan` in the kept bands.
    pub fn apply(&self, scan: &Scan) -> Scan {
        Scan {
            points: scan
                .points
                .iter()
                .filter(|p| self.keeps(elevation_deg(p)))
                .copied()
                .collect(),
            dropped_non_finite: 0,
        }
    }
}

impl FromStr for BeamFilter {
    type Err = Error;

    /// `4`, `4beam`, `2`, `2beam`, or intervals `lo:hi,lo:hi` in degrees.
    fn from_str(s: &str) -> Result<Self> {
        let t = s.trim().to_ascii_lowercase();
        let t = t.strip_suffix("beam").unwrap_or(&t);
        if let Ok(n) = t.parse::<u32>() {
            return Self::preset(n);
        }
        let mut intervals = Vec::new();
        for part in t.split(',') {
            let (lo, hi) = part.split_once(':').ok_or_else(|| {
                Error::invalid("beams", format!("{part:?}: expected lo:hi in degrees"))
            })?;
            let num = |x: &str| {
                x.trim()
                    .parse::<f64>()
                    .map_err(|_| Error::invalid("beams", format!("{x:?} is not a number")))
            };
            intervals.push((num(lo)?, num(hi)?));
        }
        Self::new(intervals)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point_at(theta_deg: f64) -> [f32; 4] {
        let r = 20.0f64;
        let t = theta_deg.to_radians();
        [(r * t.cos()) as f32, 0.0, (r * t.sin()) as f32, 0.0]
    }

    #[test]
    fn four_beam_keeps_exactly_its_bands() {
        let f = BeamFilter::four_beam();
        for (theta, kept) in [
            (-2.3, true),
            (-1.99, false),
            (-2.01, true),
            (-1.5, true),
            (-1.0, false),
            (-0.5, true),
            (-0.2, false),
            (0.1, true),
            (0.45, false),
            (-2.41, false),
        ] {
            assert_eq!(
                f.keeps(elevation_deg(&point_at(theta))),
                kept,
                "theta {theta}"
            );
        }
    }

    #[test]
    fn parses_presets_and_intervals() {
        assert_eq!(
            "4beam".parse::<BeamFilter>().unwrap(),
            BeamFilter::four_beam()
        );
        assert_eq!("2".parse::<BeamFilter>().unwrap(), BeamFilter::two_beam());
        let f: BeamFilter = "-1:0, 1:2".parse().unwrap();
        assert_eq!(f.intervals, vec![(-1.0, 0.0), (1.0, 2.0)]);
        assert!("3".parse::<BeamFilter>().is_err());
        assert!("2:1".parse::<BeamFilter>().is_err());
        assert!("a:b".parse::<BeamFilter>().is_err());
    }
}
