//! GDC settings, with the published code's values as defaults where the
//! paper fixes them.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Which step-2 problem is solved.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// The paper's eq. 11 as written: fix landmarks, minimise
    /// `||Z' - W Z'||^2` by CG from the stereo depth, stopped at
    /// `paper_tolerance` (the early stop is part of the method).
    Paper,
    /// Default: diffuse the landmark corrections over the graph with a
    /// decay term; well-posed (SPD) by construction and solved to
    /// convergence. See the module documentation.
    #[default]
    Diffuse,
}

/// In which quantity corrections are diffused (diffuse mode).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Domain {
    /// Corrections of inverse depth: stereo errors are roughly constant in
    /// disparity, so a disparity offset learned at one depth transfers.
    #[default]
    Inverse,
    /// Corrections of depth in metres.
    Depth,
}

/// How the k-NN graph is searched.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum KnnSearch {
    /// Exact, by a k-d tree.
    Exact,
    /// Candidates from a 7x15 image window around each pixel (approximate:
    /// exact for most points on KITTI); used only without voxels, where
    /// every node is its own pixel.
    #[default]
    ImageWindow,
}

/// The box of rectified-camera space that takes part (metres).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Region {
    /// Depth: `z_min < z < z_max`.
    pub z: [f64; 2],
    /// `x_min <= x < x_max`.
    pub x: [f64; 2],
    /// `y_min <= y < y_max` (y points down).
    pub y: [f64; 2],
}

impl Default for Region {
    fn default() -> Self {
        Region {
            z: [1.0, 80.0],
            x: [-40.0, 40.0],
            y: [-1.0, 2.5],
        }
    }
}

/// All GDC settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GdcOptions {
    pub mode: Mode,
    /// Neighbours per point in the k-NN graph.
    pub k: usize,
    pub knn: KnnSearch,
    /// Elevation band `[lo, hi)` in degrees of `asin(y / |p|)` (y down);
    /// `None` uses every point of the region.
    pub band: Option<[f64; 2]>,
    pub region: Region,
    /// Edge of the sub-sampling voxel (m); `None` keeps every point.
    pub voxel: Option<f64>,
    /// A landmark is used when
    /// `|Z - G| < gate + gate_relative * G + gate_quadratic * G^2`.
    /// The quadratic term follows stereo error, which grows with depth
    /// squared (a fixed disparity error).
    pub gate: f64,
    pub gate_relative: f64,
    pub gate_quadratic: f64,
    /// Diffuse mode: decay weight `lambda` of `lambda * ||C||^2`, relative
    /// to a point's degree in the graph.
    pub lambda: f64,
    /// Diffuse mode: the corrected quantity.
    pub domain: Domain,
    /// Paper mode: CG stops when `||r|| <= paper_tolerance * ||b||`
    /// (the published batch script: 5e-4).
    pub paper_tolerance: f64,
    /// Diffuse mode: CG stops when `||r|| <= tolerance * ||b||`, from zero
    /// corrections. The default 1e-2 is chosen for speed, its accuracy
    /// table close to the converged one; set 1e-4 for the converged answer
    /// (`--gdc-options '{"tolerance":1e-4}'`). The README has the measured
    /// comparison.
    pub tolerance: f64,
    pub max_iterations: usize,
    /// Step-1 regulariser (m^2) added to the centred neighbour variance.
    pub weight_epsilon: f64,
}

impl Default for GdcOptions {
    /// The default (diffuse) settings, chosen by the pooled accuracy on the
    /// 24 reference frames (`plpp eval-gdc`, see the README): a wider band
    /// than the paper's (corrections reach the 64-beam rows around the
    /// four beams), 0.1 m voxels, a depth-dependent gate.
    fn default() -> Self {
        GdcOptions {
            mode: Mode::Diffuse,
            k: 10,
            knn: KnnSearch::ImageWindow,
            band: Some([-1.0, 6.0]),
            region: Region::default(),
            voxel: Some(0.1),
            gate: 1.0,
            gate_relative: 0.0,
            gate_quadratic: 0.002,
            lambda: 1e-4,
            domain: Domain::Inverse,
            paper_tolerance: 5e-4,
            tolerance: 1e-2,
            max_iterations: 2000,
            weight_epsilon: 1e-12,
        }
    }
}

impl GdcOptions {
    /// The paper's settings (the published code's defaults): its band,
    /// full resolution, a 2 m gate.
    pub fn paper() -> Self {
        GdcOptions {
            mode: Mode::Paper,
            knn: KnnSearch::Exact,
            band: Some([-0.1, 3.0]),
            voxel: None,
            gate: 2.0,
            gate_quadratic: 0.0,
            ..Self::default()
        }
    }

    /// Checks every field; errors name it.
    pub fn validate(&self) -> Result<()> {
        let bad = |f: &str, r: String| Err(Error::invalid(format!("gdc.{f}"), r));
        if !(1..=64).contains(&self.k) {
            return bad("k", format!("{} not in 1..=64", self.k));
        }
        if let Some([lo, hi]) = self.band {
            if !(lo.is_finite() && hi.is_finite() && lo < hi && lo >= -90.0 && hi <= 90.0) {
                return bad(
                    "band",
                    format!("[{lo}, {hi}) must satisfy -90 <= lo < hi <= 90"),
                );
            }
        }
        for (name, [lo, hi]) in [
            ("region.z", self.region.z),
            ("region.x", self.region.x),
            ("region.y", self.region.y),
        ] {
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return bad(name, format!("[{lo}, {hi}) must be finite with lo < hi"));
            }
        }
        if self.region.z[0] < 0.0 {
            return bad("region.z", "depths must be >= 0".into());
        }
        if let Some(v) = self.voxel {
            if !(v.is_finite() && v > 0.0) {
                return bad("voxel", format!("{v} must be > 0 (or null for off)"));
            }
        }
        for (name, v) in [
            ("gate", self.gate),
            ("gate_relative", self.gate_relative),
            ("gate_quadratic", self.gate_quadratic),
            ("lambda", self.lambda),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, format!("{v} must be finite and >= 0"));
            }
        }
        for (name, v) in [
            ("paper_tolerance", self.paper_tolerance),
            ("tolerance", self.tolerance),
            ("weight_epsilon", self.weight_epsilon),
        ] {
            if !(v.is_finite() && v > 0.0 && v < 1.0) {
                return bad(name, format!("{v} must be in (0, 1)"));
            }
        }
        if self.max_iterations == 0 || self.max_iterations > 1_000_000 {
            return bad(
                "max_iterations",
                format!("{} not in 1..=1000000", self.max_iterations),
            );
        }
        Ok(())
    }
}
