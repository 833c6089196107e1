//! The solve stage of `paper` mode (eq. 10 and 11 as written): per node
//! the minimum-norm weights that reconstruct its depth from its
//! neighbours, then the depths that keep every free node reconstructable
//! with landmarks fixed, by CG from the stereo depth with the published
//! early stop (see the module documentation of [`crate::gdc`]).

use std::time::Instant;

use super::{ms, SolveInput, Solved};
use crate::gdc::problem::{FreeSet, PaperSystem};
use crate::gdc::solve::{self, CgSettings};
use crate::gdc::{weights, Domain};

/// Per node: the new depth minus the stereo depth.
pub(super) fn solve(p: &SolveInput<'_>) -> Solved {
    let (nodes, graph, opts, stop) = (p.nodes, p.graph, p.opts, p.stop);
    let n = nodes.len();
    let is_free: Vec<bool> = (0..n)
        .map(|i| nodes.landmark[i].is_none() && graph.reaches_landmark(i))
        .collect();
    let free = FreeSet::new(&is_free);
    let t = Instant::now();
    let w = weights::reconstruction_weights(&graph.knn, &nodes.depth, opts.weight_epsilon);
    let ms_weights = ms(t);
    let t = Instant::now();
    let fixed: Vec<f64> = (0..n)
        .map(|i| nodes.landmark[i].unwrap_or(nodes.depth[i]))
        .collect();
    let sys = PaperSystem {
        graph: &graph.knn,
        incoming: &graph.incoming,
        weights: &w,
        free: &free,
    };
    let b = sys.rhs(&fixed);
    let x0: Vec<f64> = free
        .nodes
        .iter()
        .map(|&m| nodes.depth[m as usize])
        .collect();
    let settings = CgSettings {
        tolerance: opts.paper_tolerance,
        max_iterations: opts.max_iterations,
    };
    let out = solve::conjugate_gradient(
        &|x: &[f64], y: &mut [f64]| sys.apply(x, y),
        &b,
        x0,
        None,
        &settings,
        stop,
    );
    let mut z = fixed;
    for (u, &node) in free.nodes.iter().enumerate() {
        z[node as usize] = out.x[u];
    }
    let c: Vec<f64> = (0..n).map(|i| z[i] - nodes.depth[i]).collect();
    Solved::of(c, Domain::Depth, &out, ms_weights, t)
}
