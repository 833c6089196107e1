//! An aggregation multigrid preconditioner for the diffusion system.
//!
//! Diffusion from landmarks into regions without LiDAR is a long-range
//! problem: with Jacobi-preconditioned CG the iteration count grows with
//! the graph distance a correction must travel. A multigrid V-cycle moves information across the graph on
//! coarser levels, so CG needs a small, nearly size-independent number of
//! iterations. Levels are built by greedy aggregation of neighbourhoods
//! (piecewise-constant prolongation `P`, Galerkin coarse matrix
//! `P^T A P`), with a dense Cholesky solve on the coarsest level. The
//! finest level combines weighted Jacobi and the coarse correction
//! additively (`omega D^-1 r + P M_c P^T r`: no fine-matrix product);
//! coarser levels are multiplicative, Jacobi-smoothed before and after
//! the coarse correction. Both forms are symmetric, as CG requires.
//!
//! The V-cycle runs in f32: a preconditioner only has to approximate
//! `A^-1`, so its rounding changes the iteration count, never the solution
//! the (f64, flexible) CG converges to, and it halves the memory traffic
//! of the smoothing products. Everything runs in a fixed order, so results
//! do not depend on the thread count.

use std::sync::Mutex;

use rayon::prelude::*;

use super::buckets::bucket_by_key;
use super::csr::{row_blocks, Csr, RowBlock};
use super::dense::Cholesky;
use super::solve::{dot, fill_chunks_sum_seq_below, Preconditioner, PARALLEL_MIN};

/// Smoothing data of one level (all levels but the coarsest).
struct Level {
    /// The diagonal in f32, for `A z` (empty on the additive finest level).
    diag: Vec<f32>,
    inv_diag: Vec<f32>,
    /// Aggregate (coarse index) of each node of this level.
    agg: Vec<u32>,
    members: Members,
}

/// The multigrid hierarchy over a borrowed fine matrix.
pub(crate) struct Multigrid<'a> {
    fine: &'a Csr,
    /// `coarse[l]` = the matrix of level `l + 1`.
    coarse: Vec<Csr>,
    /// Smoothing data of levels `0..levels.len()`; the next level is the
    /// coarsest, solved directly.
    levels: Vec<Level>,
    coarsest: Coarsest,
    /// Work vectors, allocated once: a V-cycle per CG iteration would
    /// otherwise allocate (and page-fault) several vectors per level.
    scratch: Mutex<Scratch>,
}

#[derive(Default)]
struct Scratch {
    levels: Vec<LevelScratch>,
    /// The coarsest level's right-hand side and solution, in f64.
    coarsest: Vec<f64>,
}

/// Per level: `A z`, the restricted residual and the coarse correction.
#[derive(Default)]
struct LevelScratch {
    az: Vec<f32>,
    rc: Vec<f32>,
    ec: Vec<f32>,
}

enum Coarsest {
    Cholesky(Cholesky),
    /// Fallback when the coarsest matrix is not numerically SPD.
    Jacobi(Vec<f64>),
}

/// Jacobi weight for smoothing (the usual 2/3 for Laplacian-like matrices).
const OMEGA: f32 = 2.0 / 3.0;
/// Coarsen until at most this many unknowns remain, then solve directly
/// (the dense factor costs `n^3 / 6` multiply-adds, so the coarsest level
/// is kept small enough that it stays a minor part of the setup).
const COARSEST: usize = 200;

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

/// The members of each aggregate in compressed rows, in increasing order.
struct Members {
    start: Vec<u32>,
    members: Vec<u32>,
}

impl Members {
    fn new(agg: &[u32], nc: usize) -> Members {
        let mut members = vec![0u32; agg.len()];
        let by_aggregate = agg.iter().enumerate().map(|(i, &g)| (g, i as u32));
        let start = bucket_by_key(nc, by_aggregate, |pos, i| members[pos] = i);
        Members { start, members }
    }

    fn of(&self, g: usize) -> &[u32] {
        &self.members[self.start[g] as usize..self.start[g + 1] as usize]
    }

    /// `out = P^T v`: each aggregate's sum over its members in increasing
    /// order (the order a sequential scatter adds them in), in parallel
    /// from [`PARALLEL_MIN`] fine nodes on.
    fn restrict(&self, out: &mut [f32], v: impl Fn(usize) -> f32 + Sync) {
        let sum = |(g, o): (usize, &mut f32)| {
            *o = self.of(g).iter().fold(0.0, |s, &i| s + v(i as usize));
        };
        if self.members.len() >= PARALLEL_MIN && out.len() >= 2 * RESTRICT_PER_TASK {
            out.par_iter_mut()
                .enumerate()
                .with_min_len(RESTRICT_PER_TASK)
                .for_each(sum);
        } else {
            out.iter_mut().enumerate().for_each(sum);
        }
    }
}

