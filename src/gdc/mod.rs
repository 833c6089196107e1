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
//! little accuracy for speed, 1e-4 gives the converged answer; the README
//! has the measured comparison).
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

pub mod csr;
pub mod cv;
pub mod dense;
pub mod eval;
pub mod graph;
pub mod kdtree;
pub mod multigrid;
pub mod options;
pub mod problem;
pub mod select;
pub mod sell;
pub mod solve;
#[cfg(test)]
mod test_rng;
pub mod weights;

use std::time::Instant;

use serde::Serialize;

pub use options::{Domain, GdcOptions, KnnSearch, Mode, Region};

use crate::camera::Calibration;
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use problem::{DiffusionSystem, FreeSet, PaperSystem};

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
    /// LiDAR pixels outside the kept set, not used.
    pub lidar_outside: usize,
    pub components: usize,
    /// Nodes in components without a landmark (left unchanged).
    pub points_without_landmark: usize,
    pub iterations: usize,
    /// `||b - A x|| / ||b||` of the final solution, recomputed.
    pub true_relative_residual: f64,
    pub converged: bool,
    /// Pixels whose corrected depth was not a positive finite number and
    /// that kept their stereo depth.
    pub rejected_outputs: usize,
    pub ms_select: f64,
    pub ms_graph: f64,
    pub ms_weights: f64,
    pub ms_solve: f64,
    pub ms_total: f64,
}

/// The corrected map and what happened.
#[derive(Clone, Debug)]
pub struct Corrected {
    pub depth: DepthMap,
    pub diagnostics: Diagnostics,
}

/// Corrects `depth` with the sparse LiDAR depth map `lidar` (same size,
/// 0 = no LiDAR), on the current rayon pool: the caller chooses the threads
/// (`pool.install`), and the result does not depend on how many.
pub fn correct(
    depth: &DepthMap,
    calib: &Calibration,
    lidar: &DepthMap,
    opts: &GdcOptions,
) -> Result<Corrected> {
    correct_until(depth, calib, lidar, opts, &|| false)
}

/// [`correct`] that gives up, with `DeadlineExceeded`, when `stop()` turns
/// true: it is polled between stages and once every CG iteration, so a
/// request whose deadline passed or whose caller went away frees its
/// worker within one iteration.
pub fn correct_until(
    depth: &DepthMap,
    calib: &Calibration,
    lidar: &DepthMap,
    opts: &GdcOptions,
    stop: &(dyn Fn() -> bool + Sync),
) -> Result<Corrected> {
    opts.validate()?;
    if (depth.width, depth.height) != (lidar.width, lidar.height) {
        return Err(Error::invalid(
            "lidar",
            format!(
                "sparse LiDAR depth is {}x{} but the depth map is {}x{}",
                lidar.width, lidar.height, depth.width, depth.height
            ),
        ));
    }
    solve::with_standby_helper(|| correct_in_pool(depth, calib, lidar, opts, stop))
}

fn stopped(stage: &str) -> Error {
    Error::DeadlineExceeded(format!(
        "GDC stopped {stage}: the deadline passed or the caller went away"
    ))
}

/// Image-adjacent nodes are joined when their distance is under this
/// fraction of their depth: ground rows are 4% of the depth apart at 50 m,
/// a car in front of the road behind it 20% or more.
const IMAGE_EDGE_RELATIVE: f32 = 0.1;

/// A soft landmark whose weight reaches this is fixed instead: its data
/// term would dominate its row tenfold (its correction within 10% of a
/// fixed one's), and strong diagonal rows slow the multigrid-
/// preconditioned CG by several iterations for no gain in sample
/// (docs/measurements.md).
const HARD_LANDMARK: f64 = 10.0;

