//! GDC, graph-based depth correction (Pseudo-LiDAR++, section 4 and
//! appendix B): a few exact LiDAR depths de-bias a dense stereo depth map.
//!
//! # Common steps
//! 1. Back-project the depth map; keep points in the region (rectified
//!    camera frame: `1 < z < 80`, `-40 <= x < 40`, `-1 <= y < 2.5` m) and,
//!    by default, the elevation band `asin(y/|p|)` in `[-2, 8)` degrees,
//!    wider than the paper's `[-0.1, 3)` where a 4-beam sensor
//!    looks (so corrections reach the rows around the beams; `paper()`
//!    uses the paper's band). Optionally one node per voxel (default
//!    0.1 m; a pixel with LiDAR depth is preferred as the voxel's
//!    representative, and every pixel of the voxel receives its
//!    correction).
//! 2. Landmarks: nodes with a LiDAR depth `G` where `|Z - G| < gate +
//!    gate_relative * G + gate_quadratic * G^2` (default 0.5 m + 0.003 G^2:
//!    stereo error grows with depth squared; the published code: 2 m
//!    absolute).
//! 3. Directed k-NN graph (k = 10) on the stereo points; connected
//!    components with edges taken as undirected. Components without a
//!    landmark are left unchanged in both modes.
//!
//! # `paper` mode (eq. 10 and 11 as written)
//! Step 1: per node, `min ||w||^2` s.t. `sum_j w_j = 1`, `sum_j w_j Z_j = Z_i`
//! (see [`weights`]). Step 2: with `A = I - W`, landmarks fixed to `G`,
//! `min ||A Z'||^2` over the other nodes, i.e. the normal equations
//! `A_U^T A_U Z'_U = -A_U^T A_L G`, by CG from the stereo depth, stopped at
//! `||r|| <= paper_tolerance ||b||` (published: 5e-4). This early stop is
//! part of the method: `A` annihilates every affine function `a Z + b` of
//! the stereo depth on a component, so the converged minimiser fits one
//! scale and shift to the landmarks and extrapolates it to the far field.
//!
//! # `diffuse` mode (default)
//! Corrections, not depths, are propagated, as in label propagation (which
//! the paper cites as its inspiration). With `c_L` the landmark corrections
//! (`1/G - 1/Z` in the default inverse-depth domain, or `G - Z`), solve
//!
//! `min_c  sum_{(i,j) in E} (c_i - c_j)^2 + lambda sum_i d_i c_i^2`,  `c_L` fixed,
//!
//! over the undirected k-NN edge multiset `E` with node degrees `d_i`:
//! `(L_UU + lambda D_UU) c_U = -L_UL c_L`. For `lambda > 0` (and for
//! `lambda = 0` on every component with a landmark) the matrix is
//! symmetric positive definite, so the problem is well-posed and the
//! CG (f64, flexible form, preconditioned by an aggregation multigrid
//! cycle in f32, see [`multigrid`]) converges to the unique minimiser; the
//! result no longer depends on when the solver stops beyond its tolerance
//! (CG starts from zero corrections; the default tolerance 1e-2 trades a
//! little accuracy for speed, 1e-4 gives the converged answer; the measured
//! comparison: docs/measurements.md#gdc-tolerance).
//! The decay term makes a
//! correction fade with graph distance from the landmarks instead of being
//! extrapolated, and the maximum principle bounds every correction by the
//! landmark corrections. The corrected depth is `1 / (1/Z + c)` (or `Z + c`).
//!
//! **Soft landmarks** (default; `lidar_noise: null` fixes all): near the
//! camera the stereo is the better measurement, so a landmark there should
//! move the depth only where several agree. With both errors as errors of
//! inverse depth, the stereo's is `sigma_d / fb` (a disparity noise
//! `sigma_d`), the LiDAR's `sigma_r / G^2` (a range noise `sigma_r`). As the
//! MAP estimate of Gaussian errors, a landmark then adds
//! `rho d (c - c_hat)^2` to the objective, its weight relative to its
//! degree `d` the variance ratio `rho = (sigma_d G^2 / (fb sigma_r))^2 =
//! (G / g0)^4`, `g0 = sqrt(fb sigma_r / sigma_d)` (about 6 m on KITTI with
//! the defaults 0.5 px and 0.05 m): at `g0` a landmark counts as much as its
//! neighbours, at `g0 / 2` a sixteenth. A landmark with `rho >= 10` is
//! fixed as before. The system stays symmetric positive definite; CG's
//! stopping residual is taken relative to the right-hand side a landmark
//! exerting at most its degree would give, so strong soft rows do not end
//! CG before the corrections spread.
//!
//! In both modes landmark pixels get exactly `G`, pixels outside the kept
//! set keep their stereo depth, and the output is bit-identical for any
//! thread count (exact k-NN with index tie-breaks, reductions in a fixed
//! order).

mod buckets;
pub(crate) mod confidence;
pub(crate) mod csr;
pub(crate) mod dense;
pub mod graph;
pub mod kdtree;
pub(crate) mod multigrid;
pub(crate) mod options;
pub(crate) mod problem;
pub mod select;
pub(crate) mod sell;
pub(crate) mod solve;
mod stages;
pub(crate) mod standby;
#[cfg(test)]
mod test_rng;
pub(crate) mod visibility;
pub(crate) mod weights;

