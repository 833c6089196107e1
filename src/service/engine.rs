//! The one run path of the service: decode -> stereo (or a given depth) ->
//! GDC and statistics -> outcome. Decoding runs on the blocking pool, the
//! stereo backend on its own thread, GDC and statistics on the GDC pool: the
//! async workers only move work between them. Nothing here knows gRPC or
//! REST; the front ends build a [`Job`] and encode the [`Outcome`].

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Weak};
use std::time::{Duration, Instant};

use tokio::sync::watch;
use tracing::debug;

use super::batcher::{BatchSettings, Batcher, ModelPlace};
use super::decode::{decode_disparity_std, decode_ground_truth, decode_lidar, decode_sweeps};
use super::job::{Job, StereoSource};
use super::measure::{correct_and_measure, FrameMeasurement, MeasureInput};
use super::metrics::Metrics;
use super::options::CheckedOptions;
use super::outcome::{ModelRun, Outcome, Timings};
use super::pool::{GdcPlace, GdcPool};
use crate::camera::Calibration;
use crate::correction::FrameMaps;
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::rgb::RgbImage;
use crate::stereo::{BackendInfo, ModelInfo};
use crate::sweep::Sweep;

/// The engine's limits.
#[derive(Clone, Copy, Debug)]
pub struct EngineSettings {
    /// How long the GDC pool may show no progress with work waiting before
    /// readiness turns false.
    pub stall_bound: Duration,
    /// Largest image (and depth map) accepted, in pixels.
    pub max_pixels: usize,
}

/// The stereo queue, the GDC pool and the metrics they report to, behind
/// the methods the front ends need: running a job, refusing early
/// (admission), describing the model, readiness and draining.
pub struct Engine {
    batcher: Batcher,
    gdc: GdcPool,
    metrics: Arc<Metrics>,
    /// Set when shutdown begins: in-flight work finishes, readiness is off.
    draining: AtomicBool,
    settings: EngineSettings,
    /// The readiness, published on every change (see [`Engine::watch_readiness`]).
    readiness: watch::Sender<Readiness>,
}

/// Whether the service should get traffic, and if not, why.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Readiness {
    Ready,
    /// The model is loading or warming up.
    WarmingUp,
    /// Shutting down: in-flight requests finish, new ones go elsewhere.
    Draining,
    /// Every GDC worker has been busy past the stall bound with work
    /// waiting.
    Stalled,
}

impl Readiness {
    pub fn reason(self) -> &'static str {
        match self {
            Readiness::Ready => "ready",
            Readiness::WarmingUp => "warming up",
            Readiness::Draining => "draining",
            Readiness::Stalled => "GDC workers stalled",
        }
    }
}

/// Which stage a request enters first, for [`Engine::admit`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Admission {
    /// A stereo pair: the model queue.
    Model,
    /// A given depth map: the GDC stage.
    Correction,
}

/// A request's place in the stage it enters first, taken at admission
/// (before its body is read): while it is held, no later request can take
/// that place, so a request admitted is never refused for a full stage
/// after its body has been read and decoded.
pub enum Ticket {
    Model(ModelPlace),
    Correction(GdcPlace),
}

/// What a request brings to [`Engine::run_admitted`] beside its job.
#[derive(Default)]
pub struct Admitted {
    /// Its place, when taken at admission; without one the engine takes
    /// it before decoding (refusing at once when the stage is full).
    pub ticket: Option<Ticket>,
    /// What holds the request's raw bytes in the request budget: dropped
    /// once the job's inputs are decoded and their raw bytes freed.
    pub raw: Option<Box<dyn std::any::Any + Send>>,
}

/// What the engine runs and with which limits (`GetModelInfo`).
#[derive(Clone, Debug)]
pub struct EngineDescription {
    pub model: ModelInfo,
    pub backend: BackendInfo,
    pub batch: BatchSettings,
    pub gdc_workers: usize,
    pub gdc_capacity: usize,
}

/// How often the readiness is recomputed when nothing announces a change:
/// a stalled GDC pool is a matter of time passing.
const READINESS_POLL: Duration = Duration::from_millis(250);

impl Engine {
    /// The engine around a started batcher and pool. Spawns, on the
    /// current tokio runtime, the task that publishes readiness changes;
    /// it ends when the engine is dropped.
    pub fn new(
        batcher: Batcher,
        gdc: GdcPool,
        metrics: Arc<Metrics>,
        settings: EngineSettings,
    ) -> Arc<Engine> {
        let model_ready = batcher.readiness();
        let engine = Arc::new(Engine {
            batcher,
            gdc,
            metrics,
            draining: AtomicBool::new(false),
            settings,
            readiness: watch::Sender::new(Readiness::WarmingUp),
        });
        tokio::spawn(publish_readiness(Arc::downgrade(&engine), model_ready));
        engine
    }

