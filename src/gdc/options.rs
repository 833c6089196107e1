//! GDC settings, with the published code's values as defaults where the
//! paper fixes them.

use serde::{Deserialize, Serialize};

use super::confidence::Confidence;
use super::visibility::Visibility;
use crate::correction::column_carry::ColumnCarry;
use crate::correction::envelope::ElevationBound;
use crate::correction::sweeps::SweepSettings;
use crate::error::{Error, Result};

/// Which step-2 problem is solved.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, utoipa::ToSchema)]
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
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, utoipa::ToSchema)]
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
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, utoipa::ToSchema)]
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
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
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
    /// Diffuse mode, soft landmarks: the LiDAR's effective range noise
    /// `sigma_r` (m) as a stereo pixel sees it (sensor noise plus the
    /// projection's mismatch at surfaces). `None`: every landmark is
    /// fixed to its LiDAR depth. See the module documentation of `gdc`.
    pub lidar_noise: Option<f64>,
    /// Diffuse mode, soft landmarks: the stereo network's disparity noise
    /// `sigma_d` (px). Only `lidar_noise / disparity_noise` matters.
    pub disparity_noise: f64,
    /// Paper mode: CG stops when `||r|| <= paper_tolerance * ||b||`
    /// (the published batch script: 5e-4).
    pub paper_tolerance: f64,
    /// Diffuse mode: CG stops when `||r|| <= tolerance * ||b||`, from zero
    /// corrections. The default 1e-2 is chosen for speed, its accuracy
    /// table close to the converged one; set 1e-4 for the converged answer
    /// (`--gdc-options '{"tolerance":1e-4}'`); the measured comparison:
    /// docs/measurements.md#gdc-tolerance.
    pub tolerance: f64,
    pub max_iterations: usize,
    /// Step-1 regulariser (m^2) added to the centred neighbour variance.
    pub weight_epsilon: f64,
    /// Diffuse mode: a per-pixel disparity noise from the network's
    /// `disparity_std`, when the frame comes with one (see
    /// [`super::confidence`]); `None` (or a frame without the map) keeps
    /// `disparity_noise` everywhere.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub confidence: Option<Confidence>,
    /// Drops landmarks a nearer landmark occludes from the camera (see
    /// [`super::visibility`]); `None` keeps every landmark.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub visibility: Option<Visibility>,
    /// Corrects the stereo depth by the frame's own rig estimate (disparity
    /// offset and focal-baseline scale from its landmarks, see
    /// `correction::rig`) before GDC. Off by default: on the public frames
    /// the estimate is mostly the network's own bias at the landmarks.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub self_calibrate: bool,
    /// Landmarks from the frame's other sweeps, when a frame comes with
    /// them (see `correction::sweeps`); `None` uses the frame's own sweep
    /// only.
    pub sweeps: Option<SweepSettings>,
    /// Fades the correction outside the elevation envelope of the
    /// frame's landmarks (see `correction::envelope`), on every frame;
    /// `None` leaves it to `sweeps.extrapolation` on frames corrected with
    /// other sweeps, and lets a single sweep's correction reach wherever
    /// the graph does (on the public frames a bound costs a single sweep
    /// at 10-20 m and gains it nothing: docs/accuracy.md#multi-sweep).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub extrapolation: Option<ElevationBound>,
    /// Carries the correction up image columns into the pixels it left
    /// unchanged, along surfaces whose stereo depth stays constant (see
    /// `correction::column_carry`); `None` leaves them the stereo's.
    pub column_carry: Option<ColumnCarry>,
}

impl Default for GdcOptions {
    /// The default (diffuse) settings, chosen by leave-one-sequence-out
    /// cross-validation over the public frames' eight sequences (`plpp
    /// eval-gdc --cv-by-sequence`, docs/measurements.md#cv-defaults): the setting five of the eight
    /// folds selected and the best over all sequences. A wider band than
    /// the paper's (corrections reach the 64-beam rows around the four
    /// beams), 0.1 m voxels, a depth-dependent gate, and soft landmarks
    /// near the car, where stereo is the better measurement. Other
    /// sweeps, when a frame has them, and the elevation bound were chosen
    /// the same way (docs/accuracy.md#multi-sweep).
    fn default() -> Self {
        GdcOptions {
            mode: Mode::Diffuse,
            k: 10,
            knn: KnnSearch::ImageWindow,
            band: Some([-2.0, 8.0]),
            region: Region::default(),
            voxel: Some(0.1),
            gate: 0.5,
            gate_relative: 0.0,
            gate_quadratic: 0.003,
            lambda: 1e-4,
            domain: Domain::Inverse,
            lidar_noise: Some(0.05),
            disparity_noise: 0.5,
            paper_tolerance: 5e-4,
            tolerance: 1e-2,
            max_iterations: 2000,
            weight_epsilon: 1e-12,
            confidence: None,
            visibility: None,
            self_calibrate: false,
            sweeps: Some(SweepSettings::default()),
            extrapolation: None,
            column_carry: Some(ColumnCarry::default()),
        }
    }
}

