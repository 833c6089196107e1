//! One relabel job: the frames of a split (or its shard), the frames
//! already complete skipped, the others run through the pipeline, the
//! failures logged, the summary pooled over every frame of the job.

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Serialize;
use tracing::{debug, info, warn};

use super::atomic;
use super::failures::FailureLog;
use super::frames::{self, Selection};
use super::inputs::LidarSource;
use super::manifest::{self, ModelUsed};
use super::outputs::{Output, OutputSet};
use super::pipeline::{self, ModelStage, Pipelining, Stages};
use super::plot::summary_svg;
use super::progress::{Progress, ProgressSettings};
use super::pseudo_lidar::CloudSettings;
use super::sequence::SequenceSource;
use super::shard::Shard;
use super::summary::{pool, Summary};
use super::write::{remove_stale, WriteSettings};
use crate::error::{Error, Result};
use crate::gdc::GdcOptions;
use crate::kitti::Dataset;

/// Everything a job is asked.
#[derive(Clone, Debug)]
pub struct Settings {
    /// The dataset: KITTI object layout (`image_2`, `image_3`, `calib`,
    /// optionally `velodyne`), or a KITTI odometry sequence folder
    /// (`image_2`, `image_3`, `velodyne`, `calib.txt`, `poses.txt`,
    /// `times.txt`), whose frames get their neighbours' sweeps.
    pub kitti: PathBuf,
    pub out: PathBuf,
    pub selection: Selection,
    pub shard: Shard,
    pub lidar: LidarSource,
    pub gdc: GdcOptions,
    pub outputs: OutputSet,
    pub cloud: CloudSettings,
    /// Redo frames that are complete.
    pub overwrite: bool,
    /// Estimate each frame's correction error without ground truth
    /// (`correction::self_check`), for `stats/ID.json` and the summary.
    pub self_check: bool,
    pub pipelining: Pipelining,
    pub progress: ProgressSettings,
}

/// What a job did.
#[derive(Clone, Debug)]
pub struct Report {
    /// Frames of the job (its shard of the selection).
    pub frames: usize,
    /// Processed and written by this run.
    pub done: usize,
    pub failed: usize,
    /// Complete before this run.
    pub skipped: usize,
    /// Wall time of the processing (not the model load or the summary).
    pub wall: Duration,
    /// The pooled summary, when `stats` is an output.
    pub summary: Option<Summary>,
}

impl Report {
    /// Frames processed per second of wall time.
    pub fn frames_per_s(&self) -> f64 {
        (self.done + self.failed) as f64 / self.wall.as_secs_f64().max(1e-9)
    }
}

/// The settings that determine the outputs: what `relabel.json` records.
#[derive(Serialize)]
struct Manifest<'a> {
    model: ModelUsed,
    lidar: String,
    /// An odometry sequence's description (absent for the object layout).
    #[serde(skip_serializing_if = "Option::is_none")]
    sequence: Option<String>,
    gdc: &'a GdcOptions,
    cloud: &'a CloudSettings,
    /// Written only when off, so that the manifests of jobs with the
    /// self-check (the default) are those of earlier versions.
    #[serde(skip_serializing_if = "is_true")]
    self_check: bool,
}

fn is_true(b: &bool) -> bool {
    *b
}

/// The job's frames: the selection, then the shard.
pub(crate) fn job_frames(s: &Settings) -> Result<Vec<String>> {
    let ids = frames::select(&Dataset::new(&s.kitti), &s.selection)?;
    if ids.is_empty() {
        return Err(Error::invalid(
            "frames",
            format!("no frame selected in {}", s.kitti.display()),
        ));
    }
    Ok(s.shard.take(&ids))
}

fn create_folders(out: &Path, outputs: &OutputSet) -> Result<()> {
    for d in std::iter::once(out.to_path_buf()).chain(outputs.folders(out)) {
        std::fs::create_dir_all(&d).map_err(|e| Error::io(&d, e))?;
    }
    Ok(())
}

/// The file of a job-level output (`summary.json`, ...) of this shard.
fn job_file(s: &Settings, stem: &str, ext: &str) -> PathBuf {
    s.out.join(format!("{stem}{}.{ext}", s.shard.suffix()))
}