    /// The readiness now.
    pub fn readiness(&self) -> Readiness {
        if self.draining.load(Ordering::Acquire) {
            Readiness::Draining
        } else if !self.batcher.is_ready() {
            Readiness::WarmingUp
        } else if self.gdc.stalled(self.settings.stall_bound) {
            Readiness::Stalled
        } else {
            Readiness::Ready
        }
    }

    /// The readiness as it changes: a change of the model's state or the
    /// start of draining is seen at once, a stall within
    /// [`READINESS_POLL`]. `Draining` is final. The channel closes when
    /// the engine is dropped.
    pub fn watch_readiness(&self) -> watch::Receiver<Readiness> {
        self.readiness.subscribe()
    }

    /// Sets the readiness to what it is now; returns whether it changed.
    fn publish(&self) -> bool {
        let now = self.readiness();
        self.readiness.send_if_modified(|r| {
            let changed = *r != now;
            *r = now;
            changed
        })
    }

    /// Shutdown begins: readiness turns to `Draining` (for good); work in
    /// flight goes on.
    pub fn start_draining(&self) {
        self.draining.store(true, Ordering::Release);
        self.publish();
    }

    /// Waits until the model has warmed up; false when the model thread
    /// ended before it was ready.
    pub async fn warmed_up(&self) -> bool {
        self.batcher.readiness().wait_for(|r| *r).await.is_ok()
    }

    /// Takes a place in the stage a request enters first, before its
    /// body is read, or refuses at once (`Overloaded`) when that stage is
    /// full.
    pub fn admit(&self, stage: Admission) -> Result<Ticket> {
        match stage {
            Admission::Model => self.batcher.reserve().map(Ticket::Model),
            Admission::Correction => self.gdc.admit().map(Ticket::Correction),
        }
    }

    /// The model, its backend and the engine's limits.
    pub fn description(&self) -> EngineDescription {
        EngineDescription {
            model: self.batcher.info().clone(),
            backend: self.batcher.backend().clone(),
            batch: self.batcher.settings(),
            gdc_workers: self.gdc.size(),
            gdc_capacity: self.gdc.capacity(),
        }
    }

    /// Takes one GDC place and holds it until the place is dropped: tests
    /// fill the GDC stage with it.
    #[cfg(feature = "testing")]
    pub fn hold_gdc_place(&self) -> Result<super::pool::GdcPlace> {
        self.gdc.admit()
    }

    /// Takes one place in the model stage and holds it until the place is
    /// dropped: tests fill the model queue with it.
    #[cfg(feature = "testing")]
    pub fn hold_model_place(&self) -> Result<ModelPlace> {
        self.batcher.reserve()
    }
}

/// Publishes the readiness of `engine` whenever it may have changed: the
/// model thread announces its state, a stall is polled.
async fn publish_readiness(engine: Weak<Engine>, mut model: watch::Receiver<bool>) {
    let mut model_thread_alive = true;
    loop {
        match engine.upgrade() {
            Some(e) => e.publish(),
            None => return,
        };
        if model_thread_alive {
            tokio::select! {
                changed = model.changed() => model_thread_alive = changed.is_ok(),
                () = tokio::time::sleep(READINESS_POLL) => {}
            }
        } else {
            tokio::time::sleep(READINESS_POLL).await;
        }
    }
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// Refuses to start a stage once the deadline has passed.
fn check_deadline(deadline: Option<Instant>, stage: &str) -> Result<()> {
    match deadline {
        Some(d) if Instant::now() >= d => Err(Error::DeadlineExceeded(format!(
            "deadline passed before {stage}"
        ))),
        _ => Ok(()),
    }
}

/// Sets its flag when dropped: tells work on another thread that the
/// future waiting for it is gone.
struct SetOnDrop(Arc<AtomicBool>);

impl Drop for SetOnDrop {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Release);
    }
}

/// Runs CPU work on tokio's blocking pool.
pub async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T> + Send + 'static,
) -> Result<T> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| Error::Internal(format!("a blocking task failed: {e}")))?
}

/// The decoded stereo source.
enum Source {
    Pair(Arc<RgbImage>, Arc<RgbImage>),
    Given(DepthMap),
}

/// The inputs after decoding.
struct Decoded {
    calib: Calibration,
    source: Source,
    left: Option<Arc<RgbImage>>,
    /// The request's sparse LiDAR in the image.
    landmarks: Option<DepthMap>,
    ground_truth: Option<DepthMap>,
    /// With a given depth: the caller's disparity spread map.
    disparity_std: Option<DepthMap>,
    sweeps: Vec<Sweep>,
    warnings: Vec<String>,
}

