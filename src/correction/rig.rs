//! Rig self-calibration: the stereo rig's disparity offset and
//! focal-baseline scale, estimated from one frame's landmarks.
//!
//! A rig whose calibration is off shows it in every frame's disparity:
//! a principal-point or rectification error adds an offset `o` (px), a
//! wrong focal length or baseline scales the disparity by `k`. At the
//! landmark pixels the stereo disparity `d_s = fb / z_s` and the LiDAR's
//! `d_l = fb / z_l` then follow `d_s = k d_l + o`. The fit is a robust
//! line (Tukey's biweight by iteratively reweighted least squares, from
//! the least-squares start), on confident pixels only where the network
//! gives its spread: at object edges the soft-argmin averages two peaks
//! and reads a depth between them, an error that is the network's, not
//! the rig's.
//!
//! The reported `fb_scale` is `1 / k`: the factor the calibration's
//! focal-baseline product is off by (`1.02` = the rig's true `fb` is 2%
//! larger than the one used). The fit is equivariant: a frame whose
//! disparity is changed to `c d_s + o'` gets `k c` and `o c + o'`
//! exactly, because the start is least squares and the weights depend on
//! residuals relative to their median absolute deviation, both of which
//! transform with the response.
//!
//! The uncertainties are the weighted fit's standard errors, inflated by
//! the design effect of correlated neighbours: landmarks along a beam are
//! not independent (the network's receptive field spans many pixels), so
//! the residuals' lag-1 autocorrelation `rho` in raster order (an AR(1)
//! model) multiplies the variance by `(1 + rho) / (1 - rho)`. They
//! describe the measurement noise only: a bias of the network itself at
//! the landmarks is not in them (docs/measurements.md#rig-self-calibration).

use serde::{Deserialize, Serialize};

use crate::depth::DepthMap;
use crate::stats::median_in_place;

/// The largest design effect taken (a residual sequence this correlated
/// is one error, not many).
const MAX_DESIGN_EFFECT: f64 = 1000.0;
/// Tukey's biweight constant, in units of the residuals' robust sigma
/// (95% efficiency under Gaussian noise).
const TUKEY_C: f64 = 4.685;
/// IRLS iterations: the fit settles in a handful.
const ITERATIONS: usize = 20;

/// Which landmarks the estimate uses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigSettings {
    /// Landmarks whose network spread is above this (px) are left out (no
    /// effect on frames without a spread map).
    pub max_std: f32,
    /// LiDAR depth range (m) of the landmarks used.
    pub depth_range: (f32, f32),
    /// Fewer usable landmarks than this give no estimate.
    pub min_points: usize,
}

impl Default for RigSettings {
    fn default() -> Self {
        RigSettings {
            // Below the spread where the network's error starts growing.
            max_std: 1.2,
            // The near limit keeps the edge-heavy close range out; the far
            // one keeps disparities above the noise.
            depth_range: (5.0, 60.0),
            min_points: 50,
        }
    }
}

/// A frame's rig estimate.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RigEstimate {
    /// Disparity offset (px): the stereo's disparity less the LiDAR's at
    /// zero disparity.
    pub offset_px: f64,
    pub offset_sigma_px: f64,
    /// The focal-baseline scale `1 / k` (1 = as calibrated).
    pub fb_scale: f64,
    pub fb_scale_sigma: f64,
    /// Landmarks the fit used, and those of them with non-zero weight.
    pub points: usize,
    pub inliers: usize,
}

impl RigEstimate {
    /// The disparity the rig would have given at `d` (px) once corrected:
    /// `(d - o) / k`, the inverse of the fitted line.
    pub fn corrected_disparity(&self, d: f64) -> f64 {
        (d - self.offset_px) * self.fb_scale
    }

    /// Applies the estimate's inverse to a depth map with focal-baseline
    /// `fb`: each valid depth `z` becomes `fb / ((fb / z - o) / k)`.
    /// Pixels whose corrected disparity is not positive become invalid.
    pub fn apply(&self, depth: &DepthMap, fb: f64) -> DepthMap {
        let mut out = depth.clone();
        for z in &mut out.data {
            if DepthMap::valid(*z) {
                let d = self.corrected_disparity(fb / f64::from(*z));
                *z = if d > 0.0 { (fb / d) as f32 } else { 0.0 };
            }
        }
        out
    }
}

