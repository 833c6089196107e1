//! The fine diffusion matrix in a sliced-ELLPACK layout (SELL-8-σ) for the
//! CG products.
//!
//! In compressed rows every row is its own short loop of a dozen or so
//! entries, and the processor mispredicts where each one ends, so the
//! product runs well below the speed of rows of one fixed length. Here rows are taken eight at a time and stored slot by slot, so
//! one loop of fixed width runs the eight rows side by side with eight
//! independent sums. Rows are sorted by length (longest first, then by
//! index) within windows of `WINDOW` rows so a slice's rows have similar
//! lengths and little padding; windows never cross a parallel task, so
//! each task writes only its own rows.

use rayon::prelude::*;

use super::csr::Csr;
use super::solve::{fill_chunks_sum, Operator, CHUNK};

/// Rows a slice runs side by side.
const LANES: usize = 8;
/// Rows sorted by length together.
const WINDOW: usize = 256;
// A product runs in the solver's fixed chunks of rows (partial sums of
// `x . Ax` per chunk, added in order); windows must not cross them.
const _: () = assert!(CHUNK % WINDOW == 0);

/// One window's rows in slice order and the width of each slice.
type Window = (Vec<u32>, Vec<u32>);

/// A symmetric matrix `diag(d) - W` laid out for products.
#[derive(Clone, Debug)]
pub(crate) struct Sell {
    diag: Vec<f64>,
    /// Row of each lane of each slice, `u32::MAX` for padding lanes.
    rows: Vec<u32>,
    /// Start of each slice's entries; slice `s` holds `width * LANES`
    /// entries, slot-major, with `width = (start[s+1] - start[s]) / LANES`.
    start: Vec<u32>,
    /// Column and weight of each entry; padding entries have weight 0 and
    /// point at a row of their window, so they add exact zeros for finite
    /// `x`.
    cols: Vec<u32>,
    weights: Vec<f32>,
}

impl Sell {
    pub(crate) fn from_csr(a: &Csr) -> Sell {
        let n = a.n();
        let len = |i: u32| a.offsets[i as usize + 1] - a.offsets[i as usize];
        // Per window: its rows in slice order and the width of each slice.
        let order: Vec<Window> = (0..n.div_ceil(WINDOW))
            .into_par_iter()
            .map(|w| {
                let lo = w * WINDOW;
                let hi = (lo + WINDOW).min(n);
                let mut rows: Vec<u32> = (lo as u32..hi as u32).collect();
                rows.sort_unstable_by_key(|&r| (std::cmp::Reverse(len(r)), r));
                rows.resize(rows.len().div_ceil(LANES) * LANES, u32::MAX);
                // Longest first: a slice's width is its first row's length.
                let widths = rows.chunks(LANES).map(|sl| len(sl[0])).collect();
                (rows, widths)
            })
            .collect();
        let mut start = Vec::with_capacity(n / LANES + order.len() + 1);
        start.push(0u32);
        for (_, widths) in &order {
            for &w in widths {
                let last = *start.last().unwrap_or(&0);
                start.push(last + w * LANES as u32);
            }
        }
        let total = *start.last().unwrap_or(&0) as usize;
        let mut cols = vec![0u32; total];
        let mut weights = vec![0.0f32; total];
        // Each window's entries are one contiguous range: fill them in
        // parallel, row by row into the row's lane.
        let mut parts: Vec<(&Window, &mut [u32], &mut [f32])> = Vec::new();
        let (mut c_rest, mut w_rest) = (cols.as_mut_slice(), weights.as_mut_slice());
        for part in &order {
            let size: usize = part.1.iter().map(|&w| w as usize * LANES).sum();
            let (c, cr) = std::mem::take(&mut c_rest).split_at_mut(size);
            let (w, wr) = std::mem::take(&mut w_rest).split_at_mut(size);
            parts.push((part, c, w));
            (c_rest, w_rest) = (cr, wr);
        }
        parts.into_par_iter().for_each(|((rows, widths), c, w)| {
            let mut base = 0;
            for (slice, &width) in rows.chunks(LANES).zip(widths) {
                let width = width as usize;
                for (lane, &r) in slice.iter().enumerate() {
                    let (rc, rw) = if r == u32::MAX {
                        (&[][..], &[][..])
                    } else {
                        a.row(r as usize)
                    };
                    // Padding points at a row of the window (its first).
                    let own = if r == u32::MAX { slice[0] } else { r };
                    for slot in 0..width {
                        let e = base + slot * LANES + lane;
                        match (rc.get(slot), rw.get(slot)) {
                            (Some(&j), Some(&x)) => {
                                c[e] = j;
                                w[e] = x;
                            }
                            _ => c[e] = own,
                        }
                    }
                }
                base += width * LANES;
            }
        });
        Sell {
            diag: a.diag.clone(),
            rows: order.into_iter().flat_map(|(rows, _)| rows).collect(),
            start,
            cols,
            weights,
        }
    }

