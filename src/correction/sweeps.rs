//! Landmarks from the frame's neighbouring sweeps. Each sweep is moved
//! into the frame's LiDAR coordinates and projected into the image; a
//! point becomes a landmark where the frame's own sweep has none, and only
//! if it passes three tests:
//!
//! - a gate against the current stereo depth, `|G - Z| < (gate +
//!   gate_quadratic G²) (1 + gate_per_second |lag|)`: stereo error grows
//!   with depth squared, pose drift and motion with the lag. It rejects
//!   most ghosts of moving objects (a point where nothing is now) and
//!   points hidden behind what the camera sees now;
//! - a consistency test (optional) against the nearest own landmark: its
//!   disparity correction must be close to this point's ([`Consistency`]);
//! - an occlusion test (optional) against the frame's nearer landmarks,
//!   own or other, within a small image window.
//!
//! Among the sweeps, the one nearest in time wins a pixel (then the
//! nearest point). The frame's own sweep always wins.

use serde::{Deserialize, Serialize};

use super::envelope::ElevationBound;
use crate::camera::Calibration;
use crate::depth::DepthMap;
use crate::gdc::Visibility;
use crate::lidar::{project_to_depth, ProjectionOptions, Scan};
use crate::sweep::Sweep;

/// The test of a sweep point against the frame's own landmarks nearby: a
/// static scene's correction varies slowly in disparity, so a point whose
/// correction `fb (1/G - 1/Z)` differs from the nearest own landmark's by
/// more than `disparity` px is something that moved (a ghost).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Consistency {
    /// Half-height and half-width of the window searched for an own
    /// landmark (px).
    pub half_rows: usize,
    pub half_cols: usize,
    /// The largest difference of disparity correction (px).
    pub disparity: f64,
}

impl Consistency {
    fn check(&self) -> std::result::Result<(), String> {
        if self.half_rows > 64 || self.half_cols > 64 {
            return Err("consistency window half-sizes must be at most 64 px".into());
        }
        if !(self.disparity.is_finite() && self.disparity > 0.0) {
            return Err(format!(
                "consistency.disparity {} must be finite and > 0",
                self.disparity
            ));
        }
        Ok(())
    }
}

/// Which sweeps are used and the tests their points pass.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct SweepSettings {
    /// Sweeps used on each side of the frame, nearest in time first.
    pub window: usize,
    /// Future sweeps (negative lag) are used too; `false` is causal.
    pub future: bool,
    /// The stereo gate (m, 1/m, 1/s): see the module documentation.
    pub gate: f64,
    pub gate_quadratic: f64,
    pub gate_per_second: f64,
    /// The occlusion test against nearer landmarks; `None` skips it.
    pub visibility: Option<Visibility>,
    /// The test against the frame's own landmarks nearby; `None` skips
    /// it.
    pub consistency: Option<Consistency>,
    /// The elevation bound of a frame corrected with other sweeps, unless
    /// `GdcOptions::extrapolation` sets one for every frame (see
    /// [`super::envelope`]); chosen with the sweeps' other settings.
    pub extrapolation: Option<ElevationBound>,
}

impl Default for SweepSettings {
    /// Chosen by leave-one-sequence-out cross-validation over the public
    /// frames (`plpp eval-gdc --sweeps ... --cv-by-sequence --candidates
    /// docs/candidates/sweeps.json`, docs/accuracy.md#multi-sweep) among
    /// settings with the consistency test: without it, ghosts of moving
    /// objects make their pixels worse than with the frame's own sweep
    /// alone.
    fn default() -> Self {
        SweepSettings {
            window: 9,
            future: true,
            gate: 0.5,
            gate_quadratic: 0.003,
            gate_per_second: 0.0,
            visibility: Some(Visibility {
                half_rows: 2,
                half_cols: 3,
                relative: 0.1,
            }),
            consistency: Some(Consistency {
                half_rows: 12,
                half_cols: 12,
                disparity: 0.7,
            }),
            extrapolation: Some(ElevationBound::default()),
        }
    }
}

