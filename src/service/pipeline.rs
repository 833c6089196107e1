//! The request pipeline: decode -> queue -> model -> GDC -> statistics ->
//! encode. Decoding and encoding run on the blocking pool, the model on its
//! own thread, GDC and statistics on the GDC pool: the async workers only
//! move requests between them.

use std::sync::Arc;
use std::time::{Duration, Instant};

use tracing::{debug, warn};

use super::batcher::Batcher;
use super::gdc_bridge::{self, GdcOptions};

use super::holdout;
use super::metrics::Metrics;
use super::pool::GdcPool;
use super::request::{
    decode_scan, CorrectRequest, DepthFormat, EstimateRequest, LidarInput, Options, OutputOptions,
};
use super::response::{
    Artefact, ArtefactKind, EncodedCloud, EncodedDepth, PipelineResult, Statistics, Timings,
};
use crate::camera::Calibration;
use crate::cloud::{depth_to_cloud, to_kitti_bin, to_ply, Frame, PointCloud};
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::lidar::{project_to_depth, sparsify_64_lines, BeamFilter, ProjectionOptions};
use crate::rgb::RgbImage;
use crate::stats::{range_stats, DEFAULT_EDGES};

/// Everything after the front ends.
pub struct Pipeline {
    pub batcher: Batcher,
    pub gdc: GdcPool,
    pub metrics: Arc<Metrics>,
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

/// Checks the GDC settings, naming a bad one as the request field it came
/// from (`options.gdc_options.k`, not the library's `gdc.k`).
fn validate_gdc(o: &GdcOptions) -> Result<()> {
    o.validate().map_err(|e| match e {
        Error::Invalid { field, reason } => {
            let field = match field.strip_prefix("gdc.") {
                Some(rest) => format!("options.gdc_options.{rest}"),
                None => field,
            };
            Error::Invalid { field, reason }
        }
        other => other,
    })
}

/// Runs CPU work on tokio's blocking pool.
async fn blocking<T: Send + 'static>(f: impl FnOnce() -> Result<T> + Send + 'static) -> Result<T> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| Error::Model(format!("a blocking task failed: {e}")))?
}

/// The inputs after decoding.
struct Decoded {
    calib: Calibration,
    /// The left image (for colour), when there is one.
    left: Option<Arc<RgbImage>>,
    /// All supplied LiDAR as a sparse depth map (after beam simulation).
    lidar: Option<DepthMap>,
    ground_truth: Option<DepthMap>,
    warnings: Vec<String>,
}

/// Sparse LiDAR in the `w x h` image.
fn decode_lidar(
    lidar: &LidarInput,
    calib: &Calibration,
    (w, h): (usize, usize),
    options: &Options,
    warnings: &mut Vec<String>,
) -> Result<DepthMap> {
    match lidar {
        LidarInput::Points(bytes) => {
            let mut scan = decode_scan("lidar", bytes)?;
            if scan.dropped_non_finite > 0 {
                warnings.push(format!(
                    "lidar: {} points with non-finite coordinates dropped",
                    scan.dropped_non_finite
                ));
            }
            if let Some(beams) = options.simulate_beams {
                scan = BeamFilter::preset(beams)?.apply(&scan);
            }
            Ok(project_to_depth(
                &scan,
                calib,
                w,
                h,
                ProjectionOptions::default(),
            ))
        }
        LidarInput::SparseDepth(d) => {
            if options.simulate_beams.is_some() {
                return Err(Error::invalid(
                    "options.simulate_beams",
                    "beam simulation needs LiDAR points, not a sparse depth map",
                ));
            }
            let map = d.decode("lidar")?;
            if (map.width, map.height) != (w, h) {
                return Err(Error::invalid(
                    "lidar",
                    format!(
                        "sparse depth map is {}x{} but the image is {w}x{h}",
                        map.width, map.height
                    ),
                ));
            }
            Ok(map)
        }
    }
}

fn decode_ground_truth(
    bytes: &[u8],
    calib: &Calibration,
    (w, h): (usize, usize),
) -> Result<DepthMap> {
    let scan = decode_scan("ground_truth", bytes)?;
    Ok(project_to_depth(
        &scan,
        calib,
        w,
        h,
        ProjectionOptions::default(),
    ))
}

/// The result of the steps after the model.
struct Corrected {
    depth: Option<DepthMap>,
    stats: Statistics,
    diagnostics: Option<serde_json::Value>,
    gdc: Duration,
}