    pub(crate) fn n(&self) -> usize {
        self.diag.len()
    }

    /// Rows `lo .. lo + out.len()` (whole windows from `lo`, a multiple
    /// of `WINDOW`) into `out`, returning `sum x_i (A x)_i` over them in
    /// slice order.
    fn rows_from(&self, lo: usize, x: &[f64], out: &mut [f64]) -> f64 {
        // Every window but the last is full, so window `w` starts at slice
        // `w * WINDOW / LANES`; the last task ends with the last slice.
        let per_window = WINDOW / LANES;
        let first_slice = lo / WINDOW * per_window;
        let slices_end = if lo + out.len() >= self.n() {
            self.start.len() - 1
        } else {
            (lo + out.len()) / WINDOW * per_window
        };
        let mut dot = 0.0;
        for s in first_slice..slices_end {
            let (a, b) = (self.start[s] as usize, self.start[s + 1] as usize);
            let mut acc = [0.0f64; LANES];
            for (c, w) in self.cols[a..b]
                .chunks_exact(LANES)
                .zip(self.weights[a..b].chunks_exact(LANES))
            {
                for l in 0..LANES {
                    acc[l] += w[l] as f64 * x[c[l] as usize];
                }
            }
            for (l, &r) in self.rows[s * LANES..(s + 1) * LANES].iter().enumerate() {
                if r != u32::MAX {
                    let i = r as usize;
                    let y = self.diag[i] * x[i] - acc[l];
                    out[i - lo] = y;
                    dot += x[i] * y;
                }
            }
        }
        dot
    }
}

impl Operator for Sell {
    fn apply(&self, x: &[f64], out: &mut [f64]) {
        self.apply_dot(x, out);
    }

    fn apply_dot(&self, x: &[f64], out: &mut [f64]) -> f64 {
        fill_chunks_sum(out, |lo, o| self.rows_from(lo, x, o))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn products_equal_the_compressed_rows() {
        // Irregular rows (0 to 29 entries) over several windows and tasks,
        // with a last window and slice that are only partly full.
        for n in [1usize, 7, 300, 5000, 9001] {
            let a = Csr::build(n, |i, buf| {
                let len = (i * 7919) % 30;
                for e in 0..len {
                    let j = (i + 1 + e * 37) % n;
                    buf.push((j as u32, 1.0 + (e % 3) as f32));
                }
                40.0 + i as f64 % 5.0
            });
            let sell = Sell::from_csr(&a);
            let x: Vec<f64> = (0..n).map(|i| ((i * 31) % 17) as f64 - 8.0).collect();
            let (mut want, mut got) = (vec![0.0; n], vec![0.0; n]);
            let want_dot = a.apply_dot(&x, &mut want);
            let got_dot = sell.apply_dot(&x, &mut got);
            for i in 0..n {
                // Integer data: both orders of summation are exact.
                assert_eq!(got[i], want[i], "n {n} row {i}");
            }
            assert_eq!(got_dot, want_dot, "n {n}");
        }
    }
}