/// The model `stage` runs.
fn model_used(stage: &ModelStage<'_>) -> ModelUsed {
    match stage {
        ModelStage::Local(m) => ModelUsed {
            name: m.info().name.clone(),
            version: m.info().version.clone(),
            backend: m.backend().backend.clone(),
            precision: m.backend().precision.clone(),
            model_file: m.backend().model_file.clone(),
        },
        ModelStage::Remote(r) => r.model().clone(),
    }
}

/// Runs the job with `stage` running the model.
pub fn run(s: &Settings, stage: ModelStage<'_>) -> Result<Report> {
    s.cloud.validate()?;
    s.gdc.validate()?;
    let ids = job_frames(s)?;
    create_folders(&s.out, &s.outputs)?;
    let sequence = SequenceSource::open(&s.kitti, s.gdc.sweep_window())?;
    let manifest = Manifest {
        model: model_used(&stage),
        lidar: s.lidar.describe(),
        sequence: sequence.as_ref().map(SequenceSource::describe),
        gdc: &s.gdc,
        cloud: &s.cloud,
        self_check: s.self_check,
    };
    manifest::check_or_write(
        &manifest::path(&s.out, &s.shard.suffix()),
        &manifest,
        s.overwrite,
    )?;

    let mut todo = Vec::new();
    for id in &ids {
        if !s.overwrite && s.outputs.complete(&s.out, id) {
            continue;
        }
        remove_stale(&s.out, id)?;
        todo.push(id.clone());
    }
    let skipped = ids.len() - todo.len();
    info!(
        frames = ids.len(),
        skipped,
        todo = todo.len(),
        shard = format!("{}/{}", s.shard.index, s.shard.count),
        "relabel: {} frames to process",
        todo.len()
    );

    let mut failures = FailureLog::create(&job_file(s, "failures", "jsonl"))?;
    let dataset = Dataset::new(&s.kitti);
    let write = WriteSettings {
        out: s.out.clone(),
        outputs: s.outputs.clone(),
        cloud: s.cloud,
        lidar: s.lidar.describe(),
    };
    let stages = Stages {
        dataset: &dataset,
        sequence: sequence.as_ref(),
        lidar: &s.lidar,
        gdc: &s.gdc,
        self_check: s.self_check,
        write: &write,
    };
    let mut progress = Progress::new(todo.len(), s.progress);
    let mut done = 0;
    let mut log_error = None;
    pipeline::run(&todo, stage, &stages, s.pipelining, |r| match r {
        Ok((id, t)) => {
            done += 1;
            debug!(
                id,
                read_ms = t.read_ms,
                model_ms = t.model_ms,
                gdc_ms = t.gdc_ms,
                write_ms = t.write_ms,
                "frame written"
            );
            progress.frame(true);
        }
        Err(f) => {
            warn!(id = f.id, stage = ?f.stage, error = %f.error, "frame failed");
            if let Err(e) = failures.record(&f) {
                log_error.get_or_insert(e);
            }
            progress.frame(false);
        }
    });
    let wall = progress.finish();
    if let Some(e) = log_error {
        return Err(e);
    }

    let summary = if s.outputs.has(Output::Stats) {
        let summary = pool(&s.out, &ids)?;
        write_summary(s, &summary)?;
        Some(summary)
    } else {
        None
    };
    Ok(Report {
        frames: ids.len(),
        done,
        failed: failures.count(),
        skipped,
        wall,
        summary,
    })
}

fn write_summary(s: &Settings, summary: &Summary) -> Result<()> {
    atomic::write(&job_file(s, "summary", "json"), &summary.to_json()?)?;
    atomic::write(&job_file(s, "summary", "csv"), &summary.to_csv())?;
    atomic::write(
        &job_file(s, "summary", "svg"),
        summary_svg(summary)?.as_bytes(),
    )
}

/// Pools the statistics already on disk of the job's frames and writes
/// the summary files, without running anything: after the shards of a
/// sharded job are all done, run unsharded with this to get the whole
/// split's summary.
pub fn summarize(s: &Settings) -> Result<Summary> {
    let ids = job_frames(s)?;
    let summary = pool(&s.out, &ids)?;
    write_summary(s, &summary)?;
    Ok(summary)
}
