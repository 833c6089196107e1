//! Step 2 solvers: (preconditioned) conjugate gradients with sums in a
//! fixed chunk order, so results are bit-identical for any thread count.

use rayon::prelude::*;
use serde::Serialize;

/// Chunk length of every reduction; fixed so the summation order is too.
pub(crate) const CHUNK: usize = 4096;

/// One chunk of `(x, r)` and `(p, Ap, z)` in the CG update.
type UpdateChunk<'a> = (
    (&'a mut [f64], &'a mut [f64]),
    ((&'a [f64], &'a [f64]), &'a [f64]),
);

/// Vectors shorter than this are updated on the calling thread. A pass
/// over 10^4 entries takes ~10 us: handing half of it to a sleeping rayon
/// worker cost about as much (a `join` round trip is ~17 us on the 2-core
/// machine), but a correction runs with a standby helper
/// ([`super::standby`]) that takes posted work at once, so passes are
/// split from here on. The chunks and their summation order are the same
/// either way.
pub(crate) const PARALLEL_MIN: usize = 8_192;

/// `sum a_i b_i`, summed per fixed chunk, chunks added in order.
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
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

/// A symmetric positive (semi-)definite operator `out = A x`.
pub(crate) trait Operator: Sync {
    fn apply(&self, x: &[f64], out: &mut [f64]);

    /// `out = A x`, returning `x . out` summed as [`dot`] sums it; an
    /// operator may fuse the two passes.
    fn apply_dot(&self, x: &[f64], out: &mut [f64]) -> f64 {
        self.apply(x, out);
        dot(x, out)
    }
}

impl<F: Fn(&[f64], &mut [f64]) + Sync> Operator for F {
    fn apply(&self, x: &[f64], out: &mut [f64]) {
        self(x, out)
    }
}

/// A symmetric preconditioner `z = M^-1 r`, which may be inexact.
pub(crate) trait Preconditioner: Sync {
    /// `z = M^-1 r`, returning `r . z` summed as [`dot`] sums it.
    fn precondition_dot(&self, r: &[f64], z: &mut [f64]) -> f64;
}

/// Fills `out` by fixed chunks of `CHUNK` entries, in parallel when
/// there are several: `f(first index, chunk)` writes one chunk and returns
/// a partial sum, and the partials are added in chunk order, so the total
/// (like [`dot`]'s) does not depend on the thread count.
pub(crate) fn fill_chunks_sum(out: &mut [f64], f: impl Fn(usize, &mut [f64]) -> f64 + Sync) -> f64 {
    fill_chunks_sum_seq_below(CHUNK + 1, out, f)
}

/// [`fill_chunks_sum`] on the calling thread when `out` is shorter than
/// `min` (same chunks, same summation order, so the same result).
pub(crate) fn fill_chunks_sum_seq_below(
    min: usize,
    out: &mut [f64],
    f: impl Fn(usize, &mut [f64]) -> f64 + Sync,
) -> f64 {
    let partial: Vec<f64> = if out.len() >= min {
        out.par_chunks_mut(CHUNK)
            .enumerate()
            .map(|(c, o)| f(c * CHUNK, o))
            .collect()
    } else {
        out.chunks_mut(CHUNK)
            .enumerate()
            .map(|(c, o)| f(c * CHUNK, o))
            .collect()
    };
    partial.iter().sum()
}

/// When CG stops.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct CgSettings {
    /// Converged at `||r|| <= tolerance ||b||`.
    pub tolerance: f64,
    /// At most this many iterations.
    pub max_iterations: usize,
}

/// Why CG stopped.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The residual reached the tolerance.
    #[default]
    Converged,
    /// `max_iterations` ran without reaching it.
    IterationLimit,
    /// `stop()` turned true (a deadline, a caller gone).
    Stopped,
    /// No further progress is possible: a search direction with
    /// `p . A p <= 0` (in the null space of a semi-definite `A`, or a
    /// non-finite value), or `b = 0` with a starting point that does not
    /// solve `A x = 0`, whose relative residual is undefined.
    Breakdown,
}

/// Outcome of a CG run.
#[derive(Clone, Debug)]
pub(crate) struct CgOutcome {
    pub x: Vec<f64>,
    pub iterations: usize,
    /// `||b - A x|| / ||b||`, recomputed from scratch at the end.
    pub true_relative_residual: f64,
    pub stop: StopReason,
}

impl CgOutcome {
    #[cfg(test)]
    pub(crate) fn converged(&self) -> bool {
        self.stop == StopReason::Converged
    }
}