/// Aggregates per parallel task of a restriction.
const RESTRICT_PER_TASK: usize = 512;

/// `P^T A P` for piecewise-constant `P` given by `agg`: coarse row g sums
/// the rows of g's members with columns mapped to aggregates; entries
/// within g leave the matrix and are subtracted from the diagonal (in
/// entry order, after the members' diagonals are summed). Written out by
/// hand rather than through a per-entry sink like the test-only
/// `Csr::build`'s, which is slower for this build.
fn galerkin(a: &Csr, agg: &[u32], members: &Members, nc: usize) -> Csr {
    let blocks: Vec<RowBlock> = row_blocks(nc, 64)
        .into_par_iter()
        .map(|(start, end)| {
            let mut rows = RowBlock::with_capacity(end - start, 32 * (end - start));
            let mut position = vec![u32::MAX; nc];
            for g in start..end {
                let row_start = rows.cols.len();
                let mut d: f64 = members.of(g).iter().map(|&i| a.diag[i as usize]).sum();
                for &i in members.of(g) {
                    let (c, w) = a.row(i as usize);
                    for (&j, &x) in c.iter().zip(w) {
                        let h = agg[j as usize];
                        if h as usize == g {
                            d -= x as f64;
                        } else {
                            rows.add(&mut position, row_start, h, x);
                        }
                    }
                }
                rows.lens.push((rows.cols.len() - row_start) as u32);
                rows.diag.push(d);
            }
            rows
        })
        .collect();
    Csr::from_blocks(blocks)
}

impl<'a> Multigrid<'a> {
    pub(crate) fn new(fine: &'a Csr) -> Self {
        let mut coarse: Vec<Csr> = Vec::new();
        let mut levels = Vec::new();
        loop {
            let current = coarse.last().unwrap_or(fine);
            if current.n() <= COARSEST {
                break;
            }
            let (agg, nc) = aggregate(current);
            if nc as f64 > 0.8 * current.n() as f64 {
                break; // not coarsening any more
            }
            let members = Members::new(&agg, nc);
            let next = galerkin(current, &agg, &members, nc);
            let diag32: Vec<f32> = current.diag.iter().map(|&d| d as f32).collect();
            let inv_diag = diag32
                .iter()
                .map(|&x| if x > 0.0 { 1.0 / x } else { 0.0 })
                .collect();
            levels.push(Level {
                // Only the multiplicative levels form `A z`; the additive
                // finest level needs the inverse alone.
                diag: if levels.is_empty() {
                    Vec::new()
                } else {
                    diag32
                },
                inv_diag,
                agg,
                members,
            });
            coarse.push(next);
        }
        let last = coarse.last().unwrap_or(fine);
        let n = last.n();
        let mut dense = vec![0.0f64; n * n];
        for i in 0..n {
            dense[i * n + i] = last.diag[i];
            let (c, w) = last.row(i);
            for (&j, &x) in c.iter().zip(w) {
                dense[i * n + j as usize] -= x as f64;
            }
        }
        let coarsest = match Cholesky::factor(dense, n) {
            Some(llt) => Coarsest::Cholesky(llt),
            None => Coarsest::Jacobi(
                last.diag
                    .iter()
                    .map(|&d| if d > 0.0 { 1.0 / d } else { 0.0 })
                    .collect(),
            ),
        };
        let sizes: Vec<usize> = std::iter::once(fine.n())
            .chain(coarse.iter().map(Csr::n))
            .collect();
        let scratch = Scratch {
            levels: (0..levels.len())
                .map(|l| LevelScratch {
                    // The additive finest level never forms A z.
                    az: vec![0.0; if l == 0 { 0 } else { sizes[l] }],
                    rc: vec![0.0; sizes[l + 1]],
                    ec: vec![0.0; sizes[l + 1]],
                })
                .collect(),
            coarsest: vec![0.0; n],
        };
        Multigrid {
            fine,
            coarse,
            levels,
            coarsest,
            scratch: Mutex::new(scratch),
        }
    }

    #[cfg(test)]
    /// Unknowns per level, finest first (for diagnostics and tests).
    pub(crate) fn level_sizes(&self) -> Vec<usize> {
        std::iter::once(self.fine.n())
            .chain(self.coarse.iter().map(Csr::n))
            .collect()
    }

    fn matrix_of(&self, level: usize) -> &Csr {
        if level == 0 {
            self.fine
        } else {
            &self.coarse[level - 1]
        }
    }

    #[cfg(test)]
    /// `z = M^-1 r`, one V-cycle from zero.
    pub(crate) fn precondition(&self, r: &[f64], z: &mut [f64]) {
        self.precondition_dot(r, z);
    }

