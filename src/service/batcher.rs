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
//! requests wait (collected or not); beyond it `submit` refuses at once.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::oneshot;
use tracing::{debug, info_span, warn};

use super::metrics::Metrics;
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::rgb::RgbImage;
use crate::stereo::{ModelInfo, StereoModel, StereoPair};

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
    pub queue: Duration,
    pub model: Duration,
    pub batch_size: usize,
}

struct Job {
    left: Arc<RgbImage>,
    right: Arc<RgbImage>,
    fb: f32,
    deadline: Option<Instant>,
    enqueued: Instant,
    reply: oneshot::Sender<Result<ModelOutput>>,
    span: tracing::Span,
}

/// The submitting side; cheap to clone. The model thread ends (after
/// finishing what is queued) when the last clone is dropped.
#[derive(Clone)]
pub struct Batcher {
    tx: SyncSender<Job>,
    pending: Arc<AtomicUsize>,
    ready: Arc<AtomicBool>,
    info: Arc<ModelInfo>,
    settings: BatchSettings,
    metrics: Arc<Metrics>,
}

impl Batcher {
    /// Starts the model thread. With `warmup`, one model-size batch runs
    /// first (the first run of a session is slow: allocations, kernel
    /// choices); `is_ready` turns true after it.
    pub fn start(
        model: StereoModel,
        settings: BatchSettings,
        warmup: bool,
        metrics: Arc<Metrics>,
    ) -> Result<(Batcher, std::thread::JoinHandle<()>)> {
        let settings = BatchSettings {
            max_batch_size: settings.max_batch_size.max(1),
            capacity: settings.capacity.max(1),
            ..settings
        };
        let (tx, rx) = mpsc::sync_channel(settings.capacity);
        let batcher = Batcher {
            tx,
            pending: Arc::new(AtomicUsize::new(0)),
            ready: Arc::new(AtomicBool::new(false)),
            info: Arc::new(model.info().clone()),
            settings,
            metrics,
        };
        let worker = Worker {
            model,
            settings,
            pending: batcher.pending.clone(),
            metrics: batcher.metrics.clone(),
        };
        // Publish the gauges at zero, so that a scrape before the first
        // request shows them.
        batcher.metrics.queue_depth(0);
        batcher.metrics.gdc_busy(0);
        let ready = batcher.ready.clone();
        let handle = std::thread::Builder::new()
            .name("plpp-model".into())
            .spawn(move || worker.run(rx, warmup, ready))
            .map_err(|e| Error::Model(format!("cannot start the model thread: {e}")))?;
        Ok((batcher, handle))
    }

    pub fn info(&self) -> &ModelInfo {
        &self.info
    }

    pub fn settings(&self) -> BatchSettings {
        self.settings
    }

    /// Model loaded and warmed up.
    pub fn is_ready(&self) -> bool {
        self.ready.load(Ordering::Acquire)
    }

    /// Requests waiting for the model.
    pub fn pending(&self) -> usize {
        self.pending.load(Ordering::Acquire)
    }

    /// Refuses early, before a request is decoded, when the queue is full
    /// (`submit` checks again: this is only to save the decoding work).
    pub fn check_capacity(&self) -> Result<()> {
        if self.pending() >= self.settings.capacity {
            self.metrics.dropped("queue_full");
            return Err(Error::Overloaded(format!(
                "{} requests already wait for the model",
                self.settings.capacity
            )));
        }
        Ok(())
    }

    /// Queues one pair and waits for its depth. Refuses at once with
    /// `Overloaded` when `capacity` requests are already waiting.
    pub async fn submit(
        &self,
        left: Arc<RgbImage>,
        right: Arc<RgbImage>,
        fb: f32,
        deadline: Option<Instant>,
    ) -> Result<ModelOutput> {
        // Size problems are the caller's: find them before batching, where
        // one bad image would fail the whole batch.
        crate::rgb::check_pair(&left, &right)?;
        self.info.padded_size(&[(left.width, left.height)])?;
        let cap = self.settings.capacity;
        let reserved = self
            .pending
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
                (n < cap).then_some(n + 1)
            });
        if reserved.is_err() {
            self.metrics.dropped("queue_full");
            return Err(Error::Overloaded(format!(
                "{cap} requests already wait for the model"
            )));
        }
        self.metrics.queue_depth(self.pending());
        let (reply, rx) = oneshot::channel();
        let job = Job {
            left,
            right,
            fb,
            deadline,
            enqueued: Instant::now(),
            reply,
            span: tracing::Span::current(),
        };
        if let Err(e) = self.tx.try_send(job) {
            self.pending.fetch_sub(1, Ordering::AcqRel);
            return Err(match e {
                // Cannot happen while `pending` <= capacity, kept for safety.
                TrySendError::Full(_) => Error::Overloaded("model queue full".into()),
                TrySendError::Disconnected(_) => {
                    Error::Model("the model thread has stopped".into())
                }
            });
        }
        rx.await
            .map_err(|_| Error::Model("the model thread dropped the request".into()))?
    }
}

struct Worker {
    model: StereoModel,
    settings: BatchSettings,
    pending: Arc<AtomicUsize>,
    metrics: Arc<Metrics>,
}

impl Worker {
    fn run(mut self, rx: mpsc::Receiver<Job>, warmup: bool, ready: Arc<AtomicBool>) {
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
        ready.store(true, Ordering::Release);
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
            self.pending.fetch_sub(batch.len(), Ordering::AcqRel);
            self.metrics
                .queue_depth(self.pending.load(Ordering::Acquire));
            self.run_batch(batch);
        }
        debug!("model thread: queue closed, exiting");
    }

    fn run_batch(&mut self, batch: Vec<Job>) {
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
        let result = self.model.infer(&pairs);
        let model = t0.elapsed();
        self.metrics.stage("model", model.as_secs_f64());
        match result {
            Ok(maps) => {
                for (job, depth) in live.into_iter().zip(maps) {
                    let queue = t0 - job.enqueued;
                    let _ = job.reply.send(Ok(ModelOutput {
                        depth,
                        queue,
                        model,
                        batch_size: n,
                    }));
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
