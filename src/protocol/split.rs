//! The evaluated pixels split by where their reference point lies: inside
//! the landmark beams' elevation band, above it or below it, and on
//! moving objects (SemanticKITTI labels, for scoring only: the method
//! never reads them). GDC interpolates inside the band and extrapolates
//! outside it; a pooled table hides the difference.

use std::fmt;
use std::path::Path;

use serde::Serialize;

use crate::camera::Calibration;
use crate::correction::envelope::elevation;
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::lidar::{project_with_index, BeamFilter, ProjectionOptions, Scan};
use crate::stats::{median_in_place, RangeStats, StatsAccumulator};

/// Where an evaluated pixel's reference point lies in elevation.
pub(crate) const INSIDE: u8 = 0;
pub(crate) const ABOVE: u8 = 1;
pub(crate) const BELOW: u8 = 2;
/// Set on a pixel whose reference point is on a moving object.
pub(crate) const MOVING: u8 = 4;

/// SemanticKITTI's moving-object classes (moving car ... moving other
/// vehicle).
pub(crate) fn is_moving(label: u32) -> bool {
    (252..=259).contains(&(label & 0xFFFF))
}

/// Reads a `.label` file: one little-endian uint32 per point.
pub(crate) fn read_labels(path: &Path) -> Result<Vec<u32>> {
    let b = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    if b.len() % 4 != 0 {
        return Err(Error::invalid(
            path.display().to_string(),
            format!("{} bytes is not a whole number of uint32 labels", b.len()),
        ));
    }
    Ok(b.chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect())
}

/// Per pixel of a `w x h` image, whether its reference point (the scan's
/// projection) is on a moving object, from the scan's `.label` file at
/// `path`; `None` when there is no such file.
pub(crate) fn moving_pixels(
    path: &Path,
    scan: &Scan,
    calib: &Calibration,
    size: (usize, usize),
) -> Result<Option<Vec<bool>>> {
    if !path.exists() {
        return Ok(None);
    }
    let labels = read_labels(path)?;
    if labels.len() != scan.points.len() {
        return Err(Error::invalid(
            path.display().to_string(),
            format!("{} labels for {} points", labels.len(), scan.points.len()),
        ));
    }
    let index = projected_index(scan, calib, size);
    Ok(Some(
        index
            .iter()
            .map(|&k| k != u32::MAX && is_moving(labels[k as usize]))
            .collect(),
    ))
}

/// Per pixel of a `width x height` image, the index of the scan point that
/// the protocol's projection puts there (`u32::MAX` for none).
pub(crate) fn projected_index(
    scan: &Scan,
    calib: &Calibration,
    (w, h): (usize, usize),
) -> Vec<u32> {
    project_with_index(scan, calib, w, h, ProjectionOptions::default()).1
}

/// The group of each evaluated pixel (`mask` order): [`INSIDE`],
/// [`ABOVE`] or [`BELOW`] the band of `beams` by the elevation of the
/// reference point, with [`MOVING`] set from `moving` (per pixel).
pub(crate) fn groups(
    mask: &[bool],
    reference: &DepthMap,
    calib: &Calibration,
    beams: &BeamFilter,
    moving: Option<&[bool]>,
) -> Vec<u8> {
    let (lo, hi) = beams.band();
    mask.iter()
        .enumerate()
        .filter(|(_, m)| **m)
        .map(|(i, _)| {
            let e = elevation(calib, reference.width, i, f64::from(reference.data[i]));
            let band = if e >= hi {
                ABOVE
            } else if e < lo {
                BELOW
            } else {
                INSIDE
            };
            band | if moving.is_some_and(|m| m[i]) {
                MOVING
            } else {
                0
            }
        })
        .collect()
}

/// Before and after statistics of one group.
#[derive(Clone, Debug, Serialize)]
pub struct GroupStats {
    pub before: RangeStats,
    pub after: RangeStats,
}

/// Pooled accumulators of the groups.
pub(crate) struct SplitAccumulator {
    band: [[StatsAccumulator; 2]; 3],
    moving: [StatsAccumulator; 2],
    /// The moving-object pixels themselves, for [`MovingPooled`].
    moving_rows: Vec<[f32; 3]>,
    has_labels: bool,
}

/// Moving-object bins with fewer pixels than this are left out of
/// [`MovingPooled`]: their medians are noise.
pub(crate) const MOVING_MIN_BIN_PIXELS: usize = 500;

/// The moving-object pixels of the range bins that have at least
/// [`MOVING_MIN_BIN_PIXELS`] of them, pooled into one median.
#[derive(Clone, Debug, Serialize)]
pub struct MovingPooled {
    pub pixels: usize,
    pub median_before: Option<f64>,
    pub median_after: Option<f64>,
}

impl MovingPooled {
    fn of(rows: &[[f32; 3]], bins: &RangeStats) -> MovingPooled {
        let kept: Vec<&[f32; 3]> = rows
            .iter()
            .filter(|r| {
                let g = f64::from(r[2]);
                bins.bins
                    .iter()
                    .any(|b| b.lo <= g && g < b.hi && b.count >= MOVING_MIN_BIN_PIXELS)
            })
            .collect();
        let err = |k: usize| -> Vec<f64> {
            kept.iter()
                .map(|r| (f64::from(r[k]) - f64::from(r[2])).abs())
                .collect()
        };
        MovingPooled {
            pixels: kept.len(),
            median_before: median_in_place(&mut err(0)),
            median_after: median_in_place(&mut err(1)),
        }
    }
}

