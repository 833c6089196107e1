//! Bounded extrapolation. GDC spreads a correction along the graph as far
//! as the graph reaches, but a correction learnt at the landmarks' heights
//! need not hold far above or below them: no sweep from any pose samples
//! tree canopy above the top beam, and the road near the car lies far below
//! the lowest. So the correction fades with the angle by which a pixel's
//! stereo point lies outside the elevation envelope of the frame's
//! landmarks (LiDAR frame, `atan2(z, |(x, y)|)`): in full within `margin`
//! degrees of it, to nothing over the next `ramp` degrees. Landmark pixels
//! keep their LiDAR depth.

use serde::{Deserialize, Serialize};

use crate::camera::Calibration;
use crate::depth::DepthMap;
use crate::lidar::elevation_of;

/// How far outside the landmarks' elevation envelope a correction
/// reaches (degrees).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct ElevationBound {
    /// Outside the envelope by at most this, the correction applies in
    /// full.
    pub margin: f64,
    /// Beyond the margin it fades linearly to nothing over this (0: a
    /// hard cut).
    pub ramp: f64,
    /// The share of landmarks left out at each end of the envelope, so
    /// that a few stray points do not stretch it.
    pub trim: f64,
}

impl Default for ElevationBound {
    /// Chosen by leave-one-sequence-out cross-validation with the other
    /// sweeps' settings and the column carry (docs/accuracy.md#column-carry).
    fn default() -> Self {
        ElevationBound {
            margin: 1.0,
            ramp: 2.0,
            trim: 0.005,
        }
    }
}

impl ElevationBound {
    pub fn check(&self) -> std::result::Result<(), String> {
        for (name, v) in [("margin", self.margin), ("ramp", self.ramp)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} {v} must be finite and >= 0"));
            }
        }
        if !(self.trim.is_finite() && (0.0..0.5).contains(&self.trim)) {
            return Err(format!("trim {} not in [0, 0.5)", self.trim));
        }
        Ok(())
    }

    /// The share of a correction kept `outside` degrees out of the
    /// envelope.
    pub fn factor(&self, outside: f64) -> f64 {
        let beyond = outside - self.margin;
        if beyond <= 0.0 {
            1.0
        } else if self.ramp <= 0.0 {
            0.0
        } else {
            (1.0 - beyond / self.ramp).max(0.0)
        }
    }
}

/// The elevation (degrees, LiDAR frame) of the point at pixel `i` of a
/// `width`-wide map at depth `z`.
pub(crate) fn elevation(calib: &Calibration, width: usize, i: usize, z: f64) -> f64 {
    let (u, v) = ((i % width) as f64, (i / width) as f64);
    elevation_of(calib.rect_to_velo(calib.image_to_rect(u, v, z)))
}

/// The landmarks' elevation range `[lo, hi]` (degrees), `trim` of them
/// left out at each end; `None` without landmarks.
pub(crate) fn envelope(landmarks: &DepthMap, calib: &Calibration, trim: f64) -> Option<[f64; 2]> {
    let mut e: Vec<f64> = landmarks
        .data
        .iter()
        .enumerate()
        .filter(|(_, g)| DepthMap::valid(**g))
        .map(|(i, g)| elevation(calib, landmarks.width, i, f64::from(*g)))
        .collect();
    if e.is_empty() {
        return None;
    }
    e.sort_by(f64::total_cmp);
    let cut = ((e.len() as f64) * trim).floor() as usize;
    let cut = cut.min((e.len() - 1) / 2);
    Some([e[cut], e[e.len() - 1 - cut]])
}

/// Fades `corrected`'s correction of `stereo` (in inverse depth) outside
/// the envelope of `landmarks`; returns how many pixels were damped.
pub(crate) fn bound(
    stereo: &DepthMap,
    corrected: &mut DepthMap,
    landmarks: &DepthMap,
    calib: &Calibration,
    b: &ElevationBound,
) -> usize {
    let Some([lo, hi]) = envelope(landmarks, calib, b.trim) else {
        return 0;
    };
    let mut damped = 0;
    let w = stereo.width;
    for (i, (out, &z)) in corrected.data.iter_mut().zip(&stereo.data).enumerate() {
        if *out == z || !DepthMap::valid(z) || DepthMap::valid(landmarks.data[i]) {
            continue;
        }
        let e = elevation(calib, w, i, f64::from(z));
        let outside = (lo - e).max(e - hi).max(0.0);
        let f = b.factor(outside);
        if f < 1.0 {
            let inv = 1.0 / f64::from(z) + f * (1.0 / f64::from(*out) - 1.0 / f64::from(z));
            *out = (1.0 / inv) as f32;
            damped += 1;
        }
    }
    damped
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::tests::object_calib;

    #[test]
    fn the_factor_is_full_then_ramps_to_nothing() {
        let b = ElevationBound {
            margin: 0.5,
            ramp: 1.0,
            trim: 0.0,
        };
        assert_eq!(b.factor(0.0), 1.0);
        assert_eq!(b.factor(0.5), 1.0);
        assert!((b.factor(1.0) - 0.5).abs() < 1e-12);
        assert_eq!(b.factor(2.0), 0.0);
        let hard = ElevationBound { ramp: 0.0, ..b };
        assert_eq!(hard.factor(0.51), 0.0);
    }

    #[test]
    fn corrections_fade_above_the_landmarks_and_landmarks_keep_their_depth() {
        let c = object_calib();
        let (w, h) = (1242, 375);
        let stereo = DepthMap::from_vec(w, h, vec![20.0; w * h]).unwrap();
        let mut corrected = DepthMap::from_vec(w, h, vec![22.0; w * h]).unwrap();
        // Landmarks on one row near the horizon.
        let row = c.cv.round() as usize + 20;
        let mut landmarks = DepthMap::zeros(w, h);
        for u in (560..660).step_by(10) {
            landmarks.data[row * w + u] = 22.0;
            corrected.data[row * w + u] = 22.0;
        }
        let [lo, hi] = envelope(&landmarks, &c, 0.0).unwrap();
        assert!(hi - lo < 0.1, "{lo} {hi}");
        let b = ElevationBound {
            margin: 0.5,
            ramp: 1.0,
            trim: 0.0,
        };
        let damped = bound(&stereo, &mut corrected, &landmarks, &c, &b);
        assert!(damped > 0);
        // On the landmarks' row: unchanged; far above: the stereo.
        assert_eq!(corrected.data[row * w + 600], 22.0);
        assert_eq!(corrected.data[row * w + 605], 22.0);
        assert_eq!(corrected.data[5 * w + 600], 20.0);
        // The correction fades monotonically with the angle above.
        let mut last = 22.0;
        for v in (5..row).rev() {
            let d = corrected.data[v * w + 605];
            assert!(d <= last + 1e-6 && d >= 20.0 - 1e-6, "row {v}: {d}");
            last = d;
        }
    }
}
