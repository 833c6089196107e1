//! An aggregation multigrid preconditioner for the diffusion system.
//!
//! Diffusion from landmarks into regions without LiDAR is a long-range
//! problem: with Jacobi-preconditioned CG the iteration count grows with
//! the graph distance a correction must travel (~200 iterations on KITTI
//! frames). A multigrid V-cycle moves information across the graph on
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

use super::dense::Cholesky;
use super::solve::{
    dot, fill_chunks_sum, fill_chunks_sum_seq_below, Operator, Preconditioner, PARALLEL_MIN,
};

/// Rows per parallel task in products and builds.
const ROWS_PER_TASK: usize = 2048;

/// A symmetric matrix `A = diag(d) - W` in compressed rows: `W` holds the
/// off-diagonal weights (no diagonal entries), `d` the diagonal. The
/// weights of the diffusion system are edge multiplicities and those of
/// its coarse levels sums of them: small integers, exact in f32, so one
/// copy serves the f64 products of CG and the f32 products of the V-cycle.
#[derive(Clone, Debug)]
pub struct Csr {
    pub offsets: Vec<u32>,
    pub cols: Vec<u32>,
    pub weights: Vec<f32>,
    pub diag: Vec<f64>,
}

/// Where [`Csr::build`]'s `fill` puts one row's entries: duplicates are
/// summed as they arrive (an `n`-long marker array holds each column's
/// slot in the current row), so no row is buffered and sorted.
pub struct RowSink<'a> {
    row: u32,
    row_start: usize,
    pushed: usize,
    block: &'a mut RowBlock,
    /// See [`RowBlock::add`].
    position: &'a mut [u32],
    /// Entries on the diagonal, subtracted from it in push order.
    on_diagonal: &'a mut Vec<f32>,
}

impl RowSink<'_> {
    #[inline]
    pub fn push(&mut self, (c, w): (u32, f32)) {
        self.pushed += 1;
        if c == self.row {
            self.on_diagonal.push(w);
            return;
        }
        self.block.add(self.position, self.row_start, c, w);
    }

    pub fn extend(&mut self, entries: impl IntoIterator<Item = (u32, f32)>) {
        entries.into_iter().for_each(|e| self.push(e));
    }

    /// Entries pushed to this row so far, duplicates included.
    pub fn len(&self) -> usize {
        self.pushed
    }

    pub fn is_empty(&self) -> bool {
        self.pushed == 0
    }
}

/// The row ranges `(start, end)` a matrix of `n` rows is built in: a few
/// blocks per thread, at least `min_rows` rows each (each block needs an
/// `n`-long marker array, and fresh large allocations cost page faults).
pub fn row_blocks(n: usize, min_rows: usize) -> Vec<(usize, usize)> {
    let block = n.div_ceil(4 * rayon::current_num_threads()).max(min_rows);
    (0..n)
        .step_by(block)
        .map(|s| (s, (s + block).min(n)))
        .collect()
}

/// Consecutive rows of a matrix being built: row lengths, entries, and
/// the diagonal.
#[derive(Default)]
pub struct RowBlock {
    pub lens: Vec<u32>,
    pub cols: Vec<u32>,
    pub weights: Vec<f32>,
    pub diag: Vec<f64>,
}

impl RowBlock {
    pub fn with_capacity(rows: usize, entries: usize) -> RowBlock {
        RowBlock {
            lens: Vec::with_capacity(rows),
            cols: Vec::with_capacity(entries),
            weights: Vec::with_capacity(entries),
            diag: Vec::with_capacity(rows),
        }
    }

    /// Adds `w` at column `c` of the row being built, which starts at entry
    /// `row_start`: to the column's entry if the row has one, else as a new
    /// entry. `position[c]` holds the index of column c's latest entry (a
    /// `u32::MAX`-filled marker array, one per block, never reset: an index
    /// before `row_start` belongs to an earlier row).
    #[inline(always)]
    pub fn add(&mut self, position: &mut [u32], row_start: usize, c: u32, w: f32) {
        let pos = position[c as usize];
        if pos != u32::MAX && pos as usize >= row_start {
            self.weights[pos as usize] += w;
        } else {
            position[c as usize] = self.cols.len() as u32;
            self.cols.push(c);
            self.weights.push(w);
        }
    }
}

impl Csr {
    pub fn n(&self) -> usize {
        self.diag.len()
    }

