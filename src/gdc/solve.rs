//! Step 2 solvers: (preconditioned) conjugate gradients with sums in a
//! fixed chunk order, so results are bit-identical for any thread count.

use rayon::prelude::*;

/// Chunk length of every reduction; fixed so the summation order is too.
const CHUNK: usize = 4096;

/// `sum a_i b_i`, summed per fixed chunk, chunks added in order.
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    let partial: Vec<f64> = if a.len() >= 8 * CHUNK {
        a.par_chunks(CHUNK)
            .zip(b.par_chunks(CHUNK))
            .map(|(x, y)| x.iter().zip(y).map(|(p, q)| p * q).sum())
            .collect()
    } else {
        a.chunks(CHUNK)
            .zip(b.chunks(CHUNK))
            .map(|(x, y)| x.iter().zip(y).map(|(p, q)| p * q).sum())
            .collect()
    };
    partial.iter().sum()
}

fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

/// A linear map `out = M v` over vectors of one length.
pub type LinearMap<'a> = &'a (dyn Fn(&[f64], &mut [f64]) + Sync);

/// Outcome of a CG run.
#[derive(Clone, Debug)]
pub struct CgOutcome {
    pub x: Vec<f64>,
    pub iterations: usize,
    /// `||b - A x|| / ||b||`, recomputed from scratch at the end.
    pub true_relative_residual: f64,
    pub converged: bool,
}

/// Solves `A x = b` for symmetric positive (semi-)definite `A` given by
/// `apply(x, out)`, from `x0`, until `||r|| <= tol ||b||` or `max_iter`.
/// `precondition(r, z)` is an optional symmetric preconditioner `z = M^-1 r`;
/// it may be inexact (the multigrid V-cycle runs in f32), so `beta` takes
/// the flexible (Polak-Ribiere) form `r_new . (z_new - z_old) / r_old . z_old`,
/// which equals the classical one for an exact preconditioner and keeps
/// convergence when the preconditioner is slightly non-linear.
pub fn conjugate_gradient(
    apply: LinearMap,
    b: &[f64],
    x0: Vec<f64>,
    precondition: Option<LinearMap>,
    tol: f64,
    max_iter: usize,
) -> CgOutcome {
    let n = b.len();
    let mut x = x0;
    let b_norm = norm(b);
    if n == 0 || b_norm == 0.0 {
        // b = 0: x0 = 0 is exact for SPD A; report the true residual of x0.
        let mut ax = vec![0.0; n];
        apply(&x, &mut ax);
        let r = norm(&ax);
        return CgOutcome {
            true_relative_residual: if b_norm == 0.0 { r } else { 0.0 },
            converged: r == 0.0,
            x,
            iterations: 0,
        };
    }
    let mut r = vec![0.0; n];
    apply(&x, &mut r);
    r.iter_mut().zip(b).for_each(|(ri, bi)| *ri = bi - *ri);
    let precondition = |r: &[f64], z: &mut [f64]| match precondition {
        Some(m) => m(r, z),
        None => z.copy_from_slice(r),
    };
    let mut z = vec![0.0; n];
    precondition(&r, &mut z);
    let mut p = z.clone();
    let mut rz = dot(&r, &z);
    let mut ap = vec![0.0; n];
    let mut iterations = 0;
    let mut converged = norm(&r) <= tol * b_norm;
    while !converged && iterations < max_iter {
        apply(&p, &mut ap);
        let pap = dot(&p, &ap);
        if !(pap > 0.0) {
            break; // direction in the null space: nothing more to gain
        }
        let alpha = rz / pap;
        x.par_iter_mut()
            .zip(&p)
            .with_min_len(CHUNK)
            .for_each(|(xi, pi)| *xi += alpha * pi);
        r.par_iter_mut()
            .zip(&ap)
            .with_min_len(CHUNK)
            .for_each(|(ri, api)| *ri -= alpha * api);
        iterations += 1;
        converged = norm(&r) <= tol * b_norm;
        if converged {
            break;
        }
        let r_z_old = dot(&r, &z);
        precondition(&r, &mut z);
        let rz_new = dot(&r, &z);
        let beta = ((rz_new - r_z_old) / rz).max(0.0);
        rz = rz_new;
        p.par_iter_mut()
            .zip(&z)
            .with_min_len(CHUNK)
            .for_each(|(pi, zi)| *pi = zi + beta * *pi);
    }
    apply(&x, &mut ap);
    let true_res = ap
        .iter()
        .zip(b)
        .map(|(a, b)| (b - a) * (b - a))
        .sum::<f64>()
        .sqrt()
        / b_norm;
    CgOutcome {
        x,
        iterations,
        true_relative_residual: true_res,
        converged,
    }
}