/// GDC (when asked and possible) and the statistics.
fn correct_and_measure(
    stereo: &DepthMap,
    d: &Decoded,
    options: &Options,
    warnings: &mut Vec<String>,
) -> Result<(Corrected, Option<crate::stats::RangeStats>)> {
    let mut stats = Statistics::default();
    let mut out = Corrected {
        depth: None,
        stats: Statistics::default(),
        diagnostics: None,
        gdc: Duration::ZERO,
    };
    let mut landmarks = None;
    if let Some(lidar) = &d.lidar {
        if lidar.count_valid() == 0 {
            warnings.push("no LiDAR point falls inside the image".into());
        } else {
            let all = range_stats(stereo, lidar, None, &DEFAULT_EDGES)?;
            stats.stereo_vs_lidar = Some(all);
        }
        let (keep, held) = holdout::split(lidar, options.holdout_fraction, options.holdout_seed);
        if options.gdc {
            if keep.count_valid() == 0 {
                warnings.push("GDC skipped: no LiDAR landmark in the image".into());
            } else {
                let t0 = Instant::now();
                match gdc_bridge::correct(stereo, &d.calib, &keep, &options.gdc_options) {
                    Ok(c) => {
                        let diag = serde_json::to_value(&c.diagnostics).ok();
                        if diag
                            .as_ref()
                            .and_then(|v| v.get("landmarks_used"))
                            .and_then(|v| v.as_u64())
                            == Some(0)
                        {
                            warnings.push("GDC: no landmark in range: depth unchanged".into());
                        }
                        out.diagnostics = diag;
                        out.depth = Some(c.depth);
                    }
                    Err(e @ Error::Invalid { .. }) => return Err(e),
                    Err(e) => {
                        warn!(error = %e, "GDC failed; returning the stereo depth");
                        warnings.push(format!("GDC skipped: {e}"));
                    }
                }
                out.gdc = t0.elapsed();
            }
        }
        if options.holdout_fraction > 0.0 && held.count_valid() > 0 {
            stats.stereo_vs_holdout = Some(range_stats(stereo, &held, None, &DEFAULT_EDGES)?);
            if let Some(c) = &out.depth {
                stats.corrected_vs_holdout = Some(range_stats(c, &held, None, &DEFAULT_EDGES)?);
            }
        }
        landmarks = Some(keep);
    }
    if let Some(gt) = &d.ground_truth {
        // Landmark pixels are excluded: GDC pins them, so they say nothing
        // about the correction (the reference protocol does the same).
        let mask: Option<Vec<bool>> = landmarks
            .as_ref()
            .filter(|_| out.depth.is_some())
            .map(|l| l.data.iter().map(|&v| v <= 0.0).collect());
        stats.stereo_vs_ground_truth =
            Some(range_stats(stereo, gt, mask.as_deref(), &DEFAULT_EDGES)?);
        if let Some(c) = &out.depth {
            stats.corrected_vs_ground_truth =
                Some(range_stats(c, gt, mask.as_deref(), &DEFAULT_EDGES)?);
        }
    }
    let bias_source = stats.stereo_vs_lidar.clone();
    out.stats = stats;
    Ok((out, bias_source))
}

fn encode_depth(d: &DepthMap, format: DepthFormat) -> Result<EncodedDepth> {
    let data = match format {
        DepthFormat::Float32 => d.data.iter().flat_map(|v| v.to_le_bytes()).collect(),
        DepthFormat::Png16 | DepthFormat::Npy => d.to_png16()?,
    };
    Ok(EncodedDepth {
        width: d.width,
        height: d.height,
        format: if format == DepthFormat::Float32 {
            DepthFormat::Float32
        } else {
            DepthFormat::Png16
        },
        data,
    })
}

/// The cloud as asked: frame, 64-line sparsification, size cap.
pub fn build_cloud(depth: &DepthMap, calib: &Calibration, o: &OutputOptions) -> Result<PointCloud> {
    let lidar = depth_to_cloud(depth, calib, Frame::Lidar, o.max_depth);
    let mut idx: Vec<usize> = match o.sparsify_width {
        Some(w) => {
            let pts: Vec<[f32; 4]> = lidar.xyz.iter().map(|p| [p[0], p[1], p[2], 1.0]).collect();
            sparsify_64_lines(&pts, w).map_err(|e| match e {
                Error::Invalid { reason, .. } => {
                    Error::invalid("options.outputs.sparsify_width", reason)
                }
                other => other,
            })?
        }
        None => (0..lidar.len()).collect(),
    };
    if let Some(m) = o.max_points {
        if idx.len() > m {
            // Even stride keeps the cloud's coverage; truncation would keep
            // only the top of the image.
            idx = (0..m).map(|i| idx[i * idx.len() / m]).collect();
        }
    }
    Ok(match o.cloud_frame {
        Frame::Lidar => lidar.select(&idx),
        Frame::Camera => depth_to_cloud(depth, calib, Frame::Camera, o.max_depth).select(&idx),
    })
}