/// Solves `A x = b` for symmetric positive (semi-)definite `A`, from `x0`,
/// until `||r|| <= tolerance ||b||`, `max_iterations`, or the first
/// iteration where `stop()` is true (polled once an iteration; a deadline
/// or a caller that went away). The optional preconditioner
/// may be inexact (the multigrid V-cycle runs in f32), so `beta` takes the
/// flexible (Polak-Ribiere) form `r_new . (z_new - z_old) / r_old . z_old`,
/// which equals the classical one for an exact preconditioner and keeps
/// convergence when the preconditioner is slightly non-linear. Each
/// iteration makes four passes over the vectors (product and `p . Ap`;
/// the updates of `x` and `r` with `r . r` and `r . z_old`; the
/// preconditioner with `r . z`; the update of `p`): with vectors of a few
/// 10^4 entries the passes, not the arithmetic, cost the time.
pub(crate) fn conjugate_gradient(
    op: &dyn Operator,
    b: &[f64],
    x0: Vec<f64>,
    precondition: Option<&dyn Preconditioner>,
    settings: &CgSettings,
    stop: &(dyn Fn() -> bool + Sync),
) -> CgOutcome {
    let CgSettings {
        tolerance: tol,
        max_iterations: max_iter,
    } = *settings;
    let n = b.len();
    let mut x = x0;
    let b_norm = norm(b);
    if n == 0 || b_norm == 0.0 {
        return zero_rhs_outcome(op, x, b_norm);
    }
    let mut r = vec![0.0; n];
    op.apply(&x, &mut r);
    r.iter_mut().zip(b).for_each(|(ri, bi)| *ri = bi - *ri);
    let mut rr = dot(&r, &r);
    let precondition = |r: &[f64], z: &mut [f64], rr: f64| match precondition {
        Some(m) => m.precondition_dot(r, z),
        None => {
            z.copy_from_slice(r);
            rr
        }
    };
    let mut z = vec![0.0; n];
    let mut rz = precondition(&r, &mut z, rr);
    let mut p = z.clone();
    let mut ap = vec![0.0; n];
    let mut iterations = 0;
    let mut reason = StopReason::IterationLimit;
    let mut converged = rr.sqrt() <= tol * b_norm;
    while !converged && iterations < max_iter {
        if stop() {
            reason = StopReason::Stopped;
            break;
        }
        let pap = op.apply_dot(&p, &mut ap);
        if !(pap > 0.0) {
            // A direction in the null space: nothing more to gain.
            reason = StopReason::Breakdown;
            break;
        }
        let alpha = rz / pap;
        let sums = step_x_r(&mut x, &mut r, &p, &ap, &z, alpha);
        rr = sums.iter().map(|s| s.0).sum();
        let r_z_old: f64 = sums.iter().map(|s| s.1).sum();
        iterations += 1;
        converged = rr.sqrt() <= tol * b_norm;
        if converged {
            break;
        }
        let rz_new = precondition(&r, &mut z, rr);
        let beta = ((rz_new - r_z_old) / rz).max(0.0);
        rz = rz_new;
        step_p(&mut p, &z, beta);
    }
    let true_res = true_relative_residual(op, &x, b, &mut ap, b_norm);
    CgOutcome {
        x,
        iterations,
        true_relative_residual: true_res,
        stop: if converged {
            StopReason::Converged
        } else {
            reason
        },
    }
}

/// The outcome for b = 0 (or an empty system): x0 = 0 is exact for an SPD
/// A, so CG does no iteration and reports the true residual of x0.
fn zero_rhs_outcome(op: &dyn Operator, x: Vec<f64>, b_norm: f64) -> CgOutcome {
    let mut ax = vec![0.0; x.len()];
    op.apply(&x, &mut ax);
    let r = norm(&ax);
    CgOutcome {
        true_relative_residual: if b_norm == 0.0 { r } else { 0.0 },
        stop: if r == 0.0 {
            StopReason::Converged
        } else {
            StopReason::Breakdown
        },
        x,
        iterations: 0,
    }
}

/// x += alpha p and r -= alpha Ap in one pass, returning the chunks'
/// partial sums of r . r and r . z_old (summed by the caller in chunk
/// order, so the result is the same for any thread count).
fn step_x_r(
    x: &mut [f64],
    r: &mut [f64],
    p: &[f64],
    ap: &[f64],
    z: &[f64],
    alpha: f64,
) -> Vec<(f64, f64)> {
    let update = |((xs, rs), ((ps, aps), zs)): UpdateChunk| {
        let (mut rr, mut rz) = (0.0, 0.0);
        for ((xi, ri), ((pi, api), zi)) in xs
            .iter_mut()
            .zip(rs.iter_mut())
            .zip(ps.iter().zip(aps).zip(zs))
        {
            *xi += alpha * pi;
            *ri -= alpha * api;
            rr += *ri * *ri;
            rz += *ri * zi;
        }
        (rr, rz)
    };
    if x.len() >= PARALLEL_MIN {
        x.par_chunks_mut(CHUNK)
            .zip(r.par_chunks_mut(CHUNK))
            .zip(
                p.par_chunks(CHUNK)
                    .zip(ap.par_chunks(CHUNK))
                    .zip(z.par_chunks(CHUNK)),
            )
            .map(update)
            .collect()
    } else {
        x.chunks_mut(CHUNK)
            .zip(r.chunks_mut(CHUNK))
            .zip(p.chunks(CHUNK).zip(ap.chunks(CHUNK)).zip(z.chunks(CHUNK)))
            .map(update)
            .collect()
    }
}

/// p = z + beta p.
fn step_p(p: &mut [f64], z: &[f64], beta: f64) {
    if p.len() >= PARALLEL_MIN {
        p.par_iter_mut()
            .zip(z)
            .with_min_len(CHUNK)
            .for_each(|(pi, zi)| *pi = zi + beta * *pi);
    } else {
        p.iter_mut()
            .zip(z)
            .for_each(|(pi, zi)| *pi = zi + beta * *pi);
    }
}

/// |b - A x| / |b|, recomputed from x (CG's recursive residual drifts);
/// `scratch` holds A x.
fn true_relative_residual(
    op: &dyn Operator,
    x: &[f64],
    b: &[f64],
    scratch: &mut [f64],
    b_norm: f64,
) -> f64 {
    op.apply(x, scratch);
    scratch
        .iter()
        .zip(b)
        .map(|(a, b)| (b - a) * (b - a))
        .sum::<f64>()
        .sqrt()
        / b_norm
}
