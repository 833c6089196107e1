//! The bounded pool of GDC workers: CPU-heavy work after the model (GDC,
//! statistics) runs here, never on the async runtime's workers. GDC's own
//! data parallelism (rayon) runs inside this pool, so the pool's size bounds
//! the cores GDC takes from the model thread.
//!
//! Admission: at most `capacity` requests hold a GDC place at once (waiting
//! for a worker or on one). A request takes its place with [`GdcPool::admit`]
//! before it is decoded (a given depth map) or when the model has answered
//! (a model run), and keeps it until its GDC and statistics are done; with
//! no place left it is refused at once (`Overloaded`: 429 /
//! RESOURCE_EXHAUSTED), so memory for waiting corrections is bounded by
//! `capacity` requests. Admitted requests then take turns on the workers
//! in arrival order (`GdcPool::turns`).

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use tokio::sync::{oneshot, OwnedSemaphorePermit, Semaphore};

use super::metrics::Metrics;
use crate::error::{Error, Result};

pub struct GdcPool {
    pool: rayon::ThreadPool,
    busy: Arc<AtomicUsize>,
    /// Work handed to the pool and not yet started.
    waiting: Arc<AtomicUsize>,
    /// Per worker: when its current work started (`None`: idle).
    started: Arc<Mutex<Vec<Option<Instant>>>>,
    places: Arc<Semaphore>,
    /// Turns on the pool, one per worker, taken in arrival order (tokio's
    /// semaphore is fair) before a request's work is handed to rayon.
    /// Without them every waiting request sits in rayon's queue, and a
    /// worker waiting inside GDC's own parallel work (a `join`) steals a
    /// whole other request from it and must finish that first: requests
    /// then finish out of order and the latency tail grows with the load.
    /// With one turn per worker rayon's queue holds no whole request to
    /// steal, so requests start in arrival order and none waits for another.
    turns: Arc<Semaphore>,
    capacity: usize,
    metrics: Arc<Metrics>,
    size: usize,
}

/// One request counted in [`GdcPool::waiting`] while alive.
struct Waiting(Arc<AtomicUsize>);

impl Waiting {
    fn new(count: &Arc<AtomicUsize>) -> Waiting {
        count.fetch_add(1, Ordering::AcqRel);
        Waiting(count.clone())
    }
}

impl Drop for Waiting {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::AcqRel);
    }
}

