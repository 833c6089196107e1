//! The queue in front of the one model session, and the thread that owns it.
//!
//! Requests go into a bounded channel; the model thread takes the first one
//! waiting, then up to `max_batch_size - 1` more, waiting at most
//! `max_queue_delay` after the first for them, and runs them as one batch
//! (images of different sizes are padded to one size). The session runs on
//! this thread, never on the async runtime.
//!
//! Before a batch runs, a request whose caller has gone (its reply channel
//! closed: cancelled call) is removed, and one whose deadline has passed is
//! answered `DeadlineExceeded` without running. `capacity` bounds how many
//! requests hold a place in the model stage: a place ([`ModelPlace`], one
//! permit of a semaphore of that size) is taken with [`Batcher::reserve`]
//! before the request's body is read or decoded, rides with the queued job
//! and is released when the model thread takes the job into a batch; with
//! no place left `reserve` refuses at once. So the requests between
//! admission and the model (reading, decoding, queued) are at most
//! `capacity`, and so are the decoded pairs they hold.

use std::sync::mpsc::{self, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::{oneshot, watch, OwnedSemaphorePermit, Semaphore};
use tracing::{debug, info_span, warn};

use super::metrics::Metrics;
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::rgb::RgbImage;
use crate::stereo::{BackendInfo, ModelInfo, StereoBackend, StereoPair};

/// Batching settings.
#[derive(Clone, Copy, Debug)]
pub struct BatchSettings {
    pub max_batch_size: usize,
    pub max_queue_delay: Duration,
    pub capacity: usize,
}

/// What the model thread returns for one request.
#[derive(Debug)]
pub struct ModelOutput {
    pub depth: DepthMap,
    /// The network's disparity spread (px), from a model of contract 2.
    pub disparity_std: Option<DepthMap>,
    pub queue: Duration,
    pub model: Duration,
    pub batch_size: usize,
}

struct QueuedPair {
    left: Arc<RgbImage>,
    right: Arc<RgbImage>,
    fb: f32,
    deadline: Option<Instant>,
    enqueued: Instant,
    reply: oneshot::Sender<Result<ModelOutput>>,
    span: tracing::Span,
    /// The job's place in the queue; released when a batch takes it.
    permit: Option<ModelPlace>,
}

/// A request's place in the model stage, from its admission until the
/// model thread takes it into a batch (or the place is dropped: refused,
/// cancelled, failed to decode); `plpp_queue_depth` follows it.
pub struct ModelPlace {
    permit: Option<OwnedSemaphorePermit>,
    permits: Arc<Semaphore>,
    capacity: usize,
    metrics: Arc<Metrics>,
}

impl Drop for ModelPlace {
    fn drop(&mut self) {
        drop(self.permit.take());
        self.metrics
            .queue_depth(self.capacity - self.permits.available_permits());
    }
}

/// The submitting side; cheap to clone. The model thread ends (after
/// finishing what is queued) when the last clone is dropped.
#[derive(Clone)]
pub struct Batcher {
    tx: SyncSender<QueuedPair>,
    permits: Arc<Semaphore>,
    ready: watch::Receiver<bool>,
    info: Arc<ModelInfo>,
    backend: Arc<BackendInfo>,
    settings: BatchSettings,
    metrics: Arc<Metrics>,
}

impl Batcher {
    /// Starts the model thread, which owns `model`. With `warmup`, one
    /// model-size batch runs first (the first run of a session is slow:
    /// allocations, kernel choices); readiness turns true after it.
    pub fn start(
        model: Box<dyn StereoBackend>,
        settings: BatchSettings,
        warmup: bool,
        metrics: Arc<Metrics>,
    ) -> Result<(Batcher, std::thread::JoinHandle<()>)> {
        let settings = BatchSettings {
            max_batch_size: settings.max_batch_size.max(1),
            capacity: settings.capacity.max(1),
            ..settings
        };
        // The channel holds at most `capacity` jobs because every job holds
        // one of `capacity` permits while it is in the channel.
        let (tx, rx) = mpsc::sync_channel(settings.capacity);
        let (ready_tx, ready) = watch::channel(false);
        let batcher = Batcher {
            tx,
            permits: Arc::new(Semaphore::new(settings.capacity)),
            ready,
            info: Arc::new(model.info().clone()),
            backend: Arc::new(model.backend().clone()),
            settings,
            metrics,
        };
        let worker = Worker {
            model,
            settings,
            metrics: batcher.metrics.clone(),
        };
        // Publish the gauges at zero, so that a scrape before the first
        // request shows them.
        batcher.metrics.publish_zeros();
        let handle = std::thread::Builder::new()
            .name("plpp-model".into())
            .spawn(move || worker.run(rx, warmup, ready_tx))
            .map_err(|e| Error::Internal(format!("cannot start the model thread: {e}")))?;
        Ok((batcher, handle))
    }

    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    pub fn backend(&self) -> &BackendInfo {
        &self.backend
    }

    pub fn settings(&self) -> BatchSettings {
        self.settings
    }

    /// Model loaded and warmed up.
    pub fn is_ready(&self) -> bool {
        *self.ready.borrow()
    }

    /// Turns true once, when the model thread is ready.
    pub fn readiness(&self) -> watch::Receiver<bool> {
        self.ready.clone()
    }

    /// Requests waiting for the model.
    pub fn pending(&self) -> usize {
        self.settings.capacity - self.permits.available_permits()
    }

    /// Takes a place in the model stage, or refuses at once (`Overloaded`,
    /// counted as `queue_full`) when `capacity` requests hold one.
    pub fn reserve(&self) -> Result<ModelPlace> {
        let Ok(permit) = self.permits.clone().try_acquire_owned() else {
            self.metrics.dropped("queue_full");
            return Err(self.overloaded());
        };
        self.metrics.queue_depth(self.pending());
        Ok(ModelPlace {
            permit: Some(permit),
            permits: self.permits.clone(),
            capacity: self.settings.capacity,
            metrics: self.metrics.clone(),
        })
    }

    fn overloaded(&self) -> Error {
        Error::Overloaded(format!(
            "{} requests already wait for the model",
            self.settings.capacity
        ))
    }

    /// Queues one pair in the place taken for it and waits for its depth.
    pub async fn submit(
        &self,
        place: ModelPlace,
        left: Arc<RgbImage>,
        right: Arc<RgbImage>,
        fb: f32,
        deadline: Option<Instant>,
    ) -> Result<ModelOutput> {
        // Size problems are the caller's: find them before batching, where
        // one bad image would fail the whole batch.
        crate::rgb::check_pair(&left, &right)?;
        self.info.padded_size(&[(left.width, left.height)])?;
        let (reply, rx) = oneshot::channel();
        let job = QueuedPair {
            left,
            right,
            fb,
            deadline,
            enqueued: Instant::now(),
            reply,
            span: tracing::Span::current(),
            permit: Some(place),
        };
        if let Err(e) = self.tx.try_send(job) {
            return Err(match e {
                // Cannot happen while each queued job holds a permit.
                TrySendError::Full(_) => self.overloaded(),
                TrySendError::Disconnected(_) => {
                    Error::Internal("the model thread has stopped".into())
                }
            });
        }
        rx.await
            .map_err(|_| Error::Internal("the model thread dropped the request".into()))?
    }
}

struct Worker {
    model: Box<dyn StereoBackend>,
    settings: BatchSettings,
    metrics: Arc<Metrics>,
}

impl Worker {
    fn run(mut self, rx: mpsc::Receiver<QueuedPair>, warmup: bool, ready: watch::Sender<bool>) {
        if warmup {
            let info = self.model.info().clone();
            let blank = RgbImage {
                width: info.input_width,
                height: info.input_height,
                data: vec![0; info.input_width * info.input_height * 3],
            };
            let t0 = Instant::now();
            let pair = StereoPair {
                left: &blank,
                right: &blank,
                fb: 380.0,
            };
            match self.model.infer(&[pair]) {
                Ok(_) => tracing::info!(seconds = t0.elapsed().as_secs_f64(), "model warmed up"),
                Err(e) => warn!(error = %e, "model warm-up failed"),
            }
        }
        ready.send_replace(true);
        // recv fails only when every Batcher is gone and the queue is empty:
        // queued work is always finished first (graceful shutdown drains).
        while let Ok(first) = rx.recv() {
            let mut batch = vec![first];
            let until = Instant::now() + self.settings.max_queue_delay;
            while batch.len() < self.settings.max_batch_size {
                let left = until.saturating_duration_since(Instant::now());
                match rx.recv_timeout(left) {
                    Ok(job) => batch.push(job),
                    Err(RecvTimeoutError::Timeout) | Err(RecvTimeoutError::Disconnected) => break,
                }
            }
            for job in &mut batch {
                drop(job.permit.take());
            }
            self.run_batch(batch);
        }
        debug!("model thread: queue closed, exiting");
    }

    fn run_batch(&mut self, batch: Vec<QueuedPair>) {
        let now = Instant::now();
        let mut live = Vec::with_capacity(batch.len());
        for job in batch {
            if job.deadline.is_some_and(|d| d <= now) {
                self.metrics.dropped("deadline");
                let waited = now - job.enqueued;
                let _ = job.reply.send(Err(Error::DeadlineExceeded(format!(
                    "deadline passed after {:.0} ms in the queue, before the model ran",
                    waited.as_secs_f64() * 1e3
                ))));
            } else if job.reply.is_closed() {
                self.metrics.dropped("cancelled");
                job.span
                    .in_scope(|| debug!("cancelled while queued: not run"));
            } else {
                live.push(job);
            }
        }
        if live.is_empty() {
            return;
        }
        let n = live.len();
        let span = info_span!("model_batch", n);
        let _g = span.enter();
        self.metrics.batch_size(n);
        let pairs: Vec<StereoPair<'_>> = live
            .iter()
            .map(|j| StereoPair {
                left: &j.left,
                right: &j.right,
                fb: j.fb,
            })
            .collect();
        let t0 = Instant::now();
        // Stop the run once nobody waits for any of its results: every
        // request's deadline passed or its caller went away.
        let abandoned = || {
            let now = Instant::now();
            live.iter()
                .all(|j| j.reply.is_closed() || j.deadline.is_some_and(|d| d <= now))
        };
        let result = self.model.infer_outputs(&pairs, &abandoned);
        let model = t0.elapsed();
        self.metrics
            .model_run(&self.model.backend().backend, model.as_secs_f64());
        match result {
            Ok(outputs) => {
                for (job, out) in live.into_iter().zip(outputs) {
                    let queue = t0 - job.enqueued;
                    let _ = job.reply.send(Ok(ModelOutput {
                        depth: out.depth,
                        disparity_std: out.disparity_std,
                        queue,
                        model,
                        batch_size: n,
                    }));
                }
            }
            Err(Error::DeadlineExceeded(msg)) => {
                self.metrics.dropped("abandoned_run");
                debug!(%msg, "model batch stopped: nobody waits for it");
                for job in live {
                    let _ = job.reply.send(Err(Error::DeadlineExceeded(msg.clone())));
                }
            }
            Err(e) => {
                warn!(error = %e, "model batch failed");
                let msg = e.to_string();
                for job in live {
                    let _ = job.reply.send(Err(Error::Model(msg.clone())));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::Ordering;

    use super::*;
    use crate::stereo::backend::tests::{Minimal, STD};

    /// The service's path to a backend (warm-up through `infer`, batches
    /// through `infer_outputs`) hands a new backend's spread maps on.
    #[tokio::test]
    async fn a_minimal_backend_serves_its_spread_through_the_batcher() {
        let model = Minimal::new();
        let runs = model.runs.clone();
        let settings = BatchSettings {
            max_batch_size: 2,
            max_queue_delay: Duration::ZERO,
            capacity: 4,
        };
        let metrics = Arc::new(Metrics::new());
        let (batcher, thread) = Batcher::start(Box::new(model), settings, true, metrics).unwrap();
        assert_eq!(batcher.info().name, "minimal");
        let image = Arc::new(RgbImage {
            width: 8,
            height: 4,
            data: vec![0; 8 * 4 * 3],
        });
        let place = batcher.reserve().unwrap();
        let out = batcher
            .submit(place, image.clone(), image, 400.0, None)
            .await
            .unwrap();
        let std = out.disparity_std.expect("the spread map");
        assert_eq!((std.width, std.height), (8, 4));
        assert!(std.data.iter().all(|&v| v == STD));
        drop(batcher);
        thread.join().unwrap();
        // The warm-up and the request.
        assert_eq!(runs.load(Ordering::Acquire), 2);
    }
}
