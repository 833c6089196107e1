//! Corrections carried up vertical surfaces. GDC (with the elevation
//! bound) leaves the stereo unchanged far above the landmarks, yet a
//! facade, a trunk, a pole or a van above a beam is one surface with the
//! part the beam hit: its stereo disparity stays nearly constant up the
//! image column, where the road's changes from row to row. So a pixel
//! takes the inverse-depth correction of the nearest source pixel below
//! it in its column (a landmark, or with `from: corrected` any pixel GDC
//! changed), within `rows` rows, when their stereo disparities agree
//! within `disparity` pixels; the correction kept fades linearly with the
//! rows between them, so that a surface that bends away keeps less of it.
//!
//! Which pixels take one: those GDC left unchanged and, with
//! `replace_above`, also those GDC changed that lie more than that many
//! degrees above the landmarks' elevation envelope, where GDC only
//! extrapolates along its graph. Landmark pixels never change. Sources are
//! read from the maps as they were before the carry, so the result does
//! not depend on the order of the scan.

use serde::{Deserialize, Serialize};

use super::envelope::{elevation, envelope, ElevationBound};
use crate::camera::Calibration;
use crate::depth::DepthMap;

/// How far up a column a correction is carried.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct ColumnCarry {
    /// Where the carried correction is measured.
    pub from: CarrySource,
    /// The most rows between a pixel and the pixel it takes the
    /// correction from.
    pub rows: usize,
    /// The share of the correction kept falls linearly from all of it one
    /// row up to none `fade + 1` rows up; `None` keeps it in full.
    pub fade: Option<usize>,
    /// Their stereo disparities must agree within this (px): the stereo's
    /// noise is about constant in disparity, so one surface's depths agree
    /// within a share that grows with depth.
    pub disparity: f64,
    /// Pixels more than this many degrees above the landmarks' elevation
    /// envelope (LiDAR frame; negative: below its top) take a carried
    /// correction in place of GDC's too; `None`: only pixels GDC left
    /// unchanged do.
    pub replace_above: Option<f64>,
}

/// The pixels a correction is carried from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum CarrySource {
    /// Landmark pixels only: the correction is the LiDAR's, exact.
    Landmarks,
    /// Every pixel GDC (and the elevation bound) changed.
    Corrected,
}

/// The largest `rows` and `fade` accepted (a KITTI image is 376 rows
/// high).
pub const MAX_ROWS: usize = 400;
/// The largest `disparity` accepted (px).
pub const MAX_DISPARITY: f64 = 10.0;
/// The largest `|replace_above|` accepted (degrees).
pub const MAX_ANGLE: f64 = 90.0;

impl Default for ColumnCarry {
    /// Chosen by leave-one-sequence-out cross-validation
    /// (docs/accuracy.md#column-carry).
    fn default() -> Self {
        ColumnCarry {
            from: CarrySource::Landmarks,
            rows: 90,
            fade: Some(180),
            disparity: 0.3,
            replace_above: Some(-0.2),
        }
    }
}

impl ColumnCarry {
    pub fn check(&self) -> std::result::Result<(), String> {
        if !(1..=MAX_ROWS).contains(&self.rows) {
            return Err(format!("rows {} not in 1..={MAX_ROWS}", self.rows));
        }
        if let Some(f) = self.fade {
            if !(1..=MAX_ROWS).contains(&f) {
                return Err(format!("fade {f} not in 1..={MAX_ROWS}"));
            }
        }
        if !(self.disparity.is_finite() && self.disparity > 0.0 && self.disparity <= MAX_DISPARITY)
        {
            return Err(format!(
                "disparity {} not in (0, {MAX_DISPARITY}]",
                self.disparity
            ));
        }
        if let Some(a) = self.replace_above {
            if !(a.is_finite() && a.abs() <= MAX_ANGLE) {
                return Err(format!(
                    "replace_above {a} not in [-{MAX_ANGLE}, {MAX_ANGLE}]"
                ));
            }
        }
        Ok(())
    }

    /// The share of a correction kept `k` rows up (`k >= 1`).
    fn kept(&self, k: usize) -> f64 {
        self.fade
            .map_or(1.0, |f| (1.0 - (k - 1) as f64 / f as f64).max(0.0))
    }
}