fn encode_cloud(cloud: &PointCloud, colour: Option<&RgbImage>) -> EncodedCloud {
    let xyz = cloud
        .xyz
        .iter()
        .flatten()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let rgb = colour.map(|img| {
        cloud
            .pixel
            .iter()
            .flat_map(|&p| {
                let i = p as usize * 3;
                [img.data[i], img.data[i + 1], img.data[i + 2]]
            })
            .collect()
    });
    EncodedCloud {
        frame: cloud.frame,
        count: cloud.len(),
        xyz,
        rgb,
    }
}

/// Encodes what the caller asked for into `result`.
fn encode_outputs(
    result: &mut PipelineResult,
    stereo: Option<&DepthMap>,
    corrected: Option<&DepthMap>,
    calib: &Calibration,
    left: Option<&RgbImage>,
    o: &OutputOptions,
    artefact: Option<ArtefactKind>,
) -> Result<()> {
    let best = corrected.or(stereo);
    let colour = if o.cloud_colour { left } else { None };
    if let Some(kind) = artefact {
        let best = best.ok_or_else(|| Error::invalid("output", "no depth map to return"))?;
        let bytes = match kind {
            ArtefactKind::DepthPng => best.to_png16()?,
            ArtefactKind::PointsBin => to_kitti_bin(&build_cloud(best, calib, o)?),
            ArtefactKind::PointsPly => to_ply(&build_cloud(best, calib, o)?, colour),
        };
        result.artefact = Some(Artefact { kind, bytes });
        return Ok(());
    }
    if o.depth {
        result.depth = stereo
            .map(|d| encode_depth(d, o.depth_format))
            .transpose()?;
    }
    if o.corrected_depth {
        result.corrected_depth = corrected
            .map(|d| encode_depth(d, o.depth_format))
            .transpose()?;
    }
    if o.points {
        if let Some(best) = best {
            result.points = Some(encode_cloud(&build_cloud(best, calib, o)?, colour));
        }
    }
    Ok(())
}

impl Pipeline {
    /// `Estimate`: the full pipeline.
    pub async fn estimate(
        &self,
        req: EstimateRequest,
        deadline: Option<Instant>,
        artefact: Option<ArtefactKind>,
    ) -> Result<PipelineResult> {
        let t_start = Instant::now();
        req.options.validate()?;
        validate_gdc(&req.options.gdc_options)?;
        check_deadline(deadline, "decoding")?;
        self.batcher.check_capacity()?;
        let options = Arc::new(req.options.clone());
        let opts = options.clone();
        let (left, right, mut decoded) = blocking(move || {
            let left = req.left.decode("left")?;
            let right = req.right.decode("right")?;
            crate::rgb::check_pair(&left, &right)?;
            let calib = req.calib.decode()?;
            let size = (left.width, left.height);
            let mut warnings = Vec::new();
            let lidar = req
                .lidar
                .as_ref()
                .map(|l| decode_lidar(l, &calib, size, &opts, &mut warnings))
                .transpose()?;
            let ground_truth = req
                .ground_truth
                .as_deref()
                .map(|b| decode_ground_truth(b, &calib, size))
                .transpose()?;
            let left = Arc::new(left);
            Ok((
                left.clone(),
                Arc::new(right),
                Decoded {
                    calib,
                    left: Some(left),
                    lidar,
                    ground_truth,
                    warnings,
                },
            ))
        })
        .await?;
        let t_decode = t_start.elapsed();
        self.metrics.stage("decode", t_decode.as_secs_f64());

        check_deadline(deadline, "queueing")?;
        let fb = decoded.calib.fb() as f32;
        let out = self.batcher.submit(left, right, fb, deadline).await?;
        self.metrics.stage("queue", out.queue.as_secs_f64());
        debug!(
            batch = out.batch_size,
            model_ms = ms(out.model),
            "model done"
        );

        check_deadline(deadline, "GDC")?;
        let stereo = Arc::new(out.depth);
        let (s, o) = (stereo.clone(), options.clone());
        let mut warnings = std::mem::take(&mut decoded.warnings);
        let decoded = Arc::new(decoded);
        let d = decoded.clone();
        let (corr, bias, warnings) = self
            .gdc
            .run(move || {
                let (c, b) = correct_and_measure(&s, &d, &o, &mut warnings)?;
                Ok((c, b, warnings))
            })
            .await?;
        self.metrics.stage("gdc", corr.gdc.as_secs_f64());
        if let Some(b) = &bias {
            self.metrics.range_bias(b);
        }

        let t_enc = Instant::now();
        let info = self.batcher.info();
        let mut result = PipelineResult {
            request_id: String::new(),
            model_name: info.name.clone(),
            model_version: info.version.clone(),
            stats: corr.stats,
            warnings,
            gdc_diagnostics: corr.diagnostics,
            ..PipelineResult::default()
        };
        let corrected = corr.depth;
        let result = blocking(move || {
            encode_outputs(
                &mut result,
                Some(&stereo),
                corrected.as_ref(),
                &decoded.calib,
                decoded.left.as_deref(),
                &options.outputs,
                artefact,
            )?;
            Ok(result)
        })
        .await?;
        let mut result = result;
        let t_encode = t_enc.elapsed();
        self.metrics.stage("encode", t_encode.as_secs_f64());
        result.timings = Timings {
            decode_ms: ms(t_decode),
            queue_ms: ms(out.queue),
            model_ms: ms(out.model),
            gdc_ms: ms(corr.gdc),
            encode_ms: ms(t_encode),
            total_ms: ms(t_start.elapsed()),
            batch_size: out.batch_size,
        };
        Ok(result)
    }