    /// Builds `n` rows; `fill(i, row)` pushes row i's off-diagonal
    /// `(col, weight)` entries in any order and returns the diagonal.
    /// Duplicates are summed in push order; an entry on the diagonal
    /// itself is subtracted from the returned diagonal (the Galerkin
    /// product of a within-aggregate edge). Columns keep first-seen order.
    /// Rows are built in parallel blocks and joined in order, so the
    /// result does not depend on the thread count.
    pub fn build(n: usize, fill: impl Fn(usize, &mut RowSink) -> f64 + Sync) -> Self {
        let blocks: Vec<RowBlock> = row_blocks(n, 64)
            .into_par_iter()
            .map(|(start, end)| {
                let mut block = RowBlock::with_capacity(end - start, 16 * (end - start));
                let mut position = vec![u32::MAX; n];
                let mut on_diagonal = Vec::new();
                for i in start..end {
                    let row_start = block.cols.len();
                    let mut row = RowSink {
                        row: i as u32,
                        row_start,
                        pushed: 0,
                        block: &mut block,
                        position: &mut position,
                        on_diagonal: &mut on_diagonal,
                    };
                    let mut d = fill(i, &mut row);
                    for w in on_diagonal.drain(..) {
                        d -= w as f64;
                    }
                    block.lens.push((block.cols.len() - row_start) as u32);
                    block.diag.push(d);
                }
                block
            })
            .collect();
        Csr::from_blocks(blocks)
    }

    /// Joins blocks of consecutive rows into one matrix, copying each
    /// block's entries to its own range in parallel.
    pub fn from_blocks(blocks: Vec<RowBlock>) -> Csr {
        let n = blocks.iter().map(|b| b.diag.len()).sum();
        let mut offsets = Vec::with_capacity(n + 1);
        offsets.push(0u32);
        for b in &blocks {
            for &len in &b.lens {
                let last = *offsets.last().unwrap_or(&0);
                offsets.push(last + len);
            }
        }
        let total = *offsets.last().unwrap_or(&0) as usize;
        let mut cols = vec![0u32; total];
        let mut weights = vec![0.0f32; total];
        // Each block's entries go to their own disjoint range, in parallel.
        let mut targets = Vec::with_capacity(blocks.len());
        let (mut c_rest, mut w_rest) = (&mut cols[..], &mut weights[..]);
        for b in &blocks {
            let (c, cr) = c_rest.split_at_mut(b.cols.len());
            let (w, wr) = w_rest.split_at_mut(b.weights.len());
            targets.push((c, w));
            c_rest = cr;
            w_rest = wr;
        }
        targets
            .into_par_iter()
            .zip(&blocks)
            .for_each(|((c, w), b)| {
                c.copy_from_slice(&b.cols);
                w.copy_from_slice(&b.weights);
            });
        let mut diag = Vec::with_capacity(n);
        for b in blocks {
            diag.extend(b.diag);
        }
        Csr {
            offsets,
            cols,
            weights,
            diag,
        }
    }

    #[inline]
    pub fn row(&self, i: usize) -> (&[u32], &[f32]) {
        let (a, b) = (self.offsets[i] as usize, self.offsets[i + 1] as usize);
        (&self.cols[a..b], &self.weights[a..b])
    }

    /// `out = A x` in f64.
    pub fn apply(&self, x: &[f64], out: &mut [f64]) {
        self.apply_dot(x, out);
    }

    /// `out = A x` in f64, returning `x . out` summed per fixed chunk of
    /// rows as [`dot`] sums it (one pass instead of two).
    pub fn apply_dot(&self, x: &[f64], out: &mut [f64]) -> f64 {
        fill_chunks_sum(out, |start, o| {
            let mut s = 0.0;
            for (r, oi) in o.iter_mut().enumerate() {
                let i = start + r;
                let (cols, w) = self.row(i);
                *oi = self.diag[i] * x[i] - gather_dot(cols, w, x);
                s += x[i] * *oi;
            }
            s
        })
    }

    /// `out = A x` in f32, with `diag` the f32 diagonal.
    fn apply32(&self, diag: &[f32], x: &[f32], out: &mut [f32]) {
        let row = |i: usize| {
            let (c, w) = self.row(i);
            diag[i] * x[i] - gather_dot(c, w, x)
        };
        if self.n() >= 2 * ROWS_PER_TASK {
            out.par_iter_mut()
                .enumerate()
                .with_min_len(ROWS_PER_TASK)
                .for_each(|(i, o)| *o = row(i));
        } else {
            out.iter_mut().enumerate().for_each(|(i, o)| *o = row(i));
        }
    }
}

