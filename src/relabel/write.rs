//! The writer stage: a corrected frame encoded into its outputs, each file
//! written whole or not at all ([`super::atomic`]).

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use super::atomic;
use super::correct::CorrectedFrame;
use super::failures::{FrameFailure, Stage};
use super::outputs::{timings_file, Output, OutputSet};
use super::pseudo_lidar::{pseudo_lidar, sparsified_64, CloudSettings};
use super::timings::{ms_since, FrameTimings};
use crate::cloud_filter::Context;
use crate::correction::rig::RigEstimate;
use crate::correction::self_check::SelfCheck;
use crate::error::{Error, Result};
use crate::kitti::encode_scan;
use crate::stats::RangeStats;

/// What the writer needs to know of the job.
#[derive(Clone, Debug)]
pub(crate) struct WriteSettings {
    pub out: PathBuf,
    pub outputs: OutputSet,
    pub cloud: CloudSettings,
    /// The landmark source, as [`super::inputs::LidarSource::describe`] says it.
    pub lidar: String,
}

/// `stats/ID.json`. No timings (they are in `timings/ID.json`): the file
/// is byte-identical between runs.
#[derive(Serialize)]
struct FrameStats<'a> {
    id: &'a str,
    lidar: &'a str,
    landmark_pixels: usize,
    gdc_ran: bool,
    /// Pixels evaluated against the full scan (`null`: no full scan).
    evaluated_pixels: Option<usize>,
    before: Option<RangeStats>,
    after: Option<RangeStats>,
    /// GDC's diagnostics without its `ms_*` timings.
    gdc: Option<serde_json::Value>,
    /// The rig estimate from the frame's landmarks (`correction::rig`).
    rig: Option<RigEstimate>,
    /// The correction's estimate of its own error (`correction::self_check`).
    self_check: Option<&'a SelfCheck>,
    warnings: Vec<String>,
}

fn json_error(e: serde_json::Error) -> Error {
    Error::Internal(format!("JSON encoding: {e}"))
}

/// The diagnostics as JSON, timings removed.
fn diagnostics_without_timings(c: &CorrectedFrame) -> Result<Option<serde_json::Value>> {
    let Some(d) = &c.correction.diagnostics else {
        return Ok(None);
    };
    let mut v = serde_json::to_value(d).map_err(json_error)?;
    if let serde_json::Value::Object(m) = &mut v {
        m.retain(|k, _| !k.starts_with("ms_"));
    }
    Ok(Some(v))
}

fn stats_json(c: &CorrectedFrame, s: &WriteSettings) -> Result<Vec<u8>> {
    let (before, after) = match &c.samples {
        Some(samples) => {
            let (b, a) = samples.stats();
            (Some(b), Some(a))
        }
        None => (None, None),
    };
    let stats = FrameStats {
        id: &c.id,
        lidar: &s.lidar,
        landmark_pixels: c.landmark_pixels,
        gdc_ran: c.correction.corrected.is_some(),
        evaluated_pixels: c.samples.as_ref().map(|s| s.len()),
        before,
        after,
        gdc: diagnostics_without_timings(c)?,
        rig: c.correction.rig,
        self_check: c.self_check.as_ref(),
        warnings: c
            .correction
            .warnings
            .iter()
            .map(|w| w.to_string())
            .collect(),
    };
    let mut bytes = serde_json::to_vec_pretty(&stats).map_err(json_error)?;
    bytes.push(b'\n');
    Ok(bytes)
}

/// The bytes of every requested file of the frame, with their paths.
fn encode(c: &CorrectedFrame, s: &WriteSettings) -> Result<Vec<(PathBuf, Vec<u8>)>> {
    let mut files = Vec::new();
    let at = |o: Output, i: usize| -> PathBuf { s.out.join(&o.files(&c.id)[i]) };
    let needs_cloud = s.outputs.has(Output::Velodyne) || s.outputs.has(Output::Velodyne64);
    let cloud = if needs_cloud {
        let ctx = Context {
            model_range: c.depth_range,
            disparity_std: c.disparity_std.as_ref(),
        };
        pseudo_lidar(c.best(), &c.calib, &s.cloud, &ctx)?
    } else {
        Vec::new()
    };
    for o in s.outputs.iter() {
        match o {
            Output::Velodyne => files.push((at(o, 0), encode_scan(&cloud))),
            Output::Velodyne64 => {
                files.push((at(o, 0), encode_scan(&sparsified_64(&cloud, &s.cloud)?)))
            }
            Output::DepthPng => files.push((at(o, 0), c.best().to_png16()?)),
            Output::DepthNpy => files.push((at(o, 0), c.best().to_npy())),
            Output::StereoNpy => files.push((at(o, 0), c.stereo.to_npy())),
            Output::Stats => {
                files.push((at(o, 0), stats_json(c, s)?));
                let samples = c.samples.clone().unwrap_or_default();
                files.push((at(o, 1), samples.encode()));
            }
        }
    }
    Ok(files)
}

fn write_all(files: &[(PathBuf, Vec<u8>)]) -> Result<()> {
    for (path, bytes) in files {
        atomic::write(path, bytes)?;
    }
    Ok(())
}

/// Encodes and writes the frame's outputs, then its timings; returns the
/// frame's timings.
pub(crate) fn write_frame(
    c: &CorrectedFrame,
    s: &WriteSettings,
) -> std::result::Result<FrameTimings, FrameFailure> {
    let t0 = Instant::now();
    let fail = |e| FrameFailure::new(&c.id, Stage::Write, e);
    let files = encode(c, s).map_err(fail)?;
    write_all(&files).map_err(fail)?;
    let timings = FrameTimings {
        write_ms: ms_since(t0),
        ..c.timings
    };
    let mut bytes = serde_json::to_vec(&timings).map_err(|e| fail(json_error(e)))?;
    bytes.push(b'\n');
    atomic::write(&timings_file(&s.out, &c.id), &bytes).map_err(fail)?;
    Ok(timings)
}

/// Removes the temporary files a killed run may have left for frame `id`,
/// of every kind of output (an earlier run may have asked for others).
pub(crate) fn remove_stale(out: &Path, id: &str) -> Result<()> {
    use clap::ValueEnum;
    for f in OutputSet::new(Output::value_variants()).files(out, id) {
        atomic::remove_stale(&f)?;
    }
    atomic::remove_stale(&timings_file(out, id))
}
