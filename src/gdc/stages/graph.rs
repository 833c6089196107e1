//! The graph stage: the directed k-NN graph on the nodes (exact, or within
//! an image window), the diffusion's image-adjacency edges, connected
//! components (edges taken as undirected) and every node's in-edges.

use std::time::Instant;

use super::ms;
use crate::gdc::graph::{self, Incoming, KnnGraph};
use crate::gdc::select::Nodes;
use crate::gdc::{GdcOptions, KnnSearch, Mode};

/// Image-adjacent nodes are joined when their distance is under this
/// fraction of their depth: ground rows are 4% of the depth apart at 50 m,
/// a car in front of the road behind it 20% or more.
const IMAGE_EDGE_RELATIVE: f32 = 0.1;

/// The graph of one frame's nodes.
pub(super) struct FrameGraph {
    pub(super) knn: KnnGraph,
    /// Undirected image-adjacency edges (diffuse mode; empty in paper mode).
    pub(super) extra: Vec<(u32, u32)>,
    pub(super) incoming: Incoming,
    /// Per node: its component's representative.
    labels: Vec<u32>,
    /// Per representative: whether its component holds a landmark.
    has_landmark: Vec<bool>,
}

impl FrameGraph {
    /// Whether node `i`'s component holds a landmark (a component without
    /// one is left unchanged).
    pub(super) fn reaches_landmark(&self, i: usize) -> bool {
        self.has_landmark[self.labels[i] as usize]
    }
}

/// The graph stage's part of the diagnostics.
pub(super) struct Graphed {
    pub(super) components: usize,
    pub(super) points_without_landmark: usize,
    pub(super) ms: f64,
}

/// Builds the graph of `nodes`, whose pixels lie in an image `width` wide.
pub(super) fn build(width: usize, nodes: &Nodes, opts: &GdcOptions) -> (FrameGraph, Graphed) {
    let t = Instant::now();
    let n = nodes.len();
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
        (lo as usize / width, hi as usize / width + 1)
    };
    let offset = first_row * width;
    let mut node_of_pixel = vec![u32::MAX; (end_row - first_row) * width];
    for &(pixel, node) in &nodes.members {
        node_of_pixel[pixel as usize - offset] = node;
    }
    let pixel_in_span: Vec<u32> = match (opts.knn, opts.voxel) {
        (KnnSearch::ImageWindow, None) => nodes.pixel.iter().map(|&p| p - offset as u32).collect(),
        _ => Vec::new(),
    };
    // Independent stages run side by side: several are sequential inside,
    // and each is deterministic, so joining them changes no result.
    let (knn, extra) = rayon::join(
        || match (opts.knn, opts.voxel) {
            (KnnSearch::ImageWindow, None) => graph::image_window_graph(
                &node_of_pixel,
                width,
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
                graph::image_edges(&node_of_pixel, width, &nodes.xyz, IMAGE_EDGE_RELATIVE)
            }
        },
    );
    let (labels, incoming) = rayon::join(
        || graph::components(&knn, &extra, n),
        || graph::incoming(&knn, n),
    );
    let ms_graph = ms(t);
    let mut has_landmark = vec![false; n];
    for i in 0..n {
        if nodes.landmark[i].is_some() {
            has_landmark[labels[i] as usize] = true;
        }
    }
    let components = (0..n).filter(|&i| labels[i] as usize == i).count();
    let points_without_landmark = (0..n)
        .filter(|&i| !has_landmark[labels[i] as usize])
        .count();
    let graph = FrameGraph {
        knn,
        extra,
        incoming,
        labels,
        has_landmark,
    };
    let part = Graphed {
        components,
        points_without_landmark,
        ms: ms_graph,
    };
    (graph, part)
}