    /// `z = M^-1 r`, returning `r . z`. The finest level is additive,
    /// `z = omega D^-1 r + P M_c P^T r`, with no product with the fine
    /// matrix (which the multiplicative cycle needs twice): CG takes more
    /// iterations but each costs one fine product instead of three, which
    /// makes the solve faster overall.
    /// The restriction is a gather over aggregate members; the coarse
    /// correction, the widening to f64 and `r . z` share one pass. Both
    /// run in parallel only from [`PARALLEL_MIN`] unknowns on.
    pub(crate) fn precondition_dot(&self, r: &[f64], z: &mut [f64]) -> f64 {
        let Some(level) = self.levels.first() else {
            self.solve_coarsest(r, z);
            return dot(r, z);
        };
        // The lock is uncontended (CG calls this once per iteration); a
        // poisoned lock only means an earlier panic mid-cycle, and every
        // vector is overwritten before it is read.
        let mut guard = self
            .scratch
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let Scratch { levels, coarsest } = &mut *guard;
        let Some((first, deeper)) = levels.split_first_mut() else {
            self.solve_coarsest(r, z);
            return dot(r, z);
        };
        let LevelScratch { rc, ec, .. } = first;
        level.members.restrict(rc, |i| r[i] as f32);
        self.cycle(1, rc, ec, deeper, coarsest);
        let ec: &[f32] = ec;
        fill_chunks_sum_seq_below(PARALLEL_MIN, z, |start, zs| {
            let mut s = 0.0;
            for (o, zi) in zs.iter_mut().enumerate() {
                let i = start + o;
                let z32 = OMEGA * (r[i] as f32) * level.inv_diag[i] + ec[level.agg[i] as usize];
                *zi = z32 as f64;
                s += r[i] * *zi;
            }
            s
        })
    }

    /// One multiplicative V-cycle from zero on level `depth` (>= 1: the
    /// finest level is handled additively by [`Self::precondition_dot`]).
    fn cycle(
        &self,
        depth: usize,
        r: &[f32],
        z: &mut [f32],
        scratch: &mut [LevelScratch],
        coarsest: &mut [f64],
    ) {
        let (Some(level), Some((work, deeper))) =
            (self.levels.get(depth), scratch.split_first_mut())
        else {
            coarsest.iter_mut().zip(r).for_each(|(c, &x)| *c = x as f64);
            self.solve_coarsest_in_place(coarsest);
            z.iter_mut()
                .zip(coarsest.iter())
                .for_each(|(a, &b)| *a = b as f32);
            return;
        };
        let a = self.matrix_of(depth);
        // Pre-smooth from zero: z = omega D^-1 r.
        z.iter_mut()
            .zip(r)
            .zip(&level.inv_diag)
            .for_each(|((zi, ri), di)| *zi = OMEGA * ri * di);
        let LevelScratch { az, rc, ec } = work;
        a.apply32(&level.diag, z, az);
        {
            let az: &[f32] = az;
            level.members.restrict(rc, |i| r[i] - az[i]);
        }
        self.cycle(depth + 1, rc, ec, deeper, coarsest);
        z.iter_mut()
            .zip(&level.agg)
            .for_each(|(zi, &g)| *zi += ec[g as usize]);
        // Post-smooth: z += omega D^-1 (r - A z).
        a.apply32(&level.diag, z, az);
        z.iter_mut()
            .zip(r)
            .zip(az.iter())
            .zip(&level.inv_diag)
            .for_each(|(((zi, ri), azi), di)| *zi += OMEGA * (ri - azi) * di);
    }

    fn solve_coarsest(&self, r: &[f64], z: &mut [f64]) {
        z.copy_from_slice(r);
        self.solve_coarsest_in_place(z);
    }

    /// Overwrites the right-hand side `x` with the coarsest level's
    /// solution (approximate, for the Jacobi fallback).
    fn solve_coarsest_in_place(&self, x: &mut [f64]) {
        match &self.coarsest {
            Coarsest::Cholesky(llt) => llt.solve_in_place(x),
            Coarsest::Jacobi(inv) => {
                let a = self.matrix_of(self.levels.len());
                let r = x.to_vec();
                x.iter_mut().for_each(|v| *v = 0.0);
                let mut az = vec![0.0; r.len()];
                for _ in 0..50 {
                    a.apply(x, &mut az);
                    for i in 0..r.len() {
                        x[i] += OMEGA as f64 * (r[i] - az[i]) * inv[i];
                    }
                }
            }
        }
    }
}