/// The pairs `(d_l, d_s)` the fit uses: landmarks in the depth range with a
/// valid stereo depth, confident where a spread map is given.
fn pairs(
    stereo: &DepthMap,
    landmarks: &DepthMap,
    fb: f64,
    disparity_std: Option<&DepthMap>,
    s: &RigSettings,
) -> Vec<(f64, f64)> {
    let (near, far) = s.depth_range;
    let mut out = Vec::new();
    for (i, (&zl, &zs)) in landmarks.data.iter().zip(&stereo.data).enumerate() {
        if !(DepthMap::valid(zl) && DepthMap::valid(zs)) || zl < near || zl > far {
            continue;
        }
        if let Some(std) = disparity_std {
            let v = std.data[i];
            if !(v.is_finite() && v <= s.max_std) {
                continue;
            }
        }
        out.push((fb / f64::from(zl), fb / f64::from(zs)));
    }
    out
}

/// Weighted least squares of `y = k x + o`: `(k, o, the normal matrix's
/// inverse as (xx, xo, oo))`, or `None` when the design is singular.
fn weighted_line(p: &[(f64, f64)], w: &[f64]) -> Option<(f64, f64, [f64; 3])> {
    let (mut sw, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (&(x, y), &wi) in p.iter().zip(w) {
        sw += wi;
        sx += wi * x;
        sy += wi * y;
        sxx += wi * x * x;
        sxy += wi * x * y;
    }
    let det = sw * sxx - sx * sx;
    if !(det.is_finite() && det > 1e-12 * sw * sxx) {
        return None;
    }
    let k = (sw * sxy - sx * sy) / det;
    let o = (sy - k * sx) / sw;
    Some((k, o, [sw / det, -sx / det, sxx / det]))
}

/// `(1 + rho) / (1 - rho)` for the lag-1 autocorrelation `rho` of the
/// inliers' residuals in raster order, at least 1.
fn design_effect(p: &[(f64, f64)], w: &[f64], k: f64, o: f64) -> f64 {
    let r: Vec<f64> = p
        .iter()
        .zip(w)
        .filter(|(_, &wi)| wi > 0.0)
        .map(|(&(x, y), _)| y - k * x - o)
        .collect();
    if r.len() < 3 {
        return 1.0;
    }
    let mean = r.iter().sum::<f64>() / r.len() as f64;
    let var: f64 = r.iter().map(|v| (v - mean).powi(2)).sum();
    let cov: f64 = r.windows(2).map(|x| (x[0] - mean) * (x[1] - mean)).sum();
    if var <= 0.0 {
        return 1.0;
    }
    let rho = (cov / var).clamp(0.0, 0.999);
    ((1.0 + rho) / (1.0 - rho)).min(MAX_DESIGN_EFFECT)
}

/// Estimates the rig's offset and scale from a frame's landmarks, or
/// `None` when too few landmarks qualify or the fit is degenerate (all at
/// one depth).
pub fn estimate(
    stereo: &DepthMap,
    landmarks: &DepthMap,
    fb: f64,
    disparity_std: Option<&DepthMap>,
    s: &RigSettings,
) -> Option<RigEstimate> {
    let p = pairs(stereo, landmarks, fb, disparity_std, s);
    if p.len() < s.min_points.max(3) {
        return None;
    }
    let mut w = vec![1.0; p.len()];
    let (mut k, mut o, mut inv) = weighted_line(&p, &w)?;
    for _ in 0..ITERATIONS {
        let r: Vec<f64> = p.iter().map(|&(x, y)| y - k * x - o).collect();
        let mut abs: Vec<f64> = r.iter().map(|v| v.abs()).collect();
        let sigma = 1.4826 * median_in_place(&mut abs).unwrap_or(0.0);
        if sigma <= 0.0 {
            break;
        }
        let c = TUKEY_C * sigma;
        for (wi, ri) in w.iter_mut().zip(&r) {
            let u = ri / c;
            *wi = if u.abs() < 1.0 {
                (1.0 - u * u).powi(2)
            } else {
                0.0
            };
        }
        let Some(next) = weighted_line(&p, &w) else {
            break;
        };
        (k, o, inv) = next;
    }
    let inliers = w.iter().filter(|&&v| v > 0.0).count();
    let (mut swr2, mut sw) = (0.0, 0.0);
    for (&(x, y), &wi) in p.iter().zip(&w) {
        let r = y - k * x - o;
        swr2 += wi * r * r;
        sw += wi;
    }
    // Residual variance per unit weight, with the two fitted parameters
    // taken off the effective count, then the correlated neighbours.
    let n_eff = inliers as f64;
    let dof = (n_eff - 2.0).max(1.0);
    let var = swr2 / sw * n_eff / dof * design_effect(&p, &w, k, o);
    let var_k = var * inv[0];
    let var_o = var * inv[2];
    if !(k > 0.0 && k.is_finite() && o.is_finite()) {
        return None;
    }
    Some(RigEstimate {
        offset_px: o,
        offset_sigma_px: var_o.max(0.0).sqrt(),
        fb_scale: 1.0 / k,
        // d(1/k) = dk / k^2.
        fb_scale_sigma: var_k.max(0.0).sqrt() / (k * k),
        points: p.len(),
        inliers,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic frame: landmarks at depths 5-60 m; the stereo is the
    /// truth seen through a rig with offset `o` and scale `k`, plus a
    /// deterministic noise and a few gross outliers.
    fn frame(o: f64, k: f64) -> (DepthMap, DepthMap, f64) {
        let (w, h) = (400, 40);
        let fb = 389.0;
        let mut lidar = DepthMap::zeros(w, h);
        let mut stereo = DepthMap::zeros(w, h);
        for v in (0..h).step_by(4) {
            for u in 0..w {
                let z = 5.0 + 55.0 * ((u * 7 + v * 13) % 400) as f64 / 400.0;
                let i = v * w + u;
                lidar.data[i] = z as f32;
                // Noise +-0.1 px, and every 37th pixel an edge error.
                let noise = 0.1 * (((i * 2654435761) % 1000) as f64 / 500.0 - 1.0);
                let edge = if i % 37 == 0 { 3.0 } else { 0.0 };
                let d = k * fb / z + o + noise + edge;
                stereo.data[i] = (fb / d) as f32;
            }
        }
        (stereo, lidar, fb)
    }

    #[test]
    fn recovers_a_known_offset_and_scale() {
        for (o, k) in [
            (0.0, 1.0),
            (0.3, 1.0),
            (-1.0, 1.0),
            (0.0, 1.0 / 1.02),
            (1.0, 1.02),
        ] {
            let (stereo, lidar, fb) = frame(o, k);
            let e = estimate(&stereo, &lidar, fb, None, &RigSettings::default()).unwrap();
            assert!((e.offset_px - o).abs() < 0.02, "{o} {k}: {e:?}");
            assert!((e.fb_scale - 1.0 / k).abs() < 1e-3, "{o} {k}: {e:?}");
            // The edge errors are rejected, not averaged in.
            assert!(e.inliers < e.points, "{e:?}");
            assert!(e.offset_sigma_px > 0.0 && e.offset_sigma_px < 0.05, "{e:?}");
        }
    }

    #[test]
    fn applying_the_estimate_undoes_the_miscalibration() {
        let (stereo, lidar, fb) = frame(0.5, 1.0 / 1.02);
        let e = estimate(&stereo, &lidar, fb, None, &RigSettings::default()).unwrap();
        let fixed = e.apply(&stereo, fb);
        let again = estimate(&fixed, &lidar, fb, None, &RigSettings::default()).unwrap();
        assert!(again.offset_px.abs() < 1e-6, "{again:?}");
        assert!((again.fb_scale - 1.0).abs() < 1e-6, "{again:?}");
    }

    #[test]
    fn unconfident_pixels_and_too_few_points_are_left_out() {
        let (stereo, lidar, fb) = frame(0.0, 1.0);
        let mut std = DepthMap::zeros(stereo.width, stereo.height);
        std.data.iter_mut().for_each(|v| *v = 2.0);
        assert_eq!(
            estimate(&stereo, &lidar, fb, Some(&std), &RigSettings::default()),
            None
        );
        let empty = DepthMap::zeros(stereo.width, stereo.height);
        assert_eq!(
            estimate(&stereo, &empty, fb, None, &RigSettings::default()),
            None
        );
    }
}