use serde::Serialize;

pub use confidence::Confidence;
pub use options::{Domain, GdcOptions, KnnSearch, Mode, Region};
pub use solve::StopReason;
pub use stages::landmark_weight;
pub use visibility::Visibility;

use crate::camera::Calibration;
use crate::depth::DepthMap;
use crate::error::Result;

/// What GDC did, for logs, responses and tuning.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Diagnostics {
    pub mode: String,
    /// Pixels in the region (and band).
    pub kept_pixels: usize,
    /// Nodes of the graph (voxel representatives when sub-sampling).
    pub points: usize,
    pub landmarks_used: usize,
    pub landmarks_gated_out: usize,
    /// LiDAR pixels dropped as occluded from the camera (`visibility`);
    /// not serialised when 0, as it always is without the setting.
    #[serde(skip_serializing_if = "is_zero")]
    pub landmarks_occluded: usize,
    /// LiDAR pixels outside the kept set, not used.
    pub lidar_outside: usize,
    /// Landmark pixels from the frame's other sweeps (set by
    /// `correction::correct_frame`; not serialised when 0).
    #[serde(skip_serializing_if = "is_zero")]
    pub sweep_landmarks: usize,
    /// Pixels whose correction the elevation bound faded (set by
    /// `correction::correct_frame`; not serialised when 0).
    #[serde(skip_serializing_if = "is_zero")]
    pub damped_pixels: usize,
    /// Pixels that took a correction carried up their column (set by
    /// `correction::correct_frame`; not serialised when 0).
    #[serde(skip_serializing_if = "is_zero")]
    pub carried_pixels: usize,
    pub components: usize,
    /// Nodes in components without a landmark (left unchanged).
    pub points_without_landmark: usize,
    pub iterations: usize,
    /// `||b - A x|| / ||b||` of the final solution, recomputed.
    pub true_relative_residual: f64,
    /// CG reached its tolerance (`stop` is `Converged`).
    pub converged: bool,
    /// Why CG stopped. Not serialised: the wire and file formats carry
    /// `converged`, and a stopped solve is an error, not a result.
    #[serde(skip)]
    pub stop: StopReason,
    /// Pixels whose corrected depth was not a positive finite number and
    /// that kept their stereo depth.
    pub rejected_outputs: usize,
    pub ms_select: f64,
    pub ms_graph: f64,
    pub ms_weights: f64,
    pub ms_solve: f64,
    pub ms_total: f64,
}

/// For `skip_serializing_if`: counts that are 0 unless a setting is on.
pub(crate) fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// GDC's output: the corrected map and what happened.
#[derive(Clone, Debug)]
pub struct Correction {
    pub depth: DepthMap,
    pub diagnostics: Diagnostics,
}

/// Corrects `stereo` with the sparse LiDAR depth map `landmarks` (same size,
/// 0 = no LiDAR), on the current rayon pool: the caller chooses the threads
/// (`pool.install`), and the result does not depend on how many.
pub fn correct(
    stereo: &DepthMap,
    calib: &Calibration,
    landmarks: &DepthMap,
    opts: &GdcOptions,
) -> Result<Correction> {
    correct_until(stereo, calib, landmarks, opts, &|| false)
}

/// [`correct`] that gives up, with `DeadlineExceeded`, when `stop()` turns
/// true: it is polled between stages and once every CG iteration, so a
/// request whose deadline passed or whose caller went away frees its
/// worker within one iteration.
pub fn correct_until(
    stereo: &DepthMap,
    calib: &Calibration,
    landmarks: &DepthMap,
    opts: &GdcOptions,
    stop: &(dyn Fn() -> bool + Sync),
) -> Result<Correction> {
    let input = Input {
        stereo,
        calib,
        landmarks,
        disparity_std: None,
    };
    correct_input(input, opts, stop)
}

/// What one correction works on: the frame's maps after the frame-level
/// steps of `correction::correct_frame` (the rig's recalibration, the
/// other sweeps' landmarks), under the names of `correction::FrameMaps`.
#[derive(Clone, Copy, Debug)]
pub struct Input<'a> {
    /// The stereo depth (m, 0 = none).
    pub stereo: &'a DepthMap,
    pub calib: &'a Calibration,
    /// The landmark depth, the stereo map's size (0 = no LiDAR).
    pub landmarks: &'a DepthMap,
    /// The network's per-pixel disparity spread (px), the stereo map's
    /// size, when the model gives one; used with `GdcOptions::confidence`.
    pub disparity_std: Option<&'a DepthMap>,
}

impl Input<'_> {
    /// An error naming the map that is not the stereo map's size.
    pub fn check_sizes(&self) -> Result<()> {
        self.landmarks
            .expect_size_of(self.stereo, "lidar", "sparse LiDAR depth")?;
        if let Some(m) = self.disparity_std {
            m.expect_size_of(self.stereo, "disparity_std", "disparity spread map")?;
        }
        Ok(())
    }
}

/// [`correct_until`] on an [`Input`] (with a confidence map, when given).
pub fn correct_input(
    input: Input<'_>,
    opts: &GdcOptions,
    stop: &(dyn Fn() -> bool + Sync),
) -> Result<Correction> {
    opts.validate()?;
    input.check_sizes()?;
    standby::with_standby_helper(|| stages::run(input, opts, stop))
}

#[cfg(test)]
mod tests;
