//! The solve stage of `diffuse` mode: landmark corrections propagated
//! along the graph with a decay, soft landmarks weighted by the ratio of
//! the stereo's variance to the LiDAR's (see the module documentation of
//! [`crate::gdc`]); CG preconditioned by an aggregation multigrid.

use std::time::Instant;

use super::{SolveInput, Solved};
use crate::gdc::problem::{DiffusionSystem, FreeSet};
use crate::gdc::solve::{self, CgSettings};
use crate::gdc::{multigrid, sell, standby, Domain};

/// A soft landmark whose weight reaches this is fixed instead: its data
/// term would dominate its row tenfold (its correction within 10% of a
/// fixed one's), and strong diagonal rows slow the multigrid-
/// preconditioned CG by several iterations for no gain in sample
/// (docs/measurements.md#gdc-speed).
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

/// Per node: the correction in `opts.domain`; `fb` is the rig's focal
/// length times baseline (px m); `sigma`, with a confidence map, each
/// node's disparity noise (px; else `opts.disparity_noise` for all).
pub(super) fn solve(p: &SolveInput<'_>, fb: f64, sigma: Option<&[f64]>) -> Solved {
    let (nodes, graph, opts, stop) = (p.nodes, p.graph, p.opts, p.stop);
    let n = nodes.len();
    let sigma_of = |i: usize| sigma.map_or(opts.disparity_noise, |s| s[i]);
    // Soft landmarks (with a LiDAR noise): a data weight per landmark
    // node, relative to its coupling to the graph; a landmark whose weight
    // reaches `HARD_LANDMARK` is fixed, as all are otherwise.
    let soft: Vec<Option<f64>> = (0..n)
        .map(|i| match (opts.lidar_noise, nodes.landmark[i]) {
            (Some(sigma_r), Some(g)) => {
                let rho = landmark_weight(g, sigma_r, sigma_of(i), fb);
                (rho < HARD_LANDMARK).then_some(rho)
            }
            _ => None,
        })
        .collect();
    let is_free: Vec<bool> = (0..n)
        .map(|i| (nodes.landmark[i].is_none() || soft[i].is_some()) && graph.reaches_landmark(i))
        .collect();
    let free = FreeSet::new(&is_free);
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
    // A node keeps its stereo value as strongly as the stereo is precise:
    // the decay scales with the inverse variance of its disparity noise.
    let decay = |m: usize| match sigma {
        Some(s) => opts.lambda * (opts.disparity_noise / s[m]).powi(2),
        None => opts.lambda,
    };
    let mut sys =
        DiffusionSystem::with_decay(&graph.knn, &graph.incoming, &graph.extra, &free, &decay);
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
    let settings = CgSettings {
        tolerance,
        max_iterations: opts.max_iterations,
    };
    // Free nodes start from zero corrections: starting from each
    // node's nearest landmark correction (a breadth-first search)
    // took more iterations to the same relative residual and its
    // table was no closer to the converged one (docs/measurements.md#gdc-speed).
    // The correction's own helper leaves after 2 ms without work
    // (a long sequential stage on a large cloud): CG asks again.
    let out = standby::with_standby_helper(|| {
        solve::conjugate_gradient(&product, &b, x0, Some(&mg), &settings, stop)
    });
    let mut c = vec![0.0; n];
    free.scatter(&out.x, &fixed, &mut c);
    Solved::of(c, opts.domain, &out, 0.0, t)
}
