//! Dense Cholesky factorisation for the multigrid's coarsest level.
//!
//! The coarsest matrix has at most a few hundred rows. At that size a
//! general library's blocked, parallel factorisation spends more time
//! dispatching than computing: faer's factor was slower than this one for
//! the tiny coarsest system, and its solve allocated on every V-cycle.
//! Here the factor is a plain row-major lower triangle, rows are dotted
//! with four partial sums in a fixed order (deterministic, and fast
//! enough: `n^3 / 6` multiply-adds), and the solve works in place.

/// `A = L L^T` of a symmetric positive definite matrix.
#[derive(Clone, Debug)]
pub(crate) struct Cholesky {
    n: usize,
    /// `L` in row-major order (`n * n`, the upper triangle is zero).
    l: Vec<f64>,
}

/// `sum_k a_k b_k` over equal-length slices with four partial sums.
#[inline]
fn dot4(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let (a4, b4) = (a.chunks_exact(4), b.chunks_exact(4));
    let (at, bt) = (a4.remainder(), b4.remainder());
    for (x, y) in a4.zip(b4) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    for (l, (x, y)) in at.iter().zip(bt).enumerate() {
        acc[l] += x * y;
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3])
}

impl Cholesky {
    /// Factors the `n x n` row-major matrix `a` (only its lower triangle
    /// is read); `None` when a pivot is not positive and finite, i.e. the
    /// matrix is not numerically positive definite.
    pub(crate) fn factor(mut a: Vec<f64>, n: usize) -> Option<Cholesky> {
        if a.len() != n * n {
            return None;
        }
        for j in 0..n {
            let (upto, below) = a.split_at_mut((j + 1) * n);
            let row_j = &mut upto[j * n..];
            let pivot = row_j[j] - dot4(&row_j[..j], &row_j[..j]);
            if !(pivot > 0.0 && pivot.is_finite()) {
                return None;
            }
            let ljj = pivot.sqrt();
            row_j[j] = ljj;
            row_j[j + 1..].iter_mut().for_each(|x| *x = 0.0);
            // Every row below takes its entry j from row j's finished
            // prefix and its own (columns before j are final).
            let row_j = &row_j[..j];
            for row_i in below.chunks_exact_mut(n) {
                row_i[j] = (row_i[j] - dot4(&row_i[..j], row_j)) / ljj;
            }
        }
        Some(Cholesky { n, l: a })
    }

    /// Overwrites `x` (the right-hand side) with `A^-1 x`.
    pub(crate) fn solve_in_place(&self, x: &mut [f64]) {
        let n = self.n;
        debug_assert_eq!(x.len(), n);
        // L y = b, forward.
        for i in 0..n {
            let row = &self.l[i * n..i * n + i];
            x[i] = (x[i] - dot4(row, &x[..i])) / self.l[i * n + i];
        }
        // L^T z = y, backward: column i of L^T is row i of L.
        for i in (0..n).rev() {
            x[i] /= self.l[i * n + i];
            let xi = x[i];
            let row = &self.l[i * n..i * n + i];
            x[..i]
                .iter_mut()
                .zip(row)
                .for_each(|(xk, &lik)| *xk -= lik * xi);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gdc::test_rng::Lcg;

    /// `B B^T + n I` for a random `B`: symmetric positive definite.
    fn spd(n: usize, rng: &mut Lcg) -> Vec<f64> {
        let b: Vec<f64> = (0..n * n).map(|_| rng.f64() - 0.5).collect();
        let mut a = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                a[i * n + j] = (0..n).map(|k| b[i * n + k] * b[j * n + k]).sum::<f64>();
            }
            a[i * n + i] += n as f64;
        }
        a
    }

    #[test]
    fn solves_random_spd_systems_to_rounding() {
        let mut rng = Lcg::new(11);
        for n in [1, 2, 3, 5, 17, 64, 150] {
            let a = spd(n, &mut rng);
            let x: Vec<f64> = (0..n).map(|_| rng.f64() * 2.0 - 1.0).collect();
            let b: Vec<f64> = (0..n)
                .map(|i| (0..n).map(|j| a[i * n + j] * x[j]).sum())
                .collect();
            let chol = Cholesky::factor(a, n).expect("SPD");
            let mut got = b.clone();
            chol.solve_in_place(&mut got);
            let err = got
                .iter()
                .zip(&x)
                .map(|(g, e)| (g - e).abs())
                .fold(0.0, f64::max);
            assert!(err < 1e-12, "n = {n}: max error {err}");
        }
    }

    #[test]
    fn matches_faer_on_a_graph_laplacian() {
        use faer::linalg::solvers::Solve;
        // A path Laplacian plus a small shift, as the coarse levels are.
        let n = 40;
        let mut a = vec![0.0; n * n];
        for i in 0..n {
            a[i * n + i] = 2.0 + 1e-4;
            if i > 0 {
                a[i * n + i - 1] = -1.0;
                a[(i - 1) * n + i] = -1.0;
            }
        }
        let dense = faer::Mat::from_fn(n, n, |i, j| a[i * n + j]);
        let rhs = faer::Mat::from_fn(n, 1, |i, _| (i as f64).sin());
        let expect = dense.llt(faer::Side::Lower).expect("SPD").solve(&rhs);
        let mut got: Vec<f64> = (0..n).map(|i| (i as f64).sin()).collect();
        Cholesky::factor(a, n)
            .expect("SPD")
            .solve_in_place(&mut got);
        for i in 0..n {
            let rel = (got[i] - expect[(i, 0)]).abs() / expect[(i, 0)].abs().max(1.0);
            assert!(rel < 1e-9, "row {i}: {} vs {}", got[i], expect[(i, 0)]);
        }
    }

    #[test]
    fn rejects_matrices_that_are_not_positive_definite() {
        // Singular (a Laplacian without shift) and indefinite.
        assert!(Cholesky::factor(vec![1.0, -1.0, -1.0, 1.0], 2).is_none());
        assert!(Cholesky::factor(vec![1.0, 2.0, 2.0, 1.0], 2).is_none());
        assert!(Cholesky::factor(vec![f64::NAN], 1).is_none());
        assert!(Cholesky::factor(vec![1.0; 3], 2).is_none());
    }
}