impl Preconditioner for Multigrid<'_> {
    fn precondition_dot(&self, r: &[f64], z: &mut [f64]) -> f64 {
        Multigrid::precondition_dot(self, r, z)
    }
}

impl Operator for Csr {
    fn apply(&self, x: &[f64], out: &mut [f64]) {
        Csr::apply(self, x, out)
    }

    fn apply_dot(&self, x: &[f64], out: &mut [f64]) -> f64 {
        Csr::apply_dot(self, x, out)
    }
}

/// Values a weighted gather can be summed in.
pub trait Real: Copy + std::ops::Add<Output = Self> + std::ops::Mul<Output = Self> {
    const ZERO: Self;
    fn from_weight(w: f32) -> Self;
}

impl Real for f32 {
    const ZERO: f32 = 0.0;
    #[inline]
    fn from_weight(w: f32) -> f32 {
        w
    }
}

impl Real for f64 {
    const ZERO: f64 = 0.0;
    #[inline]
    fn from_weight(w: f32) -> f64 {
        w as f64
    }
}

/// `sum_k w_k x[c_k]` with four partial sums: one running sum would make
/// every row a chain of dependent additions (latency-bound, ~1.5 ns an
/// entry); four chains overlap. The order is fixed, so the result is too.
#[inline]
fn gather_dot<T: Real>(c: &[u32], w: &[f32], x: &[T]) -> T {
    let mut acc = [T::ZERO; 4];
    let (c4, w4) = (c.chunks_exact(4), w.chunks_exact(4));
    let (ct, wt) = (c4.remainder(), w4.remainder());
    for (cc, ww) in c4.zip(w4) {
        for l in 0..4 {
            acc[l] = acc[l] + T::from_weight(ww[l]) * x[cc[l] as usize];
        }
    }
    for (l, (&j, &a)) in ct.iter().zip(wt).enumerate() {
        acc[l] = acc[l] + T::from_weight(a) * x[j as usize];
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3])
}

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
pub struct Multigrid<'a> {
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
/// (the dense factor costs `n^3 / 6` multiply-adds: ~0.15 ms at the 130-150
/// unknowns KITTI frames end with, ~2 ms at 300).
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

/// `P^T A P` for piecewise-constant `P` given by `agg`.
/// The members of each aggregate in compressed rows, in increasing order.
struct Members {
    start: Vec<u32>,
    members: Vec<u32>,
}

impl Members {
    fn new(agg: &[u32], nc: usize) -> Members {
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
/// entry order, after the members' diagonals are summed). Written out
/// rather than through [`Csr::build`]'s sink, which cost ~2x as long.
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
    pub fn new(fine: &'a Csr) -> Self {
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

    /// Unknowns per level, finest first (for diagnostics and tests).
    pub fn level_sizes(&self) -> Vec<usize> {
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

    /// `z = M^-1 r`, one V-cycle from zero.
    pub fn precondition(&self, r: &[f64], z: &mut [f64]) {
        self.precondition_dot(r, z);
    }

    /// `z = M^-1 r`, returning `r . z`. The finest level is additive,
    /// `z = omega D^-1 r + P M_c P^T r`, with no product with the fine
    /// matrix (which the multiplicative cycle needs twice): CG takes ~1.6x
    /// the iterations but each costs one fine product instead of three
    /// (measured on the reference frames: the solve is 25-30% faster).
    /// The restriction is a gather over aggregate members; the coarse
    /// correction, the widening to f64 and `r . z` share one pass. Both
    /// run in parallel only from [`PARALLEL_MIN`] unknowns on.
    pub fn precondition_dot(&self, r: &[f64], z: &mut [f64]) -> f64 {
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
    fn build_sums_duplicates_and_folds_self_entries() {
        let a = Csr::build(3, |i, buf| {
            buf.extend([(((i + 1) % 3) as u32, 1.0), (((i + 1) % 3) as u32, 2.0)]);
            buf.push((i as u32, 0.5));
            10.0
        });
        for i in 0..3 {
            assert_eq!(a.row(i).0, &[((i + 1) % 3) as u32]);
            assert_eq!(a.row(i).1, &[3.0]);
            assert_eq!(a.diag[i], 9.5);
        }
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
                1e-10,
                100_000,
            )
        };
        let (with, without) = (solve(true), solve(false));
        assert!(with.converged && without.converged);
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