/// A job's inputs decoded as [`Engine::run`] decodes them, the results
/// dropped: what the fuzz targets check.
#[cfg(feature = "testing")]
pub fn decode_inputs(job: &Job, max_pixels: usize) -> Result<()> {
    decode(job, max_pixels).map(drop)
}

fn decode(job: &Job, max_pixels: usize) -> Result<Decoded> {
    let calib = job.calib.decode()?;
    let (source, left, size) = match &job.stereo {
        StereoSource::Model { left, right } => {
            let left = left.decode("left", max_pixels)?;
            let right = right.decode("right", max_pixels)?;
            crate::rgb::check_pair(&left, &right)?;
            let size = (left.width, left.height);
            let left = Arc::new(left);
            (
                Source::Pair(left.clone(), Arc::new(right)),
                Some(left),
                size,
            )
        }
        StereoSource::Given(depth) => {
            let depth = depth.decode("depth", max_pixels)?;
            let size = (depth.width, depth.height);
            let left = job
                .colour
                .as_ref()
                .map(|l| l.decode("left", max_pixels))
                .transpose()?;
            if let Some(l) = &left {
                let image = ("image", (l.width, l.height));
                Error::check_size("left", image, ("the depth map", size))?;
            }
            (Source::Given(depth), left.map(Arc::new), size)
        }
    };
    let mut warnings = Vec::new();
    let landmarks = job
        .lidar
        .as_ref()
        .map(|l| decode_lidar(l, &calib, size, &job.options, &mut warnings))
        .transpose()?;
    let ground_truth = job
        .ground_truth
        .as_deref()
        .map(|b| decode_ground_truth(b, &calib, size))
        .transpose()?;
    let disparity_std = job
        .disparity_std
        .as_ref()
        .map(|d| decode_disparity_std(d, size, max_pixels))
        .transpose()?;
    if !job.sweeps.is_empty() && job.lidar.is_none() {
        return Err(Error::invalid(
            "sweeps",
            "other sweeps need the request's own LiDAR (lidar)",
        ));
    }
    let sweeps = decode_sweeps(&job.sweeps, &job.options)?;
    Ok(Decoded {
        calib,
        source,
        left,
        landmarks,
        ground_truth,
        disparity_std,
        sweeps,
        warnings,
    })
}

impl Engine {
    /// Runs one job to its outcome. A given depth is always corrected (when
    /// LiDAR is given); a model run is corrected when `options.gdc`.
    pub async fn run(&self, job: Job) -> Result<Outcome> {
        self.run_admitted(job, Admitted::default()).await
    }

    /// [`Engine::run`] for a request admitted with [`Engine::admit`].
    pub async fn run_admitted(&self, job: Job, admitted: Admitted) -> Result<Outcome> {
        let t_start = Instant::now();
        let deadline = job.deadline;
        check_deadline(deadline, "decoding")?;
        let from_model = matches!(job.stereo, StereoSource::Model { .. });
        // The place in the first stage is held from before decoding, so
        // that the decoded inputs waiting for a stage are bounded by its
        // capacity (a given map needs only GDC).
        let Admitted { ticket, raw } = admitted;
        let (model_place, place) = self.first_place(ticket, from_model)?;
        let max_pixels = self.settings.max_pixels;
        // The raw inputs (and their share of the request budget) are
        // released as soon as they are decoded; only the options go on.
        let (decoded, options) = blocking(move || {
            let decoded = decode(&job, max_pixels)?;
            drop(raw);
            Ok((decoded, Arc::new(job.options)))
        })
        .await?;
        let (calib, mut warnings) = (decoded.calib, decoded.warnings);
        let t_decode = t_start.elapsed();
        self.metrics.stage("decode", t_decode.as_secs_f64());

        let mut timings = Timings {
            decode_ms: ms(t_decode),
            ..Timings::default()
        };
        let (depth, disparity_std, model) = match decoded.source {
            Source::Pair(l, r) => {
                let place = model_place
                    .ok_or_else(|| Error::Internal("a model run without its queue place".into()))?;
                let (depth, std, run) = self
                    .stereo_stage(place, l, r, &calib, deadline, &mut timings)
                    .await?;
                (depth, std, Some(run))
            }
            Source::Given(given) => (given, decoded.disparity_std, None),
        };

        check_deadline(deadline, "GDC")?;
        let _place = match place {
            Some(p) => p,
            None => self.gdc.admit()?,
        };
        let depth = Arc::new(depth);
        let run_gdc = options.gdc || model.is_none();
        let disparity_std = disparity_std.map(Arc::new);
        let frame = FrameInputs {
            depth: depth.clone(),
            calib: calib.clone(),
            landmarks: decoded.landmarks,
            disparity_std: disparity_std.clone(),
            sweeps: decoded.sweeps,
            ground_truth: decoded.ground_truth,
        };
        let measured = self
            .correction_stage(frame, options.clone(), run_gdc, deadline)
            .await?;
        self.metrics.stage("gdc", measured.gdc.as_secs_f64());
        if measured.self_check.is_some() {
            // part of the gdc stage's time, counted on its own as well
            self.metrics
                .stage("self_check", measured.self_check_time.as_secs_f64());
        }
        if model.is_some() {
            if let Some(b) = &measured.stats.stereo_vs_lidar {
                self.metrics.range_bias(b);
            }
        }
        // A Correct's depth comes from the caller's own rig too: its
        // estimate is as much the rig's as an Estimate's.
        if let Some(r) = &measured.rig {
            self.metrics.rig(r);
        }
        timings.gdc_ms = ms(measured.gdc);
        timings.self_check_ms = ms(measured.self_check_time);
        timings.total_ms = ms(t_start.elapsed());
        warnings.extend(measured.warnings);
        Ok(Outcome {
            depth,
            model,
            corrected: measured.corrected,
            disparity_std,
            calib,
            left: decoded.left,
            stats: measured.stats,
            diagnostics: measured.diagnostics,
            rig: measured.rig,
            self_check: measured.self_check,
            warnings,
            timings,
            outputs: options.outputs.clone(),
        })
    }

