//! What each cloud filter ([`crate::cloud_filter`]) removes and what it
//! does to the error (`plpp eval-cloud-filter`): over a dataset's frames,
//! per filter, the fraction of cloud points removed and the per-range
//! error of the kept points at the evaluated LiDAR pixels (the protocol's
//! mask: the full scan less the 4-beam landmarks), against the stereo
//! depth the filter ran on.

use std::fmt;

use serde::Serialize;

use super::EvalFrame;
use crate::cloud_filter::{CloudFilter, Context};
use crate::error::Result;
use crate::stats::{RangeStats, StatsAccumulator};

/// One filter to measure.
#[derive(Clone, Debug, Serialize)]
pub struct Variant {
    pub name: String,
    pub filter: CloudFilter,
    /// Give the filter the frames' spread maps (tails by confidence).
    pub with_std: bool,
}

/// A filter's figures over the frames.
#[derive(Clone, Debug, Serialize)]
pub struct FilterFigures {
    pub variant: Variant,
    /// Cloud points (pixels with a depth up to `max_depth`) before.
    pub points: usize,
    /// Of those, removed by the filter.
    pub removed: usize,
    /// The kept points at the evaluated pixels against the LiDAR.
    pub kept: RangeStats,
}

impl FilterFigures {
    pub fn removed_fraction(&self) -> f64 {
        self.removed as f64 / self.points.max(1) as f64
    }
}

/// Measures each of `variants` over `frames`; depths beyond `max_depth`
/// make no point (the cloud's range) and are not counted.
pub fn measure(
    frames: &[EvalFrame],
    variants: &[Variant],
    model_range: (f32, f32),
    max_depth: f32,
) -> Result<Vec<FilterFigures>> {
    let mut out = Vec::new();
    for v in variants {
        let (mut points, mut removed) = (0, 0);
        let mut acc = StatsAccumulator::with_default_edges();
        for f in frames {
            let ctx = Context {
                model_range: Some(model_range),
                disparity_std: f.disparity_std.as_ref().filter(|_| v.with_std),
            };
            let (keep, _) = v.filter.keep(&f.stereo, &f.calib, &ctx)?;
            for (i, &z) in f.stereo.data.iter().enumerate() {
                if !(z > 0.0 && z <= max_depth) {
                    continue;
                }
                points += 1;
                if !keep[i] {
                    removed += 1;
                } else if f.mask[i] {
                    acc.add_pair(z, f.full.data[i]);
                }
            }
        }
        out.push(FilterFigures {
            variant: v.clone(),
            points,
            removed,
            kept: acc.finish(),
        });
    }
    Ok(out)
}

/// Two tables: the median absolute error of the kept points per range
/// bin, and the share of each bin's evaluated pixels that the filter
/// removed (against the first variant, the unfiltered cloud).
pub struct Tables<'a>(pub &'a [FilterFigures]);

impl fmt::Display for Tables<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let Some(base) = self.0.first() else {
            return Ok(());
        };
        let name_w = self
            .0
            .iter()
            .map(|m| m.variant.name.len())
            .max()
            .unwrap_or(0);
        let header = |f: &mut fmt::Formatter<'_>, first: &str| -> fmt::Result {
            write!(f, "{:<name_w$} {first:>8}", "filter")?;
            for b in &base.kept.bins {
                write!(f, " {:>7}", format!("{}-{}", b.lo, b.hi))?;
            }
            writeln!(f, " {:>7}", "all")
        };
        writeln!(
            f,
            "median |depth - LiDAR| of the kept points (m), by LiDAR depth (m)"
        )?;
        header(f, "removed")?;
        for m in self.0 {
            write!(
                f,
                "{:<name_w$} {:>7.2}%",
                m.variant.name,
                100.0 * m.removed_fraction()
            )?;
            for b in m.kept.bins.iter().chain([&m.kept.all]) {
                match b.median {
                    Some(v) => write!(f, " {v:>7.3}")?,
                    None => write!(f, " {:>7}", "-")?,
                }
            }
            writeln!(f)?;
        }
        writeln!(f, "evaluated LiDAR pixels removed, by LiDAR depth (%)")?;
        header(f, "pixels")?;
        for m in self.0 {
            write!(f, "{:<name_w$} {:>8}", m.variant.name, m.kept.all.count)?;
            let pairs = m.kept.bins.iter().zip(&base.kept.bins);
            for (b, b0) in pairs.chain([(&m.kept.all, &base.kept.all)]) {
                let gone = 1.0 - b.count as f64 / b0.count.max(1) as f64;
                write!(f, " {:>7.2}", 100.0 * gone)?;
            }
            writeln!(f)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::tests::object_calib;
    use crate::depth::DepthMap;

    /// A frame of a wall at 21 m whose stereo depth is right except for a
    /// column of tail pixels 5 m off and a clamped pixel at 1 m.
    fn frame() -> EvalFrame {
        let (w, h) = (40, 30);
        let mut full = DepthMap::zeros(w, h);
        full.data.fill(21.0);
        let mut stereo = full.clone();
        for v in 0..h {
            stereo.data[v * w + 10] = 26.0;
        }
        stereo.data[w * h - 1] = 1.0;
        let mask = vec![true; w * h];
        EvalFrame {
            id: "x".into(),
            sparse: DepthMap::zeros(w, h),
            stereo,
            full,
            mask,
            calib: object_calib(),
            disparity_std: None,
            sweeps: Vec::new(),
            groups: vec![0; w * h],
            labelled: false,
        }
    }

    #[test]
    fn the_tails_filter_removes_the_off_column_and_its_error() {
        let variants = [
            Variant {
                name: "none".into(),
                filter: CloudFilter::default(),
                with_std: false,
            },
            Variant {
                name: "tails".into(),
                filter: CloudFilter {
                    tails: true,
                    model_range: true,
                    ..CloudFilter::default()
                },
                with_std: false,
            },
        ];
        let m = measure(&[frame()], &variants, (1.0, 400.0), 80.0).unwrap();
        assert_eq!(m[0].points, 40 * 30);
        assert_eq!(m[0].removed, 0);
        // The tail column and its two neighbour columns (a 5 m step at
        // 21 m is 3.5 px of disparity), the clamped corner pixel and its
        // three neighbours (a discontinuity too).
        assert_eq!(m[1].removed, 3 * 30 + 1 + 3);
        let bin = |k: usize, i: usize| m[k].kept.bins[i].mae.unwrap();
        // 21 m is bin 20-30: errors before, none after.
        assert!(bin(0, 2) > 0.1, "{}", bin(0, 2));
        assert_eq!(bin(1, 2), 0.0);
        let text = Tables(&m).to_string();
        assert!(text.contains("tails") && text.contains("7.83%"), "{text}");
    }
}