/// The data weight of a landmark at LiDAR depth `g`, relative to its
/// node's coupling to the graph: the ratio of the stereo's variance to the
/// LiDAR's, both as errors of inverse depth (the ratio is the same in
/// depth): stereo `sigma_d / fb`, the LiDAR `sigma_r / g^2`. So
/// `(sigma_d g^2 / (fb sigma_r))^2 = (g / g0)^4` with
/// `g0 = sqrt(fb sigma_r / sigma_d)`, the depth where both are equally
/// precise: nearer, the stereo is the better measurement and a landmark
/// moves the depth only where many agree.
pub fn landmark_weight(g: f64, sigma_r: f64, sigma_d: f64, fb: f64) -> f64 {
    let r = sigma_d * g * g / (fb * sigma_r);
    r * r
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

fn correct_in_pool(
    depth: &DepthMap,
    calib: &Calibration,
    lidar: &DepthMap,
    opts: &GdcOptions,
    stop: &(dyn Fn() -> bool + Sync),
) -> Result<Corrected> {
    let t_total = Instant::now();
    let mut diag = Diagnostics {
        mode: format!("{:?}", opts.mode).to_lowercase(),
        converged: true,
        ..Default::default()
    };

    let t = Instant::now();
    let nodes = select::select_nodes(depth, lidar, calib, opts);
    let n = nodes.len();
    diag.ms_select = ms(t);
    if stop() {
        return Err(stopped("after node selection"));
    }
    diag.kept_pixels = nodes.members.len();
    diag.points = n;
    diag.landmarks_used = nodes.landmark_count();
    diag.landmarks_gated_out = nodes.gated_out;
    diag.lidar_outside = nodes.lidar_outside;

    let t = Instant::now();
    // Node of each pixel over the rows the kept pixels span only: in the
    // band that is a small part of the image, and a whole-image map would
    // be filled for nothing.
    let (lo, hi) = nodes
        .members
        .iter()
        .fold((u32::MAX, 0), |(lo, hi), m| (lo.min(m.0), hi.max(m.0)));
    let (first_row, end_row) = if lo == u32::MAX {
        (0, 0)
    } else {
        (lo as usize / depth.width, hi as usize / depth.width + 1)
    };
    let offset = first_row * depth.width;
    let mut node_of_pixel = vec![u32::MAX; (end_row - first_row) * depth.width];
    for &(pixel, node) in &nodes.members {
        node_of_pixel[pixel as usize - offset] = node;
    }
    let pixel_in_span: Vec<u32> = match (opts.knn, opts.voxel) {
        (KnnSearch::ImageWindow, None) => nodes.pixel.iter().map(|&p| p - offset as u32).collect(),
        _ => Vec::new(),
    };
    // Independent stages run side by side: several are sequential inside,
    // and each is deterministic, so joining them changes no result.
    let (graph, extra) = rayon::join(
        || match (opts.knn, opts.voxel) {
            (KnnSearch::ImageWindow, None) => graph::image_window_graph(
                &node_of_pixel,
                depth.width,
                &pixel_in_span,
                &nodes.xyz,
                opts.k,
                3,
                7,
            ),
            _ => graph::knn_graph(&nodes.xyz, opts.k),
        },
        // Diffuse mode adds image-adjacency edges along surfaces (see
        // `graph::image_edges`); the paper's graph is the k-NN graph alone.
        || match opts.mode {
            Mode::Paper => Vec::new(),
            Mode::Diffuse => {
                graph::image_edges(&node_of_pixel, depth.width, &nodes.xyz, IMAGE_EDGE_RELATIVE)
            }
        },
    );
    let (labels, incoming) = rayon::join(
        || graph::components(&graph, &extra, n),
        || graph::incoming(&graph, n),
    );
    diag.ms_graph = ms(t);
    if stop() {
        return Err(stopped("after the graph"));
    }
    let mut has_landmark = vec![false; n];
    for i in 0..n {
        if nodes.landmark[i].is_some() {
            has_landmark[labels[i] as usize] = true;
        }
    }
    diag.components = (0..n).filter(|&i| labels[i] as usize == i).count();
    diag.points_without_landmark = (0..n)
        .filter(|&i| !has_landmark[labels[i] as usize])
        .count();
    // Soft landmarks (diffuse mode with a LiDAR noise): a data weight per
    // landmark node, relative to its coupling to the graph; a landmark
    // whose weight reaches `HARD_LANDMARK` is fixed, as all are otherwise.
    let soft: Vec<Option<f64>> = (0..n)
        .map(|i| match (opts.mode, opts.lidar_noise, nodes.landmark[i]) {
            (Mode::Diffuse, Some(sigma_r), Some(g)) => {
                let rho = landmark_weight(g, sigma_r, opts.disparity_noise, calib.fb());
                (rho < HARD_LANDMARK).then_some(rho)
            }
            _ => None,
        })
        .collect();
    let is_free: Vec<bool> = (0..n)
        .map(|i| {
            (nodes.landmark[i].is_none() || soft[i].is_some()) && has_landmark[labels[i] as usize]
        })
        .collect();
    let free = FreeSet::new(&is_free);

    // Per node: the correction in the mode's domain (depth or inverse depth).
    let (correction, domain) = match opts.mode {
        Mode::Paper => {
            let t = Instant::now();
            let w = weights::reconstruction_weights(&graph, &nodes.depth, opts.weight_epsilon);
            diag.ms_weights = ms(t);
            let t = Instant::now();
            let fixed: Vec<f64> = (0..n)
                .map(|i| nodes.landmark[i].unwrap_or(nodes.depth[i]))
                .collect();
            let sys = PaperSystem {
                graph: &graph,
                incoming: &incoming,
                weights: &w,
                free: &free,
            };
            let b = sys.rhs(&fixed);
            let x0: Vec<f64> = free
                .nodes
                .iter()
                .map(|&m| nodes.depth[m as usize])
                .collect();
            let out = solve::conjugate_gradient_until(
                &|x: &[f64], y: &mut [f64]| sys.apply(x, y),
                &b,
                x0,
                None,
                opts.paper_tolerance,
                opts.max_iterations,
                stop,
            );
            diag.ms_solve = ms(t);
            diag.iterations = out.iterations;
            diag.true_relative_residual = out.true_relative_residual;
            diag.converged = out.converged;
            let mut z = fixed;
            for (u, &node) in free.nodes.iter().enumerate() {
                z[node as usize] = out.x[u];
            }
            let c: Vec<f64> = (0..n).map(|i| z[i] - nodes.depth[i]).collect();
            (c, Domain::Depth)
        }
        Mode::Diffuse => {
            let t = Instant::now();
            let fixed: Vec<f64> = (0..n)
                .map(|i| match nodes.landmark[i] {
                    Some(g) => match opts.domain {
                        Domain::Inverse => 1.0 / g - 1.0 / nodes.depth[i],
                        Domain::Depth => g - nodes.depth[i],
                    },
                    None => 0.0,
                })
                .collect();
            let mut sys = DiffusionSystem::new(&graph, &incoming, &extra, &free, opts.lambda);
            let mut b = sys.rhs(&fixed);
            // A soft landmark adds `omega (c - c_hat)^2` to the objective:
            // `omega` on its diagonal and `omega c_hat` on its right-hand
            // side. CG starts soft landmarks at `c_hat`, everything else at
            // zero corrections.
            let mut x0 = vec![0.0; b.len()];
            // The right-hand side a landmark exerting at most its graph
            // coupling would give: CG's stopping residual is taken relative
            // to it, not to `b`, whose strong soft rows would otherwise
            // let CG stop before the corrections reach the free nodes.
            let mut reference = b.clone();
            for (u, &node) in free.nodes.iter().enumerate() {
                if let Some(rho) = soft[node as usize] {
                    let target = fixed[node as usize];
                    let coupling = sys.matrix.diag[u];
                    reference[u] += rho.min(1.0) * coupling * target;
                    sys.add_data_term(&mut b, u, rho * coupling, target);
                    x0[u] = target;
                }
            }
            let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
            let (nb, nr) = (norm(&b), norm(&reference));
            let tolerance = if nb > 0.0 {
                opts.tolerance * (nr / nb).min(1.0)
            } else {
                opts.tolerance
            };
            let (mg, product) = rayon::join(
                || multigrid::Multigrid::new(&sys.matrix),
                || sell::Sell::from_csr(&sys.matrix),
            );
            // Free nodes start from zero corrections: starting from each
            // node's nearest landmark correction (a breadth-first search)
            // took more iterations to the same relative residual and its
            // table was no closer to the converged one (README).
            // The correction's own helper leaves after 2 ms without work
            // (a long sequential stage on a large cloud): CG asks again.
            let out = solve::with_standby_helper(|| {
                solve::conjugate_gradient_until(
                    &product,
                    &b,
                    x0,
                    Some(&mg),
                    tolerance,
                    opts.max_iterations,
                    stop,
                )
            });
            diag.ms_solve = ms(t);
            diag.iterations = out.iterations;
            diag.true_relative_residual = out.true_relative_residual;
            diag.converged = out.converged;
            let mut c = vec![0.0; n];
            free.scatter(&out.x, &fixed, &mut c);
            (c, opts.domain)
        }
    };

    if stop() {
        return Err(stopped("in the solve"));
    }
    let mut result = depth.clone();
    for &(pixel, node) in &nodes.members {
        let p = pixel as usize;
        let z = depth.data[p] as f64;
        let c = correction[node as usize];
        let new = match domain {
            Domain::Depth => z + c,
            Domain::Inverse => 1.0 / (1.0 / z + c),
        };
        let g = lidar.data[p];
        if DepthMap::valid(g) && select::passes_gate(z, g as f64, opts) {
            result.data[p] = g;
        } else if new.is_finite() && new > 0.0 {
            result.data[p] = new as f32;
        } else {
            diag.rejected_outputs += 1;
        }
    }
    diag.ms_total = ms(t_total);
    Ok(Corrected {
        depth: result,
        diagnostics: diag,
    })
}

#[cfg(test)]
mod tests;