/// Carries corrections of `stereo` up the columns of `corrected` (see the
/// module documentation); returns how many pixels took one.
pub(crate) fn carry(
    stereo: &DepthMap,
    corrected: &mut DepthMap,
    landmarks: &DepthMap,
    calib: &Calibration,
    c: &ColumnCarry,
) -> usize {
    let (w, h) = (stereo.width, stereo.height);
    let tolerance = c.disparity / calib.fb();
    let reached: Vec<bool> = corrected
        .data
        .iter()
        .zip(&stereo.data)
        .map(|(o, z)| DepthMap::valid(*z) && DepthMap::valid(*o) && o != z)
        .collect();
    // The elevation above which GDC's own correction is replaced.
    let replace_from = c.replace_above.and_then(|a| {
        let [_, hi] = envelope(landmarks, calib, ElevationBound::default().trim)?;
        Some(hi + a)
    });
    // Each source pixel's correction in inverse depth; NaN elsewhere.
    let delta: Vec<f64> = (0..w * h)
        .map(|i| {
            let z = stereo.data[i];
            let to = match c.from {
                CarrySource::Landmarks => landmarks.data[i],
                CarrySource::Corrected if reached[i] => corrected.data[i],
                CarrySource::Corrected => f32::NAN,
            };
            if DepthMap::valid(z) && DepthMap::valid(to) {
                1.0 / f64::from(to) - 1.0 / f64::from(z)
            } else {
                f64::NAN
            }
        })
        .collect();
    // The source rows of each column, top to bottom: sources are sparse
    // (a few beams' rows), so a pixel looks at these instead of every row
    // below it.
    let mut sources: Vec<Vec<usize>> = vec![Vec::new(); w];
    for (i, d) in delta.iter().enumerate() {
        if !d.is_nan() {
            sources[i % w].push(i / w);
        }
    }
    let mut carried = 0;
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let z = stereo.data[i];
            if !DepthMap::valid(z) || DepthMap::valid(landmarks.data[i]) {
                continue;
            }
            if reached[i] && replace_from.is_none() {
                continue;
            }
            let z = f64::from(z);
            let column = &sources[u];
            let first = column.partition_point(|&r| r <= v);
            let below = column[first..]
                .iter()
                .take_while(|&&r| r <= v + c.rows)
                .find(|&&r| (1.0 / f64::from(stereo.data[r * w + u]) - 1.0 / z).abs() < tolerance);
            let Some(&r) = below else { continue };
            // GDC's own correction stays at or below the replacement angle.
            if reached[i] && !replace_from.is_some_and(|e| elevation(calib, w, i, z) > e) {
                continue;
            }
            let inv = 1.0 / z + c.kept(r - v) * delta[r * w + u];
            let depth = (1.0 / inv) as f32;
            if inv > 0.0 && DepthMap::valid(depth) {
                corrected.data[i] = depth;
                carried += 1;
            }
        }
    }
    carried
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::camera::tests::object_calib;

    fn map(w: usize, h: usize, f: impl Fn(usize, usize) -> f32) -> DepthMap {
        let data = (0..h)
            .flat_map(|v| (0..w).map(move |u| (u, v)))
            .map(|(u, v)| f(u, v));
        DepthMap::from_vec(w, h, data.collect()).unwrap()
    }

    /// The definition, pixel by pixel and row by row, in f64: every row
    /// below within reach is looked at (no per-column lists).
    fn brute_force(
        stereo: &DepthMap,
        corrected: &DepthMap,
        landmarks: &DepthMap,
        fb: f64,
        c: &ColumnCarry,
    ) -> Vec<f64> {
        let (w, h) = (stereo.width, stereo.height);
        let reached = |i: usize| corrected.data[i] != stereo.data[i];
        (0..w * h)
            .map(|i| {
                let (u, v) = (i % w, i / w);
                let z = f64::from(stereo.data[i]);
                if landmarks.data[i] > 0.0 || (reached(i) && c.replace_above.is_none()) {
                    return f64::from(corrected.data[i]);
                }
                for k in 1..=c.rows {
                    if v + k >= h {
                        break;
                    }
                    let j = (v + k) * w + u;
                    let s = f64::from(stereo.data[j]);
                    let to = match c.from {
                        CarrySource::Landmarks if landmarks.data[j] > 0.0 => landmarks.data[j],
                        CarrySource::Corrected if reached(j) => corrected.data[j],
                        _ => continue,
                    };
                    if (fb / s - fb / z).abs() < c.disparity {
                        let kept = c
                            .fade
                            .map_or(1.0, |f| (1.0 - (k as f64 - 1.0) / f as f64).max(0.0));
                        return 1.0 / (1.0 / z + kept * (1.0 / f64::from(to) - 1.0 / s));
                    }
                }
                f64::from(corrected.data[i])
            })
            .collect()
    }

    #[test]
    fn a_wall_takes_the_correction_from_below_and_the_road_does_not() {
        let (w, h) = (8, 40);
        // Columns 0-3: a wall at 40 m; columns 4-7: a road whose depth
        // changes by 10% a row. Rows 30-39 are corrected (to 44 m on the
        // wall, +10% on the road).
        let stereo = map(w, h, |u, v| {
            if u < 4 {
                40.0
            } else {
                10.0 * 1.1f32.powi(40 - v as i32)
            }
        });
        let corrected = map(w, h, |u, v| {
            let s = stereo.data[v * w + u];
            if v >= 30 {
                s * 1.1
            } else {
                s
            }
        });
        let landmarks = DepthMap::zeros(w, h);
        let c = ColumnCarry {
            rows: 20,
            fade: Some(20),
            disparity: 0.3,
            from: CarrySource::Corrected,
            replace_above: None,
        };
        let mut out = corrected.clone();
        let n = carry(&stereo, &mut out, &landmarks, &object_calib(), &c);
        // The wall's 20 rows above row 30 in 4 columns; no road pixel.
        assert_eq!(n, 4 * 20);
        let want = brute_force(&stereo, &corrected, &landmarks, object_calib().fb(), &c);
        for v in 0..30 {
            for u in 0..w {
                let got = f64::from(out.data[v * w + u]);
                let want = want[v * w + u];
                assert!(
                    (got - want).abs() < 1e-4 * want,
                    "({u},{v}): {got} vs {want}"
                );
                if u >= 4 {
                    assert_eq!(out.data[v * w + u], stereo.data[v * w + u]);
                }
            }
        }
        // In full one row up, fading with the rows.
        assert!((out.data[29 * w] - 44.0).abs() < 1e-3);
        assert!(out.data[20 * w] < out.data[29 * w] && out.data[20 * w] > 40.0);
        assert_eq!(out.data[9 * w], 40.0);
    }

    #[test]
    fn corrected_and_landmark_pixels_keep_their_depth() {
        let (w, h) = (3, 10);
        let stereo = map(w, h, |_, _| 20.0);
        let corrected = map(w, h, |_, v| if v >= 8 || v == 3 { 21.0 } else { 20.0 });
        let mut landmarks = DepthMap::zeros(w, h);
        landmarks.data[7 * w + 1] = 25.0;
        let c = ColumnCarry {
            from: CarrySource::Corrected,
            replace_above: None,
            ..ColumnCarry::default()
        };
        let mut out = corrected.clone();
        carry(&stereo, &mut out, &landmarks, &object_calib(), &c);
        assert_eq!(out.data[3 * w], 21.0);
        assert_eq!(out.data[9 * w], 21.0);
        assert_eq!(out.data[7 * w + 1], 20.0);
        // Row 2 takes row 3's correction (a reached pixel), never a
        // carried one's.
        assert!((f64::from(out.data[2 * w]) - 21.0).abs() < 1e-4);
        let want = brute_force(&stereo, &corrected, &landmarks, object_calib().fb(), &c);
        assert!((f64::from(out.data[4 * w]) - want[4 * w]).abs() < 1e-4);
    }

    #[test]
    fn from_landmarks_only_the_lidar_correction_is_carried() {
        let (w, h) = (2, 12);
        let stereo = map(w, h, |_, _| 30.0);
        // GDC moved rows 9-11 of column 0 and row 5 of column 1, without
        // a landmark; column 1 has a landmark at row 10 (33 m).
        let corrected = map(w, h, |u, v| match (u, v) {
            (0, 9..) | (1, 5) => 31.0,
            (1, 10) => 33.0,
            _ => 30.0,
        });
        let mut landmarks = DepthMap::zeros(w, h);
        landmarks.data[10 * w + 1] = 33.0;
        let c = ColumnCarry {
            rows: 8,
            fade: None,
            disparity: 0.3,
            from: CarrySource::Landmarks,
            replace_above: None,
        };
        let mut out = corrected.clone();
        let n = carry(&stereo, &mut out, &landmarks, &object_calib(), &c);
        // Column 0 has no landmark: nothing is carried there.
        for v in 0..h {
            assert_eq!(out.data[v * w], corrected.data[v * w], "row {v}");
        }
        // Column 1: rows 2-9 take 33 m in full (no fade), row 5 keeps
        // GDC's value, rows 0-1 lie beyond 8 rows, row 11 is below.
        for v in 0..h {
            let want = match v {
                5 => 31.0,
                2..=10 => 33.0,
                _ => 30.0,
            };
            assert!(
                (out.data[v * w + 1] - want).abs() < 1e-4,
                "row {v}: {}",
                out.data[v * w + 1]
            );
        }
        assert_eq!(n, 7);
    }

    #[test]
    fn above_the_envelope_the_carried_landmark_correction_replaces_gdc() {
        let calib = object_calib();
        let (w, h) = (1242, 375);
        let row = calib.cv.round() as usize + 20;
        let stereo = DepthMap::from_vec(w, h, vec![30.0; w * h]).unwrap();
        // GDC moved every pixel to 31 m; the landmarks (one row, 33 m)
        // say 33 m.
        let mut corrected = DepthMap::from_vec(w, h, vec![31.0; w * h]).unwrap();
        let mut landmarks = DepthMap::zeros(w, h);
        for u in 600..610 {
            landmarks.data[row * w + u] = 33.0;
            corrected.data[row * w + u] = 33.0;
        }
        let [_, hi] = envelope(&landmarks, &calib, ElevationBound::default().trim).unwrap();
        let c = ColumnCarry {
            rows: 60,
            fade: None,
            replace_above: Some(0.5),
            ..ColumnCarry::default()
        };
        let mut out = corrected.clone();
        let n = carry(&stereo, &mut out, &landmarks, &calib, &c);
        assert!(n > 0);
        for v in row - 60..row {
            let i = v * w + 605;
            let e = elevation(&calib, w, i, 30.0);
            let want = if e > hi + 0.5 { 33.0 } else { 31.0 };
            assert!(
                (out.data[i] - want).abs() < 1e-4,
                "row {v} ({e:.2} deg): {}",
                out.data[i]
            );
            // Columns without a landmark keep GDC's value.
            assert_eq!(out.data[v * w + 100], 31.0);
        }
        // Without replace_above, GDC's values stay wherever it changed them.
        let mut kept = corrected.clone();
        let none = ColumnCarry {
            replace_above: None,
            ..c
        };
        assert_eq!(carry(&stereo, &mut kept, &landmarks, &calib, &none), 0);
        assert_eq!(kept, corrected);
    }

    #[test]
    fn the_column_lists_give_the_brute_force_answer() {
        let calib = object_calib();
        let (w, h) = (64, 120);
        // A deterministic scene: depths on a few surfaces (so that
        // disparities agree often), GDC changes and landmarks scattered.
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        let mut stereo = DepthMap::zeros(w, h);
        let mut corrected = DepthMap::zeros(w, h);
        let mut landmarks = DepthMap::zeros(w, h);
        for i in 0..w * h {
            let z = [20.0f32, 20.1, 35.0, 35.4, 50.0][(next() % 5) as usize];
            stereo.data[i] = z;
            corrected.data[i] = if next() % 4 == 0 { z * 1.05 } else { z };
            if next() % 9 == 0 {
                landmarks.data[i] = z * 1.08;
                corrected.data[i] = z * 1.08;
            }
        }
        for from in [CarrySource::Landmarks, CarrySource::Corrected] {
            for (fade, replace_above) in [(None, None), (Some(20), None), (Some(40), Some(-90.0))] {
                let c = ColumnCarry {
                    from,
                    rows: 30,
                    fade,
                    disparity: 0.3,
                    replace_above,
                };
                let want = brute_force(&stereo, &corrected, &landmarks, calib.fb(), &c);
                let mut got = corrected.clone();
                carry(&stereo, &mut got, &landmarks, &calib, &c);
                for (i, (g, e)) in got.data.iter().zip(&want).enumerate() {
                    assert!(
                        (f64::from(*g) - e).abs() < 1e-4 * e,
                        "{c:?} pixel {i}: {g} vs {e}"
                    );
                }
            }
        }
    }

    #[test]
    fn settings_out_of_range_are_refused() {
        assert!(ColumnCarry::default().check().is_ok());
        for bad in [
            ColumnCarry {
                rows: 0,
                ..ColumnCarry::default()
            },
            ColumnCarry {
                rows: MAX_ROWS + 1,
                ..ColumnCarry::default()
            },
            ColumnCarry {
                disparity: 0.0,
                ..ColumnCarry::default()
            },
            ColumnCarry {
                disparity: f64::NAN,
                ..ColumnCarry::default()
            },
            ColumnCarry {
                disparity: MAX_DISPARITY * 2.0,
                ..ColumnCarry::default()
            },
            ColumnCarry {
                fade: Some(0),
                ..ColumnCarry::default()
            },
            ColumnCarry {
                replace_above: Some(f64::INFINITY),
                ..ColumnCarry::default()
            },
        ] {
            assert!(bad.check().is_err(), "{bad:?}");
        }
    }
}
