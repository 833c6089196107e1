//! The step-2 linear systems of both modes, as matrix-free operators over
//! the free (non-landmark) nodes, built from the graph and its transpose.

use rayon::prelude::*;

use super::graph::{Incoming, KnnGraph};

/// Free nodes and the map back to all nodes.
pub struct FreeSet {
    /// Node index of each unknown.
    pub nodes: Vec<u32>,
    /// Unknown index of each node, `u32::MAX` when fixed.
    pub index: Vec<u32>,
}

impl FreeSet {
    pub fn new(is_free: &[bool]) -> Self {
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
    pub fn scatter(&self, x: &[f64], fixed: &[f64], out: &mut [f64]) {
        out.copy_from_slice(fixed);
        for (u, &node) in self.nodes.iter().enumerate() {
            out[node as usize] = x[u];
        }
    }
}

/// The paper's objective `||A z||^2`, `A = I - W`, restricted to the free
/// nodes: normal matrix `A_U^T A_U` and right-hand side `-A_U^T A_F z_F`.
pub struct PaperSystem<'a> {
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
        let k = self.graph.k;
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
                for &flat in &self.incoming.entries[a..b] {
                    let row = flat as usize / k;
                    s -= self.weights[flat as usize] * y[row];
                }
                *o = s;
            });
    }

    /// `out = A_U^T A_U x`.
    pub fn apply(&self, x: &[f64], out: &mut [f64]) {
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
    pub fn rhs(&self, fixed: &[f64]) -> Vec<f64> {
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
/// both directions and `D` its degree matrix.
pub struct DiffusionSystem<'a> {
    pub graph: &'a KnnGraph,
    pub incoming: &'a Incoming,
    pub free: &'a FreeSet,
    pub lambda: f64,
    /// Degree of every node (out-edges plus in-edges).
    pub degree: Vec<f64>,
}

impl<'a> DiffusionSystem<'a> {
    pub fn new(
        graph: &'a KnnGraph,
        incoming: &'a Incoming,
        free: &'a FreeSet,
        lambda: f64,
    ) -> Self {
        let n = free.index.len();
        let degree = (0..n)
            .map(|i| {
                (graph.row(i).count() + (incoming.offsets[i + 1] - incoming.offsets[i]) as usize)
                    as f64
            })
            .collect();
        DiffusionSystem {
            graph,
            incoming,
            free,
            lambda,
            degree,
        }
    }

    /// Sum of `v_j` over all edges at node m, both directions.
    #[inline]
    fn neighbour_sum(&self, m: usize, v: &[f64]) -> f64 {
        let k = self.graph.k;
        let mut s = 0.0;
        for j in self.graph.row(m) {
            s += v[j];
        }
        let (a, b) = (
            self.incoming.offsets[m] as usize,
            self.incoming.offsets[m + 1] as usize,
        );
        for &flat in &self.incoming.entries[a..b] {
            s += v[flat as usize / k];
        }
        s
    }

    /// `out = (L_UU + lambda D_UU) x`.
    pub fn apply(&self, x: &[f64], out: &mut [f64]) {
        let n = self.free.index.len();
        let mut v = vec![0.0; n];
        for (u, &node) in self.free.nodes.iter().enumerate() {
            v[node as usize] = x[u];
        }
        out.par_iter_mut()
            .zip(&self.free.nodes)
            .with_min_len(2048)
            .for_each(|(o, &m)| {
                let m = m as usize;
                *o = self.degree[m] * (1.0 + self.lambda) * v[m] - self.neighbour_sum(m, &v);
            });
    }

    /// `-L_UF c_F`: the pull of the fixed corrections on each free node.
    pub fn rhs(&self, fixed: &[f64]) -> Vec<f64> {
        let mut v = fixed.to_vec();
        for &node in &self.free.nodes {
            v[node as usize] = 0.0;
        }
        self.free
            .nodes
            .par_iter()
            .with_min_len(2048)
            .map(|&m| self.neighbour_sum(m as usize, &v))
            .collect()
    }

    /// Jacobi preconditioner: inverse diagonal.
    pub fn inverse_diagonal(&self) -> Vec<f64> {
        self.free
            .nodes
            .iter()
            .map(|&m| 1.0 / (self.degree[m as usize] * (1.0 + self.lambda)).max(1e-300))
            .collect()
    }
}
