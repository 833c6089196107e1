//! The stereo network's confidence in GDC: a per-pixel disparity noise
//! `sigma_d` from the spread of the network's distribution over
//! disparities (`disparity_std`, model contract 2).
//!
//! On the public KITTI frames the network's error is flat in its spread up
//! to about 1.2 px and grows quickly beyond
//! (docs/measurements.md#range-accuracy-steps), so
//! `sigma_d = disparity_noise + slope * max(0, std - threshold)`: pixels
//! the network is sure of keep the constant noise, uncertain ones (edges,
//! textureless regions) get more. In the diffuse
//! MAP, `sigma_d` sets each soft landmark's weight (the stereo's variance
//! against the LiDAR's) and how strongly each node keeps its stereo value
//! (the decay, scaled by `(disparity_noise / sigma_d)^2`).

use serde::{Deserialize, Serialize};

/// How `disparity_std` maps to a disparity noise.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Confidence {
    /// Spread (px) up to which a pixel keeps `disparity_noise`.
    pub threshold: f64,
    /// Noise added per px of spread beyond `threshold`.
    pub slope: f64,
}

impl Confidence {
    /// The disparity noise (px) of a pixel with spread `std` (px); a
    /// missing or invalid spread gets `base`.
    pub fn sigma(&self, base: f64, std: f32) -> f64 {
        let s = f64::from(std);
        if !s.is_finite() || s <= 0.0 {
            return base;
        }
        base + self.slope * (s - self.threshold).max(0.0)
    }

    /// Checks the fields; errors say what is wrong (the caller names the
    /// field).
    pub fn check(&self) -> std::result::Result<(), String> {
        if !(self.threshold.is_finite() && (0.0..=100.0).contains(&self.threshold)) {
            return Err(format!("threshold {} not in [0, 100] px", self.threshold));
        }
        if !(self.slope.is_finite() && (0.0..=100.0).contains(&self.slope)) {
            return Err(format!("slope {} not in [0, 100]", self.slope));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sure_pixels_keep_the_base_noise() {
        let c = Confidence {
            // Thresholds exact in f32, so the comparisons are exact too.
            threshold: 1.25,
            slope: 2.0,
        };
        assert_eq!(c.sigma(0.5, 0.8), 0.5);
        assert_eq!(c.sigma(0.5, 1.25), 0.5);
        assert_eq!(c.sigma(0.5, 2.25), 2.5);
        assert_eq!(c.sigma(0.5, f32::NAN), 0.5);
        assert_eq!(c.sigma(0.5, 0.0), 0.5);
        assert!(c.check().is_ok());
        assert!(Confidence { slope: -1.0, ..c }.check().is_err());
    }
}