impl Preconditioner for Multigrid<'_> {
    fn precondition_dot(&self, r: &[f64], z: &mut [f64]) -> f64 {
        Multigrid::precondition_dot(self, r, z)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A path graph 0-1-...-(n-1) with unit weights, diagonal `deg + shift`.
    fn path(n: usize, shift: f64) -> Csr {
        Csr::build(n, |i, buf| {
            if i > 0 {
                buf.push(((i - 1) as u32, 1.0));
            }
            if i + 1 < n {
                buf.push(((i + 1) as u32, 1.0));
            }
            buf.len() as f64 + shift
        })
    }

    #[test]
    fn galerkin_matches_dense_triple_product() {
        let a = path(9, 0.25);
        let agg: Vec<u32> = vec![0, 0, 0, 1, 1, 2, 2, 2, 1];
        let c = galerkin(&a, &agg, &Members::new(&agg, 3), 3);
        let dense = |m: &Csr| {
            let n = m.n();
            let mut d = vec![vec![0.0; n]; n];
            for (i, row) in d.iter_mut().enumerate() {
                row[i] = m.diag[i];
                let (cols, w) = m.row(i);
                for (&j, &x) in cols.iter().zip(w) {
                    row[j as usize] -= x as f64;
                }
            }
            d
        };
        let (da, dc) = (dense(&a), dense(&c));
        for g in 0..3 {
            for h in 0..3 {
                let mut s = 0.0;
                for i in 0..9 {
                    for j in 0..9 {
                        if agg[i] == g && agg[j] == h {
                            s += da[i][j];
                        }
                    }
                }
                assert!((dc[g as usize][h as usize] - s).abs() < 1e-12, "{g},{h}");
            }
        }
    }

    /// `A x = b` for the tridiagonal path matrix, by the Thomas algorithm.
    fn tridiagonal_solve(a: &Csr, b: &[f64]) -> Vec<f64> {
        let n = b.len();
        let (mut c, mut d) = (vec![0.0; n], vec![0.0; n]);
        for i in 0..n {
            let lower = if i > 0 { -1.0 } else { 0.0 };
            let upper = if i + 1 < n { -1.0 } else { 0.0 };
            let m = a.diag[i] - lower * if i > 0 { c[i - 1] } else { 0.0 };
            c[i] = upper / m;
            d[i] = (b[i] - lower * if i > 0 { d[i - 1] } else { 0.0 }) / m;
        }
        let mut x = vec![0.0; n];
        for i in (0..n).rev() {
            x[i] = d[i] - if i + 1 < n { c[i] * x[i + 1] } else { 0.0 };
        }
        x
    }

    #[test]
    fn preconditioned_cg_solves_a_long_path_fast_and_exactly() {
        // A path of 5000 nodes with a tiny decay: corrections must travel
        // thousands of hops, the hardest case for unpreconditioned CG.
        let a = path(5000, 1e-4);
        let mg = Multigrid::new(&a);
        assert!(mg.level_sizes().len() > 2, "{:?}", mg.level_sizes());
        let b: Vec<f64> = (0..5000).map(|i| ((i * 37) % 11) as f64 - 5.0).collect();
        let solve = |pre: bool| {
            crate::gdc::solve::conjugate_gradient(
                &a,
                &b,
                vec![0.0; b.len()],
                pre.then_some(&mg as &dyn Preconditioner),
                &crate::gdc::solve::CgSettings {
                    tolerance: 1e-10,
                    max_iterations: 100_000,
                },
                &|| false,
            )
        };
        let (with, without) = (solve(true), solve(false));
        assert!(with.converged() && without.converged());
        assert!(
            with.iterations * 5 < without.iterations,
            "{} vs {}",
            with.iterations,
            without.iterations
        );
        let exact = tridiagonal_solve(&a, &b);
        let err: f64 = with
            .x
            .iter()
            .zip(&exact)
            .map(|(p, q)| (p - q).powi(2))
            .sum();
        let norm: f64 = exact.iter().map(|q| q * q).sum();
        assert!((err / norm).sqrt() < 1e-8, "{}", (err / norm).sqrt());
    }

    #[test]
    fn preconditioner_is_symmetric() {
        let a = path(3000, 1e-3);
        let mg = Multigrid::new(&a);
        let u: Vec<f64> = (0..3000).map(|i| ((i * 13) % 7) as f64 - 3.0).collect();
        let v: Vec<f64> = (0..3000).map(|i| ((i * 29) % 5) as f64 - 2.0).collect();
        let (mut mu, mut mv) = (vec![0.0; 3000], vec![0.0; 3000]);
        mg.precondition(&u, &mut mu);
        mg.precondition(&v, &mut mv);
        let dot = |p: &[f64], q: &[f64]| p.iter().zip(q).map(|(x, y)| x * y).sum::<f64>();
        let (uv, vu) = (dot(&u, &mv), dot(&mu, &v));
        // f32 arithmetic inside the cycle.
        assert!(
            (uv - vu).abs() <= 1e-4 * uv.abs().max(vu.abs()),
            "{uv} vs {vu}"
        );
    }
}