/// A request's place in the GDC stage; released when dropped.
pub struct GdcPlace(#[allow(dead_code)] OwnedSemaphorePermit);

impl GdcPool {
    /// `size` workers, `capacity` places (both at least 1).
    pub fn new(size: usize, capacity: usize, metrics: Arc<Metrics>) -> Result<Self> {
        let size = size.max(1);
        let capacity = capacity.max(1);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(size)
            .thread_name(|i| format!("plpp-gdc-{i}"))
            .build()
            .map_err(|e| Error::Internal(format!("cannot start the GDC pool: {e}")))?;
        Ok(GdcPool {
            pool,
            busy: Arc::new(AtomicUsize::new(0)),
            waiting: Arc::new(AtomicUsize::new(0)),
            started: Arc::new(Mutex::new(vec![None; size])),
            places: Arc::new(Semaphore::new(capacity)),
            turns: Arc::new(Semaphore::new(size)),
            capacity,
            metrics,
            size,
        })
    }

    pub fn size(&self) -> usize {
        self.size
    }

    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// True when work waits and every worker has been on its current work
    /// for longer than `bound`: nothing is moving, and a request now would
    /// wait at least that long (readiness turns false).
    pub fn stalled(&self, bound: Duration) -> bool {
        if self.waiting.load(Ordering::Acquire) == 0 {
            return false;
        }
        let started = self.started.lock().unwrap_or_else(|e| e.into_inner());
        started
            .iter()
            .all(|s| s.is_some_and(|t| t.elapsed() > bound))
    }

    /// Refuses early, before a request is read, when no place is free
    /// (`admit` decides: this only saves the reading).
    pub fn check_capacity(&self) -> Result<()> {
        if self.places.available_permits() == 0 {
            return Err(self.overloaded());
        }
        Ok(())
    }

    /// Takes a place in the GDC stage, or refuses at once.
    pub fn admit(&self) -> Result<GdcPlace> {
        match self.places.clone().try_acquire_owned() {
            Ok(p) => Ok(GdcPlace(p)),
            Err(_) => Err(self.overloaded()),
        }
    }

    fn overloaded(&self) -> Error {
        self.metrics.dropped("gdc_full");
        Error::Overloaded(format!(
            "{} requests already wait for or run GDC",
            self.capacity
        ))
    }

    /// Runs `f` on a pool worker and waits for it without blocking the
    /// runtime. The pool does not interrupt `f`: if the caller goes away,
    /// `f` runs until it returns and its result is dropped, so a long `f`
    /// should poll a stop flag itself (the engine's GDC does, set when the
    /// waiting future is dropped or the deadline passes).
    pub async fn run<T, F>(&self, f: F) -> Result<T>
    where
        T: Send + 'static,
        F: FnOnce() -> Result<T> + Send + 'static,
    {
        let (tx, rx) = oneshot::channel();
        let busy = self.busy.clone();
        let started = self.started.clone();
        let metrics = self.metrics.clone();
        let span = tracing::Span::current();
        // Counted as waiting from here until its work starts; the count
        // goes with the guard, so a caller that goes away while waiting
        // for its turn (this future dropped) is uncounted too.
        let waiting = Waiting::new(&self.waiting);
        let turn = self
            .turns
            .clone()
            .acquire_owned()
            .await
            .map_err(|_| Error::Internal("the GDC pool is closed".into()))?;
        self.pool.spawn(move || {
            let _turn = turn;
            let worker = rayon::current_thread_index();
            let mark = |at: Option<Instant>| {
                if let Some(w) = worker {
                    let mut s = started.lock().unwrap_or_else(|e| e.into_inner());
                    if let Some(slot) = s.get_mut(w) {
                        *slot = at;
                    }
                }
            };
            mark(Some(Instant::now()));
            drop(waiting);
            let n = busy.fetch_add(1, Ordering::AcqRel) + 1;
            metrics.gdc_busy(n);
            let out = span.in_scope(|| std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)));
            let n = busy.fetch_sub(1, Ordering::AcqRel) - 1;
            metrics.gdc_busy(n);
            mark(None);
            let _ = tx
                .send(out.unwrap_or_else(|_| Err(Error::Internal("a GDC worker panicked".into()))));
        });
        rx.await
            .map_err(|_| Error::Internal("the GDC pool dropped the work".into()))?
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_panicking_job_fails_alone_and_the_pool_keeps_its_workers() {
        let pool = GdcPool::new(2, 8, Arc::new(Metrics::new())).unwrap();
        let e = pool
            .run(|| -> Result<()> { panic!("injected GDC fault") })
            .await
            .unwrap_err();
        assert!(matches!(e, Error::Internal(_)), "{e}");
        // Both workers still run work, at the same time.
        let barrier = Arc::new(std::sync::Barrier::new(2));
        let jobs: Vec<_> = (0..2)
            .map(|i| {
                let b = barrier.clone();
                pool.run(move || {
                    b.wait();
                    Ok(i)
                })
            })
            .collect();
        let done = tokio::time::timeout(
            std::time::Duration::from_secs(10),
            futures_util::future::join_all(jobs),
        )
        .await
        .expect("two workers ran side by side");
        let values: Vec<usize> = done.into_iter().map(|r| r.unwrap()).collect();
        assert_eq!(values, [0, 1]);
    }

    // A caller that goes away while waiting for its turn must not stay
    // counted as waiting: with the only worker busy, that count alone made
    // `stalled` report a stall (and readiness turn false) with nothing
    // waiting.
    #[tokio::test]
    async fn a_caller_gone_while_waiting_is_not_counted_as_waiting() {
        let pool = Arc::new(GdcPool::new(1, 8, Arc::new(Metrics::new())).unwrap());
        let (started_tx, started_rx) = oneshot::channel();
        let (release_tx, release_rx) = std::sync::mpsc::channel::<()>();
        let busy = tokio::spawn({
            let pool = pool.clone();
            async move {
                pool.run(move || {
                    let _ = started_tx.send(());
                    let _ = release_rx.recv();
                    Ok(())
                })
                .await
            }
        });
        started_rx.await.unwrap();
        // A second request waits for the only turn, then its caller goes.
        let waited = tokio::time::timeout(Duration::from_millis(50), pool.run(|| Ok(()))).await;
        assert!(waited.is_err(), "the second request had to wait");
        assert_eq!(pool.waiting.load(Ordering::Acquire), 0);
        assert!(
            !pool.stalled(Duration::ZERO),
            "a stall reported with nothing waiting"
        );
        release_tx.send(()).unwrap();
        busy.await.unwrap().unwrap();
    }

    // GDC's own parallel work (rayon::join) inside a request must not pick
    // up another whole request: at most `size` requests are ever between
    // their start and their end, however many wait.
    #[tokio::test]
    async fn a_worker_waiting_inside_a_request_never_starts_another() {
        let pool = GdcPool::new(2, 64, Arc::new(Metrics::new())).unwrap();
        let open = Arc::new(AtomicUsize::new(0));
        let most = Arc::new(AtomicUsize::new(0));
        let jobs: Vec<_> = (0..48)
            .map(|i| {
                let (open, most) = (open.clone(), most.clone());
                pool.run(move || {
                    let now = open.fetch_add(1, Ordering::AcqRel) + 1;
                    most.fetch_max(now, Ordering::AcqRel);
                    let nap = |ms| std::thread::sleep(Duration::from_millis(ms));
                    rayon::join(|| nap(1), || nap(3));
                    open.fetch_sub(1, Ordering::AcqRel);
                    Ok(i)
                })
            })
            .collect();
        let done = futures_util::future::join_all(jobs).await;
        assert!(done.iter().all(|r| r.is_ok()));
        assert!(
            most.load(Ordering::Acquire) <= 2,
            "{} requests open at once on 2 workers",
            most.load(Ordering::Acquire)
        );
    }
}
