//! An aggregation multigrid preconditioner for the diffusion system.
//!
//! Diffusion from landmarks into regions without LiDAR is a long-range
//! problem: with Jacobi-preconditioned CG the iteration count grows with
//! the graph distance a correction must travel (~200 iterations on KITTI
//! frames). A multigrid V-cycle moves information across the graph on
//! coarser levels, so CG needs a small, nearly size-independent number of
//! iterations. Levels are built by greedy aggregation of neighbourhoods
//! (piecewise-constant prolongation `P`, Galerkin coarse matrix
//! `P^T A P`), smoothed by weighted Jacobi before and after the coarse
//! correction (a symmetric preconditioner, as CG requires), with a dense
//! Cholesky solve on the coarsest level. Everything runs in a fixed order,
//! so results do not depend on the thread count.

use faer::linalg::solvers::Solve;
use faer::{Mat, Side};
use rayon::prelude::*;

/// A square sparse matrix in compressed rows, diagonal included.
#[derive(Clone, Debug)]
pub struct Csr {
    pub offsets: Vec<u32>,
    pub cols: Vec<u32>,
    pub vals: Vec<f64>,
}

impl Csr {
    pub fn n(&self) -> usize {
        self.offsets.len() - 1
    }

    /// Builds `n` rows of an `n x n` matrix; `fill(i, buf)` pushes row
    /// i's `(col, value)` entries in any order, duplicates allowed (they
    /// are summed, in push order). Columns keep first-seen order; a marker
    /// array replaces sorting and nothing is allocated per row.
    pub fn build(n: usize, mut fill: impl FnMut(usize, &mut Vec<(u32, f64)>)) -> Self {
        let mut offsets = Vec::with_capacity(n + 1);
        offsets.push(0u32);
        let mut cols = Vec::new();
        let mut vals: Vec<f64> = Vec::new();
        let mut buf = Vec::new();
        // position[c] = index in `cols` of column c in the current row.
        let mut position = vec![u32::MAX; n];
        for i in 0..n {
            buf.clear();
            fill(i, &mut buf);
            let row_start = cols.len();
            for &(c, v) in &buf {
                let pos = position[c as usize];
                if pos != u32::MAX && pos as usize >= row_start {
                    vals[pos as usize] += v;
                } else {
                    position[c as usize] = cols.len() as u32;
                    cols.push(c);
                    vals.push(v);
                }
            }
            offsets.push(cols.len() as u32);
        }
        Csr {
            offsets,
            cols,
            vals,
        }
    }

    #[inline]
    fn row(&self, i: usize) -> (&[u32], &[f64]) {
        let (a, b) = (self.offsets[i] as usize, self.offsets[i + 1] as usize);
        (&self.cols[a..b], &self.vals[a..b])
    }

    /// `out = A x`.
    pub fn apply(&self, x: &[f64], out: &mut [f64]) {
        out.par_iter_mut()
            .enumerate()
            .with_min_len(4096)
            .for_each(|(i, o)| {
                let (c, v) = self.row(i);
                *o = c.iter().zip(v).map(|(&j, &a)| a * x[j as usize]).sum();
            });
    }

    fn diagonal(&self) -> Vec<f64> {
        (0..self.n())
            .map(|i| {
                let (c, v) = self.row(i);
                c.iter()
                    .zip(v)
                    .find(|(&j, _)| j as usize == i)
                    .map_or(0.0, |(_, &a)| a)
            })
            .collect()
    }
}

struct Level {
    a: Csr,
    inv_diag: Vec<f64>,
    /// Aggregate (coarse index) of each node of this level.
    agg: Vec<u32>,
}

/// The multigrid hierarchy.
pub struct Multigrid {
    levels: Vec<Level>,
    coarsest: Coarsest,
}

enum Coarsest {
    Cholesky(faer::linalg::solvers::Llt<f64>),
    Jacobi(Csr, Vec<f64>),
}

/// Jacobi weight for smoothing (the usual 2/3 for Laplacian-like matrices).
const OMEGA: f64 = 2.0 / 3.0;
/// Coarsen until at most this many unknowns remain, then solve directly.
const COARSEST: usize = 400;

/// Greedy aggregation: a node whose neighbours are all free starts an
/// aggregate with them; leftovers join a neighbouring aggregate.
fn aggregate(a: &Csr) -> (Vec<u32>, usize) {
    let n = a.n();
    let mut agg = vec![u32::MAX; n];
    let mut count = 0u32;
    for i in 0..n {
        if agg[i] != u32::MAX {
            continue;
        }
        let (c, _) = a.row(i);
        if c.iter().all(|&j| agg[j as usize] == u32::MAX) {
            for &j in c {
                agg[j as usize] = count;
            }
            agg[i] = count;
            count += 1;
        }
    }
    for i in 0..n {
        if agg[i] == u32::MAX {
            let (c, _) = a.row(i);
            agg[i] = c
                .iter()
                .map(|&j| agg[j as usize])
                .find(|&g| g != u32::MAX)
                .unwrap_or_else(|| {
                    count += 1;
                    count - 1
                });
        }
    }
    (agg, count as usize)
}