impl SweepSettings {
    pub fn check(&self) -> std::result::Result<(), String> {
        if self.window > crate::sweep::MAX_SWEEPS {
            return Err(format!(
                "window {} over {}",
                self.window,
                crate::sweep::MAX_SWEEPS
            ));
        }
        for (name, v) in [
            ("gate", self.gate),
            ("gate_quadratic", self.gate_quadratic),
            ("gate_per_second", self.gate_per_second),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} {v} must be finite and >= 0"));
            }
        }
        if let Some(v) = &self.visibility {
            v.check().map_err(|e| format!("visibility: {e}"))?;
        }
        if let Some(c) = &self.consistency {
            c.check()?;
        }
        if let Some(b) = &self.extrapolation {
            b.check().map_err(|e| format!("extrapolation: {e}"))?;
        }
        Ok(())
    }

    /// The sweeps used, nearest in time first: up to `window` past ones
    /// and, when `future`, up to `window` future ones. A sweep with lag 0
    /// counts as past.
    pub fn chosen<'a>(&self, sweeps: &'a [Sweep]) -> Vec<&'a Sweep> {
        let mut past: Vec<&Sweep> = sweeps.iter().filter(|s| s.lag >= 0.0).collect();
        let mut future: Vec<&Sweep> = sweeps.iter().filter(|s| s.lag < 0.0).collect();
        past.sort_by(|a, b| a.lag.total_cmp(&b.lag));
        future.sort_by(|a, b| b.lag.total_cmp(&a.lag));
        past.truncate(self.window);
        future.truncate(if self.future { self.window } else { 0 });
        let mut all: Vec<&Sweep> = past.into_iter().chain(future).collect();
        all.sort_by(|a, b| a.lag.abs().total_cmp(&b.lag.abs()));
        all
    }

    fn tolerance(&self, g: f64, lag: f64) -> f64 {
        (self.gate + self.gate_quadratic * g * g) * (1.0 + self.gate_per_second * lag.abs())
    }
}

/// What the sweeps gave.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SweepLandmarks {
    /// Sweeps used.
    pub sweeps: usize,
    /// Pixels that got a landmark from another sweep.
    pub added: usize,
    /// Pixels refused by the stereo gate.
    pub gated_out: usize,
    /// Pixels refused as occluded.
    pub occluded: usize,
    /// Pixels refused as inconsistent with the own landmarks nearby.
    #[serde(skip_serializing_if = "crate::gdc::is_zero")]
    pub inconsistent: usize,
}

/// The disparity correction `fb (1/g - 1/z)` of the nearest own landmark
/// to pixel `(u, v)` within the window, if any (nearest by the larger of
/// the row and column distance, then row-major order).
fn own_correction(
    own: &DepthMap,
    stereo: &DepthMap,
    (u, v): (usize, usize),
    c: &Consistency,
    fb: f64,
) -> Option<f64> {
    let (w, h) = (own.width, own.height);
    let rows = v.saturating_sub(c.half_rows)..(v + c.half_rows + 1).min(h);
    let cols = u.saturating_sub(c.half_cols)..(u + c.half_cols + 1).min(w);
    let mut best: Option<(usize, f64)> = None;
    for y in rows {
        for x in cols.clone() {
            let (g, z) = (own.data[y * w + x], stereo.data[y * w + x]);
            if !(DepthMap::valid(g) && DepthMap::valid(z)) {
                continue;
            }
            let ring = y.abs_diff(v).max(x.abs_diff(u));
            if best.is_none_or(|(r, _)| ring < r) {
                best = Some((ring, fb * (1.0 / f64::from(g) - 1.0 / f64::from(z))));
            }
        }
    }
    best.map(|(_, c)| c)
}