impl Default for SplitAccumulator {
    fn default() -> Self {
        let pair = || {
            [
                StatsAccumulator::with_default_edges(),
                StatsAccumulator::with_default_edges(),
            ]
        };
        SplitAccumulator {
            band: [pair(), pair(), pair()],
            moving: pair(),
            moving_rows: Vec::new(),
            has_labels: false,
        }
    }
}

impl SplitAccumulator {
    /// Adds a frame's samples (`[stereo, corrected, reference]`) with
    /// their groups; `labelled` when the frame had labels.
    pub(crate) fn add(&mut self, rows: &[[f32; 3]], groups: &[u8], labelled: bool) {
        self.has_labels |= labelled;
        for (r, &g) in rows.iter().zip(groups) {
            let band = &mut self.band[usize::from(g & 3)];
            band[0].add_pair(r[0], r[2]);
            band[1].add_pair(r[1], r[2]);
            if g & MOVING != 0 {
                self.moving[0].add_pair(r[0], r[2]);
                self.moving[1].add_pair(r[1], r[2]);
                self.moving_rows.push(*r);
            }
        }
    }

    pub(crate) fn finish(&self) -> SplitReport {
        let g = |p: &[StatsAccumulator; 2]| GroupStats {
            before: p[0].finish(),
            after: p[1].finish(),
        };
        SplitReport {
            inside: g(&self.band[0]),
            above: g(&self.band[1]),
            below: g(&self.band[2]),
            moving: self.has_labels.then(|| g(&self.moving)),
            moving_pooled: self
                .has_labels
                .then(|| MovingPooled::of(&self.moving_rows, &self.moving[0].finish())),
        }
    }
}

/// The pooled statistics of each group.
#[derive(Clone, Debug, Serialize)]
pub struct SplitReport {
    pub inside: GroupStats,
    pub above: GroupStats,
    pub below: GroupStats,
    /// `None` when no frame had labels.
    pub moving: Option<GroupStats>,
    pub moving_pooled: Option<MovingPooled>,
}

impl fmt::Display for SplitReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let groups = [
            ("inside the band", Some(&self.inside)),
            ("above the band", Some(&self.above)),
            ("below the band", Some(&self.below)),
            ("moving objects", self.moving.as_ref()),
        ];
        for (name, g) in groups {
            let Some(g) = g else { continue };
            write!(f, "{name:>16}:")?;
            for (b, a) in g.before.bins.iter().zip(&g.after.bins).take(7) {
                let cell = match (b.median, a.median) {
                    (Some(x), Some(y)) if x > 0.0 => {
                        format!("{:+.1}%({})", 100.0 * (y - x) / x, b.count)
                    }
                    _ => "-".into(),
                };
                write!(f, " {:>14}", cell)?;
            }
            writeln!(f)?;
        }
        if let Some(m) = &self.moving_pooled {
            let g = |x: Option<f64>| x.map_or("-".into(), |v| format!("{v:.3}"));
            writeln!(
                f,
                "  moving objects, bins of >= {MOVING_MIN_BIN_PIXELS} px pooled: {} px, median {} -> {} m",
                m.pixels,
                g(m.median_before),
                g(m.median_after)
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::tests::object_calib;

    #[test]
    fn pixels_split_by_the_reference_points_elevation() {
        let c = object_calib();
        let (w, h) = (1242, 375);
        let mut reference = DepthMap::zeros(w, h);
        // Three points 30 m ahead at elevations -1, +3 and -6 degrees.
        let mut scan = Scan {
            points: vec![],
            dropped_non_finite: 0,
        };
        for deg in [-1.0f64, 3.0, -6.0] {
            let t = deg.to_radians().tan();
            scan.points.push([30.0, 0.0, (30.0 * t) as f32, 0.0]);
        }
        let index = projected_index(&scan, &c, (w, h));
        let mut mask = vec![false; w * h];
        let mut moving = vec![false; w * h];
        let mut pixels = vec![];
        for (i, &k) in index.iter().enumerate() {
            if k != u32::MAX {
                let r = c.velo_to_rect([
                    f64::from(scan.points[k as usize][0]),
                    0.0,
                    f64::from(scan.points[k as usize][2]),
                ]);
                reference.data[i] = r[2] as f32;
                mask[i] = true;
                moving[i] = k == 2;
                pixels.push(k);
            }
        }
        assert_eq!(pixels.len(), 3);
        let g = groups(
            &mask,
            &reference,
            &c,
            &BeamFilter::four_beam(),
            Some(&moving),
        );
        let by_point: Vec<u8> = {
            let mut v: Vec<(u32, u8)> = pixels.iter().copied().zip(g).collect();
            v.sort();
            v.into_iter().map(|(_, g)| g).collect()
        };
        assert_eq!(by_point, [INSIDE, ABOVE, BELOW | MOVING]);
        assert!(is_moving(252) && is_moving(259 | (7 << 16)) && !is_moving(10));
    }
}