/// `P^T A P` for piecewise-constant `P` given by `agg`.
fn galerkin(a: &Csr, agg: &[u32], nc: usize) -> Csr {
    // Members of each aggregate in compressed form.
    let mut start = vec![0u32; nc + 1];
    for &g in agg {
        start[g as usize + 1] += 1;
    }
    for i in 0..nc {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut members = vec![0u32; agg.len()];
    for (i, &g) in agg.iter().enumerate() {
        members[fill[g as usize] as usize] = i as u32;
        fill[g as usize] += 1;
    }
    Csr::build(nc, |g, buf| {
        for &i in &members[start[g] as usize..start[g + 1] as usize] {
            let (c, v) = a.row(i as usize);
            buf.extend(c.iter().zip(v).map(|(&j, &x)| (agg[j as usize], x)));
        }
    })
}

impl Multigrid {
    pub fn new(a: Csr) -> Self {
        let mut levels = Vec::new();
        let mut current = a;
        while current.n() > COARSEST {
            let (agg, nc) = aggregate(&current);
            if nc as f64 > 0.8 * current.n() as f64 {
                break; // not coarsening any more
            }
            let coarse = galerkin(&current, &agg, nc);
            let inv_diag = inverse(&current.diagonal());
            levels.push(Level {
                a: current,
                inv_diag,
                agg,
            });
            current = coarse;
        }
        let n = current.n();
        let mut dense = Mat::<f64>::zeros(n, n);
        for i in 0..n {
            let (c, v) = current.row(i);
            for (&j, &x) in c.iter().zip(v) {
                dense[(i, j as usize)] = x;
            }
        }
        let coarsest = match dense.llt(Side::Lower) {
            Ok(llt) => Coarsest::Cholesky(llt),
            Err(_) => {
                let d = inverse(&current.diagonal());
                Coarsest::Jacobi(current, d)
            }
        };
        Multigrid { levels, coarsest }
    }

    /// `z = M^-1 r`, one V-cycle from zero.
    pub fn precondition(&self, r: &[f64], z: &mut [f64]) {
        self.cycle(0, r, z);
    }

    fn cycle(&self, depth: usize, r: &[f64], z: &mut [f64]) {
        let Some(level) = self.levels.get(depth) else {
            self.solve_coarsest(r, z);
            return;
        };
        let n = r.len();
        // Pre-smooth from zero: z = omega D^-1 r.
        z.iter_mut()
            .zip(r)
            .zip(&level.inv_diag)
            .for_each(|((zi, ri), di)| *zi = OMEGA * ri * di);
        let mut az = vec![0.0; n];
        level.a.apply(z, &mut az);
        let nc = self
            .levels
            .get(depth + 1)
            .map_or_else(|| self.coarsest_n(), |l| l.a.n());
        let mut rc = vec![0.0; nc];
        for i in 0..n {
            rc[level.agg[i] as usize] += r[i] - az[i];
        }
        let mut ec = vec![0.0; nc];
        self.cycle(depth + 1, &rc, &mut ec);
        z.iter_mut()
            .zip(&level.agg)
            .for_each(|(zi, &g)| *zi += ec[g as usize]);
        // Post-smooth: z += omega D^-1 (r - A z).
        level.a.apply(z, &mut az);
        z.par_iter_mut()
            .enumerate()
            .with_min_len(4096)
            .for_each(|(i, zi)| *zi += OMEGA * (r[i] - az[i]) * level.inv_diag[i]);
    }

    fn coarsest_n(&self) -> usize {
        match &self.coarsest {
            Coarsest::Cholesky(l) => l.L().nrows(),
            Coarsest::Jacobi(a, _) => a.n(),
        }
    }

    fn solve_coarsest(&self, r: &[f64], z: &mut [f64]) {
        match &self.coarsest {
            Coarsest::Cholesky(llt) => {
                let rhs = Mat::from_fn(r.len(), 1, |i, _| r[i]);
                let x = llt.solve(&rhs);
                for (i, zi) in z.iter_mut().enumerate() {
                    *zi = x[(i, 0)];
                }
            }
            Coarsest::Jacobi(a, d) => {
                z.iter_mut().for_each(|v| *v = 0.0);
                let mut az = vec![0.0; r.len()];
                for _ in 0..50 {
                    a.apply(z, &mut az);
                    for i in 0..r.len() {
                        z[i] += OMEGA * (r[i] - az[i]) * d[i];
                    }
                }
            }
        }
    }
}

fn inverse(d: &[f64]) -> Vec<f64> {
    d.iter()
        .map(|&x| if x > 0.0 { 1.0 / x } else { 0.0 })
        .collect()
}
