//! The executor hyper spawns each HTTP/2 stream on, made so that the
//! server can reset one stream from outside (the write timeout): hyper
//! offers no handle for that. Each stream's task carries a
//! [`StreamCancel`] in a task-local, which the request's tracking picks
//! up when its service future first runs (inside that task); cancelling
//! it drops the stream's task, and h2 answers a dropped, unfinished
//! stream with RST_STREAM (CANCEL), freeing what the stream held.

use std::future::Future;
use std::sync::Arc;

use tokio::sync::Notify;

tokio::task_local! {
    static STREAM: StreamCancel;
}

/// Cancels one spawned stream task.
#[derive(Clone, Default)]
pub(crate) struct StreamCancel(Arc<Notify>);

impl StreamCancel {
    pub(crate) fn cancel(&self) {
        // A stored permit: a cancel before the task waits is not lost.
        self.0.notify_one();
    }

    async fn cancelled(&self) {
        self.0.notified().await;
    }

    /// The cancel handle of the stream task running this code, if any
    /// (none on HTTP/1, whose requests run in the connection's task).
    pub(crate) fn current() -> Option<StreamCancel> {
        STREAM.try_with(Clone::clone).ok()
    }
}

/// Spawns on tokio, each task cancellable through [`StreamCancel`].
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct StreamExec;

impl<F> hyper::rt::Executor<F> for StreamExec
where
    F: Future + Send + 'static,
    F::Output: Send + 'static,
{
    fn execute(&self, fut: F) {
        let cancel = StreamCancel::default();
        let task = cancel.clone();
        tokio::spawn(STREAM.scope(cancel, async move {
            tokio::select! {
                _ = fut => {}
                _ = task.cancelled() => {}
            }
        }));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hyper::rt::Executor;

    #[tokio::test]
    async fn a_cancelled_task_is_dropped_and_sees_its_handle() {
        let (tx, rx) = tokio::sync::oneshot::channel();
        let (dropped_tx, dropped_rx) = tokio::sync::oneshot::channel::<()>();
        StreamExec.execute(async move {
            let _guard = dropped_tx;
            let _ = tx.send(StreamCancel::current().expect("a handle inside the task"));
            std::future::pending::<()>().await;
        });
        assert!(StreamCancel::current().is_none());
        let cancel = rx.await.unwrap();
        cancel.cancel();
        // The task's future, and the sender it owns, are dropped.
        assert!(dropped_rx.await.is_err());
    }
}
