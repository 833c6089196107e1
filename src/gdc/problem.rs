//! The step-2 linear systems of both modes, as matrix-free operators over
//! the free (non-landmark) nodes, built from the graph and its transpose.

use rayon::prelude::*;

use super::buckets::bucket_by_key;
use super::csr::{row_blocks, Csr, RowBlock};
use super::graph::{Incoming, KnnGraph};

/// Free nodes and the map back to all nodes.
pub(crate) struct FreeSet {
    /// Node index of each unknown.
    pub nodes: Vec<u32>,
    /// Unknown index of each node, `u32::MAX` when fixed.
    pub index: Vec<u32>,
}

impl FreeSet {
    pub(crate) fn new(is_free: &[bool]) -> Self {
        let mut index = vec![u32::MAX; is_free.len()];
        let mut nodes = Vec::new();
        for (i, &f) in is_free.iter().enumerate() {
            if f {
                index[i] = nodes.len() as u32;
                nodes.push(i as u32);
            }
        }
        FreeSet { nodes, index }
    }

    /// A full-length vector: `fixed` at fixed nodes, `x` at free ones.
    pub(crate) fn scatter(&self, x: &[f64], fixed: &[f64], out: &mut [f64]) {
        out.copy_from_slice(fixed);
        for (u, &node) in self.nodes.iter().enumerate() {
            out[node as usize] = x[u];
        }
    }
}

/// The paper's objective `||A z||^2`, `A = I - W`, restricted to the free
/// nodes: normal matrix `A_U^T A_U` and right-hand side `-A_U^T A_F z_F`.
pub(crate) struct PaperSystem<'a> {
    pub graph: &'a KnnGraph,
    pub incoming: &'a Incoming,
    pub weights: &'a [f64],
    pub free: &'a FreeSet,
}

impl PaperSystem<'_> {
    /// `y = A v` over all nodes.
    fn apply_a(&self, v: &[f64], y: &mut [f64]) {
        let k = self.graph.k;
        y.par_iter_mut()
            .enumerate()
            .with_min_len(2048)
            .for_each(|(i, yi)| {
                let mut s = v[i];
                for slot in 0..k {
                    let j = self.graph.neighbours[i * k + slot];
                    if j != u32::MAX {
                        s -= self.weights[i * k + slot] * v[j as usize];
                    }
                }
                *yi = s;
            });
    }

    /// `(A^T y)_m` for the free nodes m.
    fn apply_at_free(&self, y: &[f64], out: &mut [f64]) {
        out.par_iter_mut()
            .zip(&self.free.nodes)
            .with_min_len(2048)
            .for_each(|(o, &m)| {
                let m = m as usize;
                let mut s = y[m];
                let (a, b) = (
                    self.incoming.offsets[m] as usize,
                    self.incoming.offsets[m + 1] as usize,
                );
                for (&flat, &row) in self.incoming.entries[a..b]
                    .iter()
                    .zip(&self.incoming.sources[a..b])
                {
                    s -= self.weights[flat as usize] * y[row as usize];
                }
                *o = s;
            });
    }

    /// `out = A_U^T A_U x`.
    pub(crate) fn apply(&self, x: &[f64], out: &mut [f64]) {
        let n = self.free.index.len();
        let mut v = vec![0.0; n];
        for (u, &node) in self.free.nodes.iter().enumerate() {
            v[node as usize] = x[u];
        }
        let mut y = vec![0.0; n];
        self.apply_a(&v, &mut y);
        self.apply_at_free(&y, out);
    }

    /// `-A_U^T A_F z_F` for fixed values `fixed` (free entries ignored).
    pub(crate) fn rhs(&self, fixed: &[f64]) -> Vec<f64> {
        let n = self.free.index.len();
        let mut v = fixed.to_vec();
        for &node in &self.free.nodes {
            v[node as usize] = 0.0;
        }
        let mut y = vec![0.0; n];
        self.apply_a(&v, &mut y);
        let mut out = vec![0.0; self.free.nodes.len()];
        self.apply_at_free(&y, &mut out);
        out.iter_mut().for_each(|o| *o = -*o);
        out
    }
}

/// Diffusion with decay: `(L + lambda D)` over the free nodes, where `L`
/// is the Laplacian of the k-NN graph with every directed edge taken in
/// both directions (a mutual pair counts twice) plus the extra edges, and
/// `D` its degree matrix. Stored once, deduplicated, as the compressed
/// matrix the CG products and the multigrid's finest level share.
pub(crate) struct DiffusionSystem {
    pub matrix: Csr,
    /// Per free row: the edges to fixed nodes, as node indices (repeated
    /// for multiple edges).
    fixed_offsets: Vec<u32>,
    fixed_cols: Vec<u32>,
}

impl DiffusionSystem {
    /// `extra` are undirected edges added to the k-NN graph's (see
    /// [`super::graph::image_edges`]); `lambda` is the decay weight, one
    /// for every node or (`decay`) one per node.
    #[cfg(test)]
    pub(crate) fn new(
        graph: &KnnGraph,
        incoming: &Incoming,
        extra: &[(u32, u32)],
        free: &FreeSet,
        lambda: f64,
    ) -> Self {
        Self::with_decay(graph, incoming, extra, free, &|_| lambda)
    }

