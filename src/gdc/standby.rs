//! A standby helper for a correction's parallel work.
//!
//! CG posts a parallel product every iteration and runs sequential vector
//! work in between, long enough for an idle rayon worker to go to sleep;
//! waking it costs more than the half product it would take. So a
//! correction runs inside [`with_standby_helper`]: a second task, joined
//! with the body, polls the pool with `rayon::yield_now` until the body
//! returns, and takes posted work the moment it appears. It only ever runs
//! pool work, so results are unchanged.
//!
//! # Liveness
//!
//! The helper must never hold up a thread that other work waits on. When
//! several corrections share a pool (the service), a thread waiting inside
//! one of them may steal another correction's helper task; two such
//! threads could then each spin in the other's helper forever, each
//! waiting for a body that only the other could finish. Two rules exclude
//! that:
//!
//! 1. A helper gives up at once on a thread that is itself running a
//!    `with_standby_helper` body (`RUNNING_BODY` counts them per thread):
//!    such a thread is needed by its own body, so it never spins for
//!    another.
//! 2. On any thread, a helper leaves after `HELPER_IDLE` without finding
//!    work. A cycle of threads waiting on each other's bodies posts no
//!    work, so every helper in it leaves within `HELPER_IDLE`, and the
//!    bodies go on.
//!
//! A helper that no thread steals is run by `join` after the body has
//! returned (`done` is set), and returns at once. So every call returns
//! once its body does, whatever the pool's other work.

use std::cell::Cell;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Runs `f` while another thread of the pool, if one is free, stands by
/// to take the parallel halves `f` posts the moment they appear (see the
/// module documentation for why this always returns once `f` does).
pub(crate) fn with_standby_helper<R: Send>(f: impl FnOnce() -> R + Send) -> R {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gdc::solve::fill_chunks_sum_seq_below;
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
