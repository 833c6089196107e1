//! GDC's correction as named stages, run in order on the caller's rayon
//! pool. Before them, with the setting, occluded landmarks are dropped
//! ([`super::visibility`]); with a spread map and the setting, each node's
//! disparity noise comes from [`super::confidence`] before the solve.
//!
//! 1. **select** ([`super::select`]): the kept pixels, the graph's nodes
//!    (voxel representatives) and the landmarks among them;
//! 2. **graph** ([`graph`]): the k-NN graph, the diffusion's image edges,
//!    connected components and in-edges;
//! 3. **solve**, [`paper`] or [`diffuse`]: a correction per node, in the
//!    mode's domain;
//! 4. **apply** ([`apply`]): the corrections written to the pixels.
//!
//! Each stage returns what the next needs and its part of the
//! [`Diagnostics`]; `stop()` is checked between stages (and by CG every
//! iteration).

mod apply;
mod diffuse;
mod graph;
mod paper;

use std::time::Instant;

use super::select::{self, Nodes};
use super::solve::{CgOutcome, StopReason};
use super::{Correction, Diagnostics, GdcOptions, Input, Mode};
use crate::camera::Calibration;
use crate::depth::DepthMap;
use crate::error::{Error, Result};

pub use diffuse::landmark_weight;

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

fn stopped(stage: &str) -> Error {
    Error::DeadlineExceeded(format!(
        "GDC stopped {stage}: the deadline passed or the caller went away"
    ))
}

/// The select stage's part of the diagnostics.
struct Selected {
    kept_pixels: usize,
    points: usize,
    landmarks_used: usize,
    landmarks_gated_out: usize,
    lidar_outside: usize,
    ms: f64,
}

fn select_stage(
    depth: &DepthMap,
    lidar: &DepthMap,
    calib: &Calibration,
    opts: &GdcOptions,
) -> (Nodes, Selected) {
    let t = Instant::now();
    let nodes = select::select_nodes(depth, lidar, calib, opts);
    let part = Selected {
        kept_pixels: nodes.members.len(),
        points: nodes.len(),
        landmarks_used: nodes.landmark_count(),
        landmarks_gated_out: nodes.gated_out,
        lidar_outside: nodes.lidar_outside,
        ms: ms(t),
    };
    (nodes, part)
}

/// What a solve stage works on: the nodes and their graph, the settings,
/// and the stop CG polls.
struct SolveInput<'a> {
    nodes: &'a Nodes,
    graph: &'a graph::FrameGraph,
    opts: &'a GdcOptions,
    stop: &'a (dyn Fn() -> bool + Sync),
}

/// A solve stage's output: a correction per node, in `domain`, and its
/// part of the diagnostics.
struct Solved {
    correction: Vec<f64>,
    domain: super::Domain,
    iterations: usize,
    true_relative_residual: f64,
    stop: StopReason,
    ms_weights: f64,
    ms_solve: f64,
}

impl Solved {
    fn of(
        correction: Vec<f64>,
        domain: super::Domain,
        cg: &CgOutcome,
        ms_weights: f64,
        t_solve: Instant,
    ) -> Solved {
        Solved {
            correction,
            domain,
            iterations: cg.iterations,
            true_relative_residual: cg.true_relative_residual,
            stop: cg.stop,
            ms_weights,
            ms_solve: ms(t_solve),
        }
    }
}

/// Runs the stages (select, graph, solve, apply) on a validated input.
pub(super) fn run(
    input: Input<'_>,
    opts: &GdcOptions,
    stop: &(dyn Fn() -> bool + Sync),
) -> Result<Correction> {
    let Input {
        stereo: depth,
        calib,
        landmarks: lidar,
        disparity_std,
    } = input;
    // Occluded landmarks go before anything sees them: they are neither
    // graph landmarks nor pinned by the apply stage.
    let visible = opts.visibility.map(|v| v.visible(lidar));
    let lidar = visible.as_ref().map_or(lidar, |(m, _)| m);
    let t_total = Instant::now();
    let (nodes, selected) = select_stage(depth, lidar, calib, opts);
    if stop() {
        return Err(stopped("after node selection"));
    }
    let (graph, graphed) = graph::build(depth.width, &nodes, opts);
    if stop() {
        return Err(stopped("after the graph"));
    }
    let problem = SolveInput {
        nodes: &nodes,
        graph: &graph,
        opts,
        stop,
    };
    // Per node, with a confidence map and the setting: its disparity
    // noise (px), from its representative pixel.
    let sigma: Option<Vec<f64>> = match (opts.confidence, disparity_std) {
        (Some(c), Some(std)) => Some(
            nodes
                .pixel
                .iter()
                .map(|&p| c.sigma(opts.disparity_noise, std.data[p as usize]))
                .collect(),
        ),
        _ => None,
    };
    let solved = match opts.mode {
        Mode::Paper => paper::solve(&problem),
        Mode::Diffuse => diffuse::solve(&problem, calib.fb(), sigma.as_deref()),
    };
    if solved.stop == StopReason::Stopped || stop() {
        return Err(stopped("in the solve"));
    }
    if solved.stop == StopReason::Breakdown {
        tracing::debug!(
            iterations = solved.iterations,
            "GDC: CG broke down; the corrections so far are used"
        );
    }
    let (corrected, rejected_outputs) = apply::apply(
        depth,
        lidar,
        &nodes,
        &solved.correction,
        solved.domain,
        opts,
    );
    let diagnostics = Diagnostics {
        mode: format!("{:?}", opts.mode).to_lowercase(),
        kept_pixels: selected.kept_pixels,
        points: selected.points,
        landmarks_used: selected.landmarks_used,
        landmarks_gated_out: selected.landmarks_gated_out,
        landmarks_occluded: visible.as_ref().map_or(0, |(_, n)| *n),
        lidar_outside: selected.lidar_outside,
        sweep_landmarks: 0,
        damped_pixels: 0,
        carried_pixels: 0,
        components: graphed.components,
        points_without_landmark: graphed.points_without_landmark,
        iterations: solved.iterations,
        true_relative_residual: solved.true_relative_residual,
        converged: solved.stop == StopReason::Converged,
        stop: solved.stop,
        rejected_outputs,
        ms_select: selected.ms,
        ms_graph: graphed.ms,
        ms_weights: solved.ms_weights,
        ms_solve: solved.ms_solve,
        ms_total: ms(t_total),
    };
    Ok(Correction {
        depth: corrected,
        diagnostics,
    })
}