    /// The request's place in the stage it enters first: the one taken at
    /// admission when it fits the request, else one taken now (refused at
    /// once when the stage is full). Returns the model queue's place or the
    /// GDC stage's.
    fn first_place(
        &self,
        ticket: Option<Ticket>,
        from_model: bool,
    ) -> Result<(Option<ModelPlace>, Option<GdcPlace>)> {
        let first = match (ticket, from_model) {
            (Some(Ticket::Model(p)), true) => Ticket::Model(p),
            (Some(Ticket::Correction(p)), false) => Ticket::Correction(p),
            (_, true) => Ticket::Model(self.batcher.reserve()?),
            (_, false) => Ticket::Correction(self.gdc.admit()?),
        };
        Ok(match first {
            Ticket::Model(p) => (Some(p), None),
            Ticket::Correction(p) => (None, Some(p)),
        })
    }

    /// The stereo pair through the batching queue and the model: its depth,
    /// its spread map (with a contract-2 model) and the model's name.
    async fn stereo_stage(
        &self,
        place: ModelPlace,
        left: Arc<RgbImage>,
        right: Arc<RgbImage>,
        calib: &Calibration,
        deadline: Option<Instant>,
        timings: &mut Timings,
    ) -> Result<(DepthMap, Option<DepthMap>, ModelRun)> {
        check_deadline(deadline, "queueing")?;
        let fb = calib.fb() as f32;
        let out = self
            .batcher
            .submit(place, left, right, fb, deadline)
            .await?;
        self.metrics.stage("queue", out.queue.as_secs_f64());
        debug!(
            batch = out.batch_size,
            model_ms = ms(out.model),
            "model done"
        );
        timings.queue_ms = ms(out.queue);
        timings.model_ms = ms(out.model);
        timings.batch_size = out.batch_size;
        let info = self.batcher.info();
        let run = ModelRun {
            name: info.name.clone(),
            version: info.version.clone(),
            depth_range: (info.depth_min, info.depth_max),
        };
        Ok((out.depth, out.disparity_std, run))
    }

    /// GDC and the statistics on a pool worker. GDC stops at its next check
    /// once the deadline passes or this future is dropped (the caller went
    /// away, or a wrapper's timeout).
    async fn correction_stage(
        &self,
        frame: FrameInputs,
        options: Arc<CheckedOptions>,
        run_gdc: bool,
        deadline: Option<Instant>,
    ) -> Result<FrameMeasurement> {
        let gone = Arc::new(AtomicBool::new(false));
        let _flag_on_drop = SetOnDrop(gone.clone());
        self.gdc
            .run(move || {
                let stop = || {
                    gone.load(Ordering::Acquire) || deadline.is_some_and(|d| Instant::now() >= d)
                };
                let input = MeasureInput {
                    frame: FrameMaps::new(&frame.depth, &frame.calib)
                        .with_landmarks(frame.landmarks.as_ref())
                        .with_disparity_std(frame.disparity_std.as_deref())
                        .with_sweeps(&frame.sweeps),
                    ground_truth: frame.ground_truth.as_ref(),
                };
                correct_and_measure(input, &options, run_gdc, &stop)
            })
            .await
    }
}

/// A decoded frame's maps, owned, for the move onto a GDC worker.
struct FrameInputs {
    depth: Arc<DepthMap>,
    calib: Calibration,
    landmarks: Option<DepthMap>,
    disparity_std: Option<Arc<DepthMap>>,
    sweeps: Vec<Sweep>,
    ground_truth: Option<DepthMap>,
}
