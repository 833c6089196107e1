//! The bounded pool of GDC workers: CPU-heavy work after the model (GDC,
//! statistics) runs here, never on the async runtime's workers. GDC's own
//! data parallelism (rayon) runs inside this pool, so the pool's size bounds
//! the cores GDC takes from the model thread.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use tokio::sync::oneshot;

use super::metrics::Metrics;
use crate::error::{Error, Result};

pub struct GdcPool {
    pool: rayon::ThreadPool,
    busy: Arc<AtomicUsize>,
    metrics: Arc<Metrics>,
    size: usize,
}

impl GdcPool {
    pub fn new(size: usize, metrics: Arc<Metrics>) -> Result<Self> {
        let size = size.max(1);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(size)
            .thread_name(|i| format!("plpp-gdc-{i}"))
            .build()
            .map_err(|e| Error::Internal(format!("cannot start the GDC pool: {e}")))?;
        Ok(GdcPool {
            pool,
            busy: Arc::new(AtomicUsize::new(0)),
            metrics,
            size,
        })
    }

    pub fn size(&self) -> usize {
        self.size
    }

    /// Runs `f` on a pool worker and waits for it without blocking the
    /// runtime. If the caller goes away, `f` still finishes (it cannot be
    /// interrupted) but its result is dropped.
    pub async fn run<T, F>(&self, f: F) -> Result<T>
    where
        T: Send + 'static,
        F: FnOnce() -> Result<T> + Send + 'static,
    {
        let (tx, rx) = oneshot::channel();
        let busy = self.busy.clone();
        let metrics = self.metrics.clone();
        let span = tracing::Span::current();
        self.pool.spawn(move || {
            let n = busy.fetch_add(1, Ordering::AcqRel) + 1;
            metrics.gdc_busy(n);
            let out = span.in_scope(|| std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)));
            let n = busy.fetch_sub(1, Ordering::AcqRel) - 1;
            metrics.gdc_busy(n);
            let _ = tx
                .send(out.unwrap_or_else(|_| Err(Error::Internal("a GDC worker panicked".into()))));
        });
        rx.await
            .map_err(|_| Error::Internal("the GDC pool dropped the work".into()))?
    }
}
