//! The sparse symmetric matrix of the diffusion system and of the
//! multigrid's coarse levels, in compressed rows: its row-block builds
//! and its f64 (CG) and f32 (V-cycle) products.

use rayon::prelude::*;

use super::solve::{fill_chunks_sum, Operator};

/// Rows per parallel task in products and builds.
const ROWS_PER_TASK: usize = 2048;

/// A symmetric matrix `A = diag(d) - W` in compressed rows: `W` holds the
/// off-diagonal weights (no diagonal entries), `d` the diagonal. The
/// weights of the diffusion system are edge multiplicities and those of
/// its coarse levels sums of them: small integers, exact in f32, so one
/// copy serves the f64 products of CG and the f32 products of the V-cycle.
#[derive(Clone, Debug)]
pub(crate) struct Csr {
    pub offsets: Vec<u32>,
    pub cols: Vec<u32>,
    pub weights: Vec<f32>,
    pub diag: Vec<f64>,
}

/// Where [`Csr::build`]'s `fill` puts one row's entries: duplicates are
/// summed as they arrive (an `n`-long marker array holds each column's
/// slot in the current row), so no row is buffered and sorted. Used by
/// tests only.
#[cfg(test)]
pub(crate) struct RowSink<'a> {
    row: u32,
    row_start: usize,
    pushed: usize,
    block: &'a mut RowBlock,
    /// See [`RowBlock::add`].
    position: &'a mut [u32],
    /// Entries on the diagonal, subtracted from it in push order.
    on_diagonal: &'a mut Vec<f32>,
}

#[cfg(test)]
impl RowSink<'_> {
    #[inline]
    pub(crate) fn push(&mut self, (c, w): (u32, f32)) {
        self.pushed += 1;
        if c == self.row {
            self.on_diagonal.push(w);
            return;
        }
        self.block.add(self.position, self.row_start, c, w);
    }

    pub(crate) fn extend(&mut self, entries: impl IntoIterator<Item = (u32, f32)>) {
        entries.into_iter().for_each(|e| self.push(e));
    }

    /// Entries pushed to this row so far, duplicates included.
    pub(crate) fn len(&self) -> usize {
        self.pushed
    }
}

/// The row ranges `(start, end)` a matrix of `n` rows is built in: a few
/// blocks per thread, at least `min_rows` rows each (each block needs an
/// `n`-long marker array, and fresh large allocations cost page faults).
pub(crate) fn row_blocks(n: usize, min_rows: usize) -> Vec<(usize, usize)> {
    let block = n.div_ceil(4 * rayon::current_num_threads()).max(min_rows);
    (0..n)
        .step_by(block)
        .map(|s| (s, (s + block).min(n)))
        .collect()
}

/// Consecutive rows of a matrix being built: row lengths, entries, and
/// the diagonal.
#[derive(Default)]
pub(crate) struct RowBlock {
    pub lens: Vec<u32>,
    pub cols: Vec<u32>,
    pub weights: Vec<f32>,
    pub diag: Vec<f64>,
}

impl RowBlock {
    pub(crate) fn with_capacity(rows: usize, entries: usize) -> RowBlock {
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
    pub(crate) fn add(&mut self, position: &mut [u32], row_start: usize, c: u32, w: f32) {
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
    pub(crate) fn n(&self) -> usize {
        self.diag.len()
    }

    /// Builds `n` rows; `fill(i, row)` pushes row i's off-diagonal
    /// `(col, weight)` entries in any order and returns the diagonal.
    /// Duplicates are summed in push order; an entry on the diagonal
    /// itself is subtracted from the returned diagonal (the Galerkin
    /// product of a within-aggregate edge). Columns keep first-seen order.
    /// Rows are built in parallel blocks and joined in order, so the
    /// result does not depend on the thread count. Test-only: the library's
    /// builds write their rows out by hand.
    #[cfg(test)]
    pub(crate) fn build(n: usize, fill: impl Fn(usize, &mut RowSink) -> f64 + Sync) -> Self {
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
    pub(crate) fn from_blocks(blocks: Vec<RowBlock>) -> Csr {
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
    pub(crate) fn row(&self, i: usize) -> (&[u32], &[f32]) {
        let (a, b) = (self.offsets[i] as usize, self.offsets[i + 1] as usize);
        (&self.cols[a..b], &self.weights[a..b])
    }

    /// `out = A x` in f64.
    pub(crate) fn apply(&self, x: &[f64], out: &mut [f64]) {
        self.apply_dot(x, out);
    }

    /// `out = A x` in f64, returning `x . out` summed per fixed chunk of
    /// rows as [`dot`](super::solve::dot) sums it (one pass instead of two).
    pub(crate) fn apply_dot(&self, x: &[f64], out: &mut [f64]) -> f64 {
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
    pub(super) fn apply32(&self, diag: &[f32], x: &[f32], out: &mut [f32]) {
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

impl Operator for Csr {
    fn apply(&self, x: &[f64], out: &mut [f64]) {
        Csr::apply(self, x, out)
    }

    fn apply_dot(&self, x: &[f64], out: &mut [f64]) -> f64 {
        Csr::apply_dot(self, x, out)
    }
}

/// Values a weighted gather can be summed in.
pub(crate) trait Real:
    Copy + std::ops::Add<Output = Self> + std::ops::Mul<Output = Self>
{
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
/// every row a chain of dependent additions (latency-bound); four chains
/// overlap. The order is fixed, so the result is too.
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