/// Bounds of the work settings (`validate`), so that no setting asks
/// for unbounded work: tolerances below f64's reach of a residual norm
/// only burn iterations, and every iteration is counted.
pub(crate) const MIN_TOLERANCE: f64 = 1e-12;
pub(crate) const MAX_ITERATIONS: usize = 100_000;
/// Voxels smaller than a pixel's footprint at 1 m keep every point, as
/// `voxel: null` does, at more cost.
pub(crate) const MIN_VOXEL: f64 = 0.01;
/// The largest depth or lateral extent of the region (m).
pub(crate) const MAX_DEPTH: f64 = 1000.0;

impl GdcOptions {
    /// How many frames on each side a frame's other sweeps come from (0
    /// without sweeps).
    pub fn sweep_window(&self) -> usize {
        self.sweeps.map_or(0, |s| s.window)
    }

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
            // The published code knows one sweep and no elevation bound.
            sweeps: None,
            extrapolation: None,
            column_carry: None,
            ..Self::default()
        }
    }

    /// These settings with the fields of `over` (a JSON object of
    /// `GdcOptions` fields) replacing theirs, validated. The error says
    /// what is wrong without a field prefix; callers name the source.
    pub fn overridden(
        &self,
        over: serde_json::Map<String, serde_json::Value>,
    ) -> std::result::Result<GdcOptions, String> {
        let mut v = serde_json::to_value(self).map_err(|e| e.to_string())?;
        if let serde_json::Value::Object(b) = &mut v {
            b.extend(over);
        }
        let opts: GdcOptions = serde_json::from_value(v).map_err(|e| e.to_string())?;
        opts.validate().map_err(|e| e.to_string())?;
        Ok(opts)
    }

    /// Checks every field; errors name it as `gdc.<name>`.
    pub fn validate(&self) -> Result<()> {
        self.validate_at("gdc")
    }

    /// Checks every field; errors name it as `<at>.<name>`, `at` being
    /// where the caller wrote these settings (`options.gdc_options` in a
    /// REST body, `options.gdc_json` over gRPC).
    pub fn validate_at(&self, at: &str) -> Result<()> {
        let bad = |f: &str, r: String| Err(Error::invalid(format!("{at}.{f}"), r));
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
        if self.region.z[0] < 0.0 || self.region.z[1] > MAX_DEPTH {
            return bad("region.z", format!("depths must be in [0, {MAX_DEPTH}] m"));
        }
        for (name, [lo, hi]) in [("region.x", self.region.x), ("region.y", self.region.y)] {
            if lo < -MAX_DEPTH || hi > MAX_DEPTH {
                return bad(name, format!("must be within +-{MAX_DEPTH} m"));
            }
        }
        if let Some(v) = self.voxel {
            if !(v.is_finite() && (MIN_VOXEL..=10.0).contains(&v)) {
                return bad(
                    "voxel",
                    format!("{v} not in [{MIN_VOXEL}, 10] m (or null for off)"),
                );
            }
        }
        for (name, v) in [
            ("gate", self.gate),
            ("gate_relative", self.gate_relative),
            ("gate_quadratic", self.gate_quadratic),
            ("lambda", self.lambda),
        ] {
            if !(v.is_finite() && (0.0..=1e3).contains(&v)) {
                return bad(name, format!("{v} not in [0, 1000]"));
            }
        }
        if let Some(v) = self.lidar_noise {
            if !(v.is_finite() && (1e-4..=10.0).contains(&v)) {
                return bad(
                    "lidar_noise",
                    format!("{v} not in [1e-4, 10] m (or null for off)"),
                );
            }
        }
        if !(self.disparity_noise.is_finite() && (1e-3..=100.0).contains(&self.disparity_noise)) {
            return bad(
                "disparity_noise",
                format!("{} not in [1e-3, 100] px", self.disparity_noise),
            );
        }
        for (name, v, lo) in [
            ("paper_tolerance", self.paper_tolerance, MIN_TOLERANCE),
            ("tolerance", self.tolerance, MIN_TOLERANCE),
            ("weight_epsilon", self.weight_epsilon, 1e-15),
        ] {
            if !(v.is_finite() && v >= lo && v < 1.0) {
                return bad(name, format!("{v} not in [{lo:e}, 1)"));
            }
        }
        if let Some(c) = &self.confidence {
            if let Err(e) = c.check() {
                return bad("confidence", e);
            }
        }
        if let Some(v) = &self.visibility {
            if let Err(e) = v.check() {
                return bad("visibility", e);
            }
        }
        if let Some(v) = &self.sweeps {
            if let Err(e) = v.check() {
                return bad("sweeps", e);
            }
        }
        if let Some(v) = &self.extrapolation {
            if let Err(e) = v.check() {
                return bad("extrapolation", e);
            }
        }
        if let Some(v) = &self.column_carry {
            if let Err(e) = v.check() {
                return bad("column_carry", e);
            }
        }
        if self.max_iterations == 0 || self.max_iterations > MAX_ITERATIONS {
            return bad(
                "max_iterations",
                format!("{} not in 1..={MAX_ITERATIONS}", self.max_iterations),
            );
        }
        Ok(())
    }
}