    /// `Correct`: GDC on the caller's depth map.
    pub async fn correct(
        &self,
        req: CorrectRequest,
        deadline: Option<Instant>,
        artefact: Option<ArtefactKind>,
    ) -> Result<PipelineResult> {
        let t_start = Instant::now();
        req.options.validate()?;
        validate_gdc(&req.options.gdc_options)?;
        check_deadline(deadline, "decoding")?;
        let options = Arc::new(req.options.clone());
        let opts = options.clone();
        let (depth, mut decoded) = blocking(move || {
            let depth = req.depth.decode("depth")?;
            let size = (depth.width, depth.height);
            let calib = req.calib.decode()?;
            let left = req.left.as_ref().map(|l| l.decode("left")).transpose()?;
            if let Some(l) = &left {
                if (l.width, l.height) != size {
                    return Err(Error::invalid(
                        "left",
                        format!(
                            "image is {}x{} but the depth map is {}x{}",
                            l.width, l.height, size.0, size.1
                        ),
                    ));
                }
            }
            let mut warnings = Vec::new();
            let lidar = decode_lidar(&req.lidar, &calib, size, &opts, &mut warnings)?;
            let ground_truth = req
                .ground_truth
                .as_deref()
                .map(|b| decode_ground_truth(b, &calib, size))
                .transpose()?;
            Ok((
                depth,
                Decoded {
                    calib,
                    left: left.map(Arc::new),
                    lidar: Some(lidar),
                    ground_truth,
                    warnings,
                },
            ))
        })
        .await?;
        let t_decode = t_start.elapsed();
        self.metrics.stage("decode", t_decode.as_secs_f64());

        check_deadline(deadline, "GDC")?;
        let mut warnings = std::mem::take(&mut decoded.warnings);
        let decoded = Arc::new(decoded);
        let (d, o) = (decoded.clone(), options.clone());
        let depth = Arc::new(depth);
        let s = depth.clone();
        let mut o_gdc = (*o).clone();
        o_gdc.gdc = true;
        let (corr, warnings) = self
            .gdc
            .run(move || {
                let (c, _) = correct_and_measure(&s, &d, &o_gdc, &mut warnings)?;
                Ok((c, warnings))
            })
            .await?;
        self.metrics.stage("gdc", corr.gdc.as_secs_f64());

        let t_enc = Instant::now();
        let mut result = PipelineResult {
            stats: corr.stats,
            warnings,
            gdc_diagnostics: corr.diagnostics,
            ..PipelineResult::default()
        };
        let corrected = corr.depth;
        let mut result = blocking(move || {
            // The caller's own map is not sent back; the cloud comes from
            // the corrected map, or the input one when GDC was skipped.
            let fallback = corrected.is_none().then_some(&*depth);
            let mut o = options.outputs.clone();
            o.depth = false;
            encode_outputs(
                &mut result,
                fallback,
                corrected.as_ref(),
                &decoded.calib,
                decoded.left.as_deref(),
                &o,
                artefact,
            )?;
            Ok(result)
        })
        .await?;
        let t_encode = t_enc.elapsed();
        self.metrics.stage("encode", t_encode.as_secs_f64());
        result.timings = Timings {
            decode_ms: ms(t_decode),
            gdc_ms: ms(corr.gdc),
            encode_ms: ms(t_encode),
            total_ms: ms(t_start.elapsed()),
            ..Timings::default()
        };
        Ok(result)
    }
}
