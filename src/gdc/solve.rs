//! Step 2 solvers: (preconditioned) conjugate gradients with sums in a
//! fixed chunk order, so results are bit-identical for any thread count.

use std::cell::Cell;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rayon::prelude::*;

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
/// ([`with_standby_helper`]) that takes posted work at once, so passes are
/// split from here on. The chunks and their summation order are the same
/// either way.
pub const PARALLEL_MIN: usize = 8_192;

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

/// A symmetric positive (semi-)definite operator `out = A x`.
pub trait Operator: Sync {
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
pub trait Preconditioner: Sync {
    /// `z = M^-1 r`, returning `r . z` summed as [`dot`] sums it.
    fn precondition_dot(&self, r: &[f64], z: &mut [f64]) -> f64;
}

/// Fills `out` by fixed chunks of `CHUNK` entries, in parallel when
/// there are several: `f(first index, chunk)` writes one chunk and returns
/// a partial sum, and the partials are added in chunk order, so the total
/// (like [`dot`]'s) does not depend on the thread count.
pub fn fill_chunks_sum(out: &mut [f64], f: impl Fn(usize, &mut [f64]) -> f64 + Sync) -> f64 {
    fill_chunks_sum_seq_below(CHUNK + 1, out, f)
}

/// [`fill_chunks_sum`] on the calling thread when `out` is shorter than
/// `min` (same chunks, same summation order, so the same result).
pub fn fill_chunks_sum_seq_below(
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

/// Runs `f` while another thread of the pool, if one is free, stands by
/// to take the parallel halves `f` posts the moment they appear.
///
/// CG posts a parallel product every iteration and runs sequential vector
/// work in between, long enough for an idle rayon worker to go to sleep;
/// waking it costs more than the half product it would take. The helper task instead
/// polls the pool with `rayon::yield_now` until `f` returns. It only ever
/// runs pool work, so results are unchanged.
///
/// The helper must never hold up a thread that other work waits on: when
/// several corrections share a pool (the service), a thread waiting inside
/// one of them may steal another's helper, and two such threads could each
/// spin in the other's helper forever. So the helper gives up at once on a
/// thread that is running a `with_standby_helper` body itself, and on any
/// thread after 2 ms (`HELPER_IDLE`) without finding work (a deadlock of that
/// kind leaves no work to find). When no thread takes the helper, `join`
/// runs it after `f`, and it returns at once.
pub fn with_standby_helper<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    if rayon::current_num_threads() < 2 {
        return f();
    }
    let done = AtomicBool::new(false);
    let (out, ()) = rayon::join(
        || {
            let out = {
                let _body = RunningBody::enter();
                f()
            };
            done.store(true, Ordering::Release);
            out
        },
        || {
            if RUNNING_BODY.with(|d| d.get()) > 0 {
                return;
            }
            let mut idle_since = Instant::now();
            while !done.load(Ordering::Acquire) {
                if rayon::yield_now() == Some(rayon::Yield::Executed) {
                    idle_since = Instant::now();
                } else if idle_since.elapsed() > HELPER_IDLE {
                    return;
                } else {
                    std::hint::spin_loop();
                }
            }
        },
    );
    out
}

/// How long a standby helper polls without finding work before it leaves:
/// longer than any sequential stretch of a solve (a CG iteration is well
/// under it), short enough that a helper stolen where it cannot help costs
/// little.
const HELPER_IDLE: Duration = Duration::from_millis(2);

thread_local! {
    /// `with_standby_helper` bodies running on this thread.
    static RUNNING_BODY: Cell<u32> = const { Cell::new(0) };
}

/// Counts a body in [`RUNNING_BODY`] while alive (also when `f` panics).
struct RunningBody;

impl RunningBody {
    fn enter() -> RunningBody {
        RUNNING_BODY.with(|d| d.set(d.get() + 1));
        RunningBody
    }
}

impl Drop for RunningBody {
    fn drop(&mut self) {
        RUNNING_BODY.with(|d| d.set(d.get() - 1));
    }
}

/// Outcome of a CG run.
#[derive(Clone, Debug)]
pub struct CgOutcome {
    pub x: Vec<f64>,
    pub iterations: usize,
    /// `||b - A x|| / ||b||`, recomputed from scratch at the end.
    pub true_relative_residual: f64,
    pub converged: bool,
}

/// Solves `A x = b` for symmetric positive (semi-)definite `A`, from `x0`,
/// until `||r|| <= tol ||b||` or `max_iter`. The optional preconditioner
/// may be inexact (the multigrid V-cycle runs in f32), so `beta` takes the
/// flexible (Polak-Ribiere) form `r_new . (z_new - z_old) / r_old . z_old`,
/// which equals the classical one for an exact preconditioner and keeps
/// convergence when the preconditioner is slightly non-linear. Each
/// iteration makes four passes over the vectors (product and `p . Ap`;
/// the updates of `x` and `r` with `r . r` and `r . z_old`; the
/// preconditioner with `r . z`; the update of `p`): with vectors of a few
/// 10^4 entries the passes, not the arithmetic, cost the time.
pub fn conjugate_gradient(
    op: &dyn Operator,
    b: &[f64],
    x0: Vec<f64>,
    precondition: Option<&dyn Preconditioner>,
    tol: f64,
    max_iter: usize,
) -> CgOutcome {
    conjugate_gradient_until(op, b, x0, precondition, tol, max_iter, &|| false)
}

/// [`conjugate_gradient`] that also ends, unconverged, at the first
/// iteration where `stop()` is true (polled once an iteration; a deadline
/// or a caller that went away).
pub fn conjugate_gradient_until(
    op: &dyn Operator,
    b: &[f64],
    x0: Vec<f64>,
    precondition: Option<&dyn Preconditioner>,
    tol: f64,
    max_iter: usize,
    stop: &(dyn Fn() -> bool + Sync),
) -> CgOutcome {
    let n = b.len();
    let mut x = x0;
    let b_norm = norm(b);
    if n == 0 || b_norm == 0.0 {
        // b = 0: x0 = 0 is exact for SPD A; report the true residual of x0.
        let mut ax = vec![0.0; n];
        op.apply(&x, &mut ax);
        let r = norm(&ax);
        return CgOutcome {
            true_relative_residual: if b_norm == 0.0 { r } else { 0.0 },
            converged: r == 0.0,
            x,
            iterations: 0,
        };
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
    let mut converged = rr.sqrt() <= tol * b_norm;
    while !converged && iterations < max_iter {
        if stop() {
            break;
        }
        let pap = op.apply_dot(&p, &mut ap);
        if !(pap > 0.0) {
            break; // direction in the null space: nothing more to gain
        }
        let alpha = rz / pap;
        // x += alpha p and r -= alpha Ap, with r . r and r . z_old.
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
        let sums: Vec<(f64, f64)> = if n >= PARALLEL_MIN {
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
        };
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
        if n >= PARALLEL_MIN {
            p.par_iter_mut()
                .zip(&z)
                .with_min_len(CHUNK)
                .for_each(|(pi, zi)| *pi = zi + beta * *pi);
        } else {
            p.iter_mut()
                .zip(&z)
                .for_each(|(pi, zi)| *pi = zi + beta * *pi);
        }
    }
    op.apply(&x, &mut ap);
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc;
    use std::time::Duration;

    /// A body that posts many short parallel sums, as CG does.
    fn body(seed: u64) -> f64 {
        let v: Vec<f64> = (0..20_000)
            .map(|i| ((i as u64 * seed) % 97) as f64)
            .collect();
        let mut out = vec![0.0; v.len()];
        (0..50)
            .map(|r| {
                fill_chunks_sum_seq_below(1, &mut out, |s, o| {
                    o.iter_mut()
                        .enumerate()
                        .map(|(i, x)| {
                            *x = v[s + i] * r as f64;
                            *x
                        })
                        .sum()
                })
            })
            .sum()
    }

    #[test]
    fn standby_helper_returns_the_body_result() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let expect = body(7);
        assert_eq!(pool.install(|| with_standby_helper(|| body(7))), expect);
        let single = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        assert_eq!(single.install(|| with_standby_helper(|| body(7))), expect);
    }

    #[test]
    fn concurrent_bodies_in_one_pool_all_finish() {
        // The service runs several corrections in one pool: threads
        // waiting inside one may steal another's helper. Every body must
        // still finish (a watchdog turns a hang into a failure).
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(2)
                .build()
                .unwrap();
            let results: Vec<f64> = pool.install(|| {
                use rayon::prelude::*;
                (1..=48u64)
                    .into_par_iter()
                    .map(|s| with_standby_helper(|| with_standby_helper(|| body(s))))
                    .collect()
            });
            let _ = tx.send(results);
        });
        let results = rx
            .recv_timeout(Duration::from_secs(60))
            .expect("bodies sharing a pool did not finish within 60 s");
        for (s, r) in (1..=48u64).zip(results) {
            assert_eq!(r, body(s));
        }
    }
}