/// The frame's landmarks with those of the sweeps `settings` chooses
/// among `sweeps` ([`SweepSettings::chosen`]) added where they pass (see
/// the module documentation), and what was added. `own` is the frame's own
/// landmark map, `stereo` the depth the gate compares with.
pub fn merge(
    own: &DepthMap,
    stereo: &DepthMap,
    calib: &Calibration,
    sweeps: &[Sweep],
    settings: &SweepSettings,
) -> (DepthMap, SweepLandmarks) {
    let sweeps = settings.chosen(sweeps);
    let (w, h) = (own.width, own.height);
    let mut merged = own.clone();
    // Per pixel: whether another sweep gave it, for the occlusion test
    // that only drops other sweeps' points.
    let mut from_sweep = vec![false; w * h];
    let fb = calib.fb();
    let mut stats = SweepLandmarks {
        sweeps: sweeps.len(),
        ..SweepLandmarks::default()
    };
    for sweep in &sweeps {
        let scan = Scan {
            points: sweep.moved(),
            dropped_non_finite: 0,
        };
        let map = project_to_depth(&scan, calib, w, h, ProjectionOptions::default());
        for (i, &g) in map.data.iter().enumerate() {
            if !DepthMap::valid(g) || DepthMap::valid(merged.data[i]) {
                continue;
            }
            let z = stereo.data[i];
            if !DepthMap::valid(z) {
                continue;
            }
            let tol = settings.tolerance(f64::from(g), sweep.lag);
            if (f64::from(g) - f64::from(z)).abs() >= tol {
                stats.gated_out += 1;
                continue;
            }
            if let Some(c) = &settings.consistency {
                let mine = fb * (1.0 / f64::from(g) - 1.0 / f64::from(z));
                if let Some(near) = own_correction(own, stereo, (i % w, i / w), c, fb) {
                    if (mine - near).abs() > c.disparity {
                        stats.inconsistent += 1;
                        continue;
                    }
                }
            }
            merged.data[i] = g;
            from_sweep[i] = true;
        }
    }
    if let Some(v) = &settings.visibility {
        let (visible, _) = v.visible(&merged);
        for (i, from) in from_sweep.iter_mut().enumerate() {
            if *from && !DepthMap::valid(visible.data[i]) {
                merged.data[i] = 0.0;
                *from = false;
                stats.occluded += 1;
            }
        }
    }
    stats.added = from_sweep.iter().filter(|f| **f).count();
    (merged, stats)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{identity, tests::object_calib};

    /// A LiDAR point at pixel (u, v) and depth z.
    fn point_at(c: &Calibration, u: f64, v: f64, z: f64) -> [f32; 4] {
        let p = c.rect_to_velo(c.image_to_rect(u, v, z));
        [p[0] as f32, p[1] as f32, p[2] as f32, 0.0]
    }

    fn sweep(points: Vec<[f32; 4]>, lag: f64) -> Sweep {
        Sweep {
            points,
            to_frame: identity(),
            lag,
        }
    }

    #[test]
    fn own_wins_the_gate_refuses_ghosts_and_the_nearest_lag_wins() {
        let c = object_calib();
        let (w, h) = (1242, 375);
        let stereo = DepthMap::from_vec(w, h, vec![20.0; w * h]).unwrap();
        let mut own = DepthMap::zeros(w, h);
        own.data[200 * w + 600] = 20.5;
        let a = sweep(
            vec![
                point_at(&c, 600.0, 200.0, 19.0), // on the own pixel: loses
                point_at(&c, 610.0, 200.0, 20.3), // passes
                point_at(&c, 620.0, 200.0, 30.0), // a ghost: gated out
            ],
            0.2,
        );
        let b = sweep(vec![point_at(&c, 610.0, 200.0, 20.6)], 0.1);
        let settings = SweepSettings {
            visibility: None,
            ..SweepSettings::default()
        };
        let (m, s) = merge(&own, &stereo, &c, std::slice::from_ref(&a), &settings);
        assert_eq!(m.data[200 * w + 600], 20.5);
        assert!((m.data[200 * w + 610] - 20.3).abs() < 1e-3);
        assert_eq!(m.data[200 * w + 620], 0.0);
        assert_eq!((s.added, s.gated_out, s.sweeps), (1, 1, 1));
        // With both, b (lag 0.1) is nearer in time than a and wins 610.
        let both = [a, b];
        let (m, _) = merge(&own, &stereo, &c, &both, &settings);
        assert!((m.data[200 * w + 610] - 20.6).abs() < 1e-3);
    }

    #[test]
    fn a_point_whose_correction_disagrees_with_the_own_ring_nearby_is_a_ghost() {
        let c = object_calib();
        let (w, h) = (1242, 375);
        let fb = c.fb();
        // The stereo reads 25 m everywhere; the own ring, 5 rows up, says
        // the truth is 26 m (a disparity correction of about -0.6 px).
        let stereo = DepthMap::from_vec(w, h, vec![25.0; w * h]).unwrap();
        let mut own = DepthMap::zeros(w, h);
        for u in 500..700 {
            own.data[195 * w + u] = 26.0;
        }
        let consistent = point_at(&c, 600.0, 200.0, 26.2);
        // A car that moved: 2 m nearer than the own ring implies.
        let ghost = point_at(&c, 610.0, 200.0, 24.0);
        let far_away = point_at(&c, 600.0, 300.0, 24.0);
        let s = sweep(vec![consistent, ghost, far_away], 0.1);
        let settings = SweepSettings {
            visibility: None,
            consistency: Some(Consistency {
                half_rows: 12,
                half_cols: 12,
                disparity: 0.5,
            }),
            ..SweepSettings::default()
        };
        let (m, st) = merge(&own, &stereo, &c, std::slice::from_ref(&s), &settings);
        assert!(DepthMap::valid(m.data[200 * w + 600]));
        assert_eq!(m.data[200 * w + 610], 0.0);
        // With no own landmark in reach there is no evidence against it.
        assert!(DepthMap::valid(m.data[300 * w + 600]));
        assert_eq!((st.added, st.inconsistent), (2, 1));
        let ghost_px = fb * (1.0 / 24.0 - 1.0 / 25.0) - fb * (1.0 / 26.0 - 1.0 / 25.0);
        assert!(ghost_px > 0.5, "{ghost_px}");
    }

    #[test]
    fn the_window_and_causality_choose_the_sweeps() {
        let lags = [0.3, -0.1, 0.1, 0.2, -0.2, -0.3];
        let sweeps: Vec<Sweep> = lags.iter().map(|&l| sweep(vec![], l)).collect();
        let lag_of =
            |s: &SweepSettings| -> Vec<f64> { s.chosen(&sweeps).iter().map(|s| s.lag).collect() };
        let two = SweepSettings {
            window: 2,
            ..SweepSettings::default()
        };
        // Nearest in time first; at equal |lag| the past sweep first.
        assert_eq!(lag_of(&two), [0.1, -0.1, 0.2, -0.2]);
        let causal = SweepSettings {
            future: false,
            ..two
        };
        assert_eq!(lag_of(&causal), [0.1, 0.2]);
    }

    #[test]
    fn an_occluded_sweep_point_is_dropped_and_own_points_are_kept() {
        let c = object_calib();
        let (w, h) = (1242, 375);
        let mut stereo = DepthMap::from_vec(w, h, vec![30.0; w * h]).unwrap();
        stereo.data[200 * w + 601] = 10.0;
        let mut own = DepthMap::zeros(w, h);
        own.data[200 * w + 600] = 10.0;
        own.data[200 * w + 700] = 30.0;
        let s = sweep(vec![point_at(&c, 602.0, 200.0, 30.0)], 0.1);
        let settings = SweepSettings {
            consistency: None,
            ..SweepSettings::default()
        };
        let (m, st) = merge(&own, &stereo, &c, std::slice::from_ref(&s), &settings);
        assert_eq!(m.data[200 * w + 602], 0.0);
        assert_eq!((st.added, st.occluded), (0, 1));
        assert_eq!(m.data[200 * w + 600], 10.0);
        assert_eq!(m.data[200 * w + 700], 30.0);
    }
}