    /// [`DiffusionSystem::new`] with node `m`'s decay weight `decay(m)`.
    pub(crate) fn with_decay(
        graph: &KnnGraph,
        incoming: &Incoming,
        extra: &[(u32, u32)],
        free: &FreeSet,
        decay: &(dyn Fn(usize) -> f64 + Sync),
    ) -> Self {
        let n = free.index.len();
        // Extra edges per node, compressed.
        let mut extra_adj = vec![0u32; 2 * extra.len()];
        let ends = extra.iter().flat_map(|&(a, b)| [(a, b), (b, a)]);
        let extra_start = bucket_by_key(n, ends, |pos, other| extra_adj[pos] = other);
        let nf = free.nodes.len();
        // One pass over each free node's neighbours (out-edges, in-edges,
        // extra edges: each directed k-NN edge counts in both its end
        // points' rows): free ones become matrix entries (duplicates
        // summed: a mutual k-NN pair is two edges), fixed ones go to the
        // node's right-hand-side list. Written out by hand rather than
        // through a per-entry sink like the test-only `Csr::build`'s,
        // which is slower for this, the hottest build of a frame.
        #[derive(Default)]
        struct Part {
            rows: RowBlock,
            fixed_lens: Vec<u32>,
            fixed_cols: Vec<u32>,
        }
        let parts: Vec<Part> = row_blocks(nf, 1024)
            .into_par_iter()
            .map(|(start, end)| {
                let mut part = Part {
                    rows: RowBlock::with_capacity(end - start, 16 * (end - start)),
                    ..Part::default()
                };
                let Part {
                    rows,
                    fixed_lens,
                    fixed_cols,
                } = &mut part;
                // See `RowBlock::add`.
                let mut position = vec![u32::MAX; nf];
                for u in start..end {
                    let m = free.nodes[u] as usize;
                    let (row_start, fixed_start) = (rows.cols.len(), fixed_cols.len());
                    let out = &graph.neighbours[m * graph.k..(m + 1) * graph.k];
                    let ins = &incoming.sources
                        [incoming.offsets[m] as usize..incoming.offsets[m + 1] as usize];
                    let extras = &extra_adj[extra_start[m] as usize..extra_start[m + 1] as usize];
                    let mut degree = ins.len() + extras.len();
                    let mut on_diagonal = 0u32;
                    let out = out.iter().filter(|&&j| j != u32::MAX);
                    for &j in out.clone().chain(ins).chain(extras) {
                        let c = free.index[j as usize];
                        if c == u32::MAX {
                            fixed_cols.push(j);
                        } else if c as usize == u {
                            on_diagonal += 1;
                        } else {
                            rows.add(&mut position, row_start, c, 1.0);
                        }
                    }
                    degree += out.count();
                    rows.lens.push((rows.cols.len() - row_start) as u32);
                    rows.diag
                        .push(degree as f64 * (1.0 + decay(m)) - f64::from(on_diagonal));
                    fixed_lens.push((fixed_cols.len() - fixed_start) as u32);
                }
                part
            })
            .collect();
        let mut fixed_offsets = Vec::with_capacity(nf + 1);
        fixed_offsets.push(0);
        let mut fixed_cols = Vec::with_capacity(parts.iter().map(|p| p.fixed_cols.len()).sum());
        let mut blocks = Vec::with_capacity(parts.len());
        for p in parts {
            for len in p.fixed_lens {
                let last = *fixed_offsets.last().unwrap_or(&0);
                fixed_offsets.push(last + len);
            }
            fixed_cols.extend(p.fixed_cols);
            blocks.push(p.rows);
        }
        let matrix = Csr::from_blocks(blocks);
        DiffusionSystem {
            matrix,
            fixed_offsets,
            fixed_cols,
        }
    }

    /// Adds a soft landmark's data term `omega (c_u - target)^2` at unknown
    /// `u`: `omega` to its diagonal, `omega * target` to its right-hand
    /// side `b`. The matrix stays symmetric and, for `omega >= 0`, positive
    /// definite whenever it was.
    pub(crate) fn add_data_term(&mut self, b: &mut [f64], u: usize, omega: f64, target: f64) {
        self.matrix.diag[u] += omega;
        b[u] += omega * target;
    }

    /// `out = (L_UU + lambda D_UU) x`.
    #[cfg(test)]
    pub(crate) fn apply(&self, x: &[f64], out: &mut [f64]) {
        self.matrix.apply(x, out);
    }

    /// `-L_UF c_F`: the pull of the fixed corrections on each free node.
    pub(crate) fn rhs(&self, fixed: &[f64]) -> Vec<f64> {
        (0..self.matrix.n())
            .map(|u| {
                let (a, b) = (
                    self.fixed_offsets[u] as usize,
                    self.fixed_offsets[u + 1] as usize,
                );
                self.fixed_cols[a..b]
                    .iter()
                    .map(|&j| fixed[j as usize])
                    .sum()
            })
            .collect()
    }
}
