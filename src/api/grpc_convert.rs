//! Protobuf (package plpp.v1) <-> engine values: requests into jobs,
//! outcomes and payloads into responses.

use super::call::Parsed;
use super::model_info::ModelDescription;
use super::proto as pb;
use crate::camera::StructuredCalibration;
use crate::cloud::Frame;
use crate::cloud_filter::CloudFilter;
use crate::correction::rig::RigEstimate;
use crate::correction::self_check::SelfCheck;
use crate::error::{Error, Result};
use crate::gdc::GdcOptions;
use crate::service::decode::{
    CalibInput, DepthFormat, DepthInput, ImageInput, LidarInput, SweepInput,
};
use crate::service::encode::{Encoded, EncodedCloud, EncodedDepth};
use crate::service::outcome::Statistics;
use crate::service::{CheckedOptions, Job, Options, Outcome, OutputOptions, StereoSource};
use crate::stats::{BinStats, RangeStats};

fn missing(field: &str) -> Error {
    Error::invalid(field, "missing")
}

fn image(field: &str, img: Option<pb::Image>) -> Result<ImageInput> {
    match img.and_then(|i| i.kind) {
        Some(pb::image::Kind::Encoded(b)) => Ok(ImageInput::Encoded(b)),
        Some(pb::image::Kind::Raw(r)) => Ok(ImageInput::Raw {
            width: r.width as usize,
            height: r.height as usize,
            rgb: r.rgb,
        }),
        None => Err(missing(field)),
    }
}

fn calib(c: Option<pb::Calibration>) -> Result<CalibInput> {
    match c.and_then(|c| c.kind) {
        Some(pb::calibration::Kind::KittiText(t)) => Ok(CalibInput::KittiText(t)),
        Some(pb::calibration::Kind::Structured(s)) => {
            Ok(CalibInput::Structured(StructuredCalibration {
                fu: s.fu,
                fv: s.fv,
                cu: s.cu,
                cv: s.cv,
                bx: s.bx,
                by: s.by,
                baseline: s.baseline,
                velo_to_rect: s.velo_to_rect,
            }))
        }
        None => Err(missing("calib")),
    }
}

fn depth_format(field: &str, v: i32) -> Result<Option<DepthFormat>> {
    match pb::DepthFormat::try_from(v) {
        Ok(pb::DepthFormat::Unspecified) => Ok(None),
        Ok(pb::DepthFormat::Png16) => Ok(Some(DepthFormat::Png16)),
        Ok(pb::DepthFormat::Float32) => Ok(Some(DepthFormat::Float32)),
        Ok(pb::DepthFormat::Npy) => Ok(Some(DepthFormat::Npy)),
        Err(_) => Err(Error::invalid(field, format!("unknown depth format {v}"))),
    }
}

fn depth_input(field: &str, d: pb::DepthMap) -> Result<DepthInput> {
    Ok(DepthInput {
        format: depth_format(&format!("{field}.format"), d.format)?,
        width: d.width as usize,
        height: d.height as usize,
        data: d.data,
    })
}

fn lidar(l: Option<pb::Lidar>) -> Result<Option<LidarInput>> {
    Ok(match l.and_then(|l| l.kind) {
        Some(pb::lidar::Kind::Points(b)) => Some(LidarInput::Points(b)),
        Some(pb::lidar::Kind::SparseDepth(d)) => {
            Some(LidarInput::SparseDepth(depth_input("lidar", d)?))
        }
        None => None,
    })
}

/// The request's options. Every message is destructured field by field
/// (no `..`), so a field added to the proto or to [`Options`] does not
/// compile until it is mapped here.
fn options(o: Option<pb::Options>) -> Result<CheckedOptions> {
    let Some(pb::Options {
        gdc,
        gdc_json,
        simulate_beams,
        holdout_fraction,
        holdout_seed,
        outputs,
        self_check,
    }) = o
    else {
        return Ok(CheckedOptions::default());
    };
    let gdc_options = if gdc_json.trim().is_empty() {
        GdcOptions::default()
    } else {
        serde_json::from_str(&gdc_json).map_err(|e| Error::invalid(GDC_JSON, e.to_string()))?
    };
    Options {
        gdc: gdc.unwrap_or(true),
        gdc_options,
        simulate_beams: (simulate_beams != 0).then_some(simulate_beams),
        holdout_fraction,
        holdout_seed,
        outputs: match outputs {
            Some(p) => output_options(p)?,
            None => OutputOptions::default(),
        },
        self_check: self_check.unwrap_or(true),
    }
    .check(GDC_JSON)
}

/// Where a gRPC caller writes the GDC settings (as JSON): errors name a
/// setting `options.gdc_json.<name>`.
const GDC_JSON: &str = "options.gdc_json";

fn output_options(p: pb::OutputOptions) -> Result<OutputOptions> {
    let pb::OutputOptions {
        depth,
        corrected_depth,
        points,
        depth_format: format,
        cloud_frame,
        cloud_colour,
        sparsify_width,
        max_points,
        max_depth,
        cloud_filter: filter,
    } = p;
    let d = OutputOptions::default();
    Ok(OutputOptions {
        depth: depth.unwrap_or(d.depth),
        corrected_depth: corrected_depth.unwrap_or(d.corrected_depth),
        points,
        depth_format: depth_format("options.outputs.depth_format", format)?
            .unwrap_or(d.depth_format),
        cloud_frame: match pb::CloudFrame::try_from(cloud_frame) {
            Ok(pb::CloudFrame::Lidar) => Frame::Lidar,
            Ok(pb::CloudFrame::Camera) => Frame::Camera,
            Err(_) => {
                return Err(Error::invalid(
                    "options.outputs.cloud_frame",
                    format!("unknown frame {cloud_frame}"),
                ))
            }
        },
        cloud_colour,
        sparsify_width: (sparsify_width != 0).then_some(sparsify_width as usize),
        max_points: (max_points != 0).then_some(max_points as usize),
        max_depth: max_depth.unwrap_or(d.max_depth),
        cloud_filter: filter.map(cloud_filter).unwrap_or_default(),
    })
}

fn cloud_filter(p: pb::CloudFilter) -> CloudFilter {
    let pb::CloudFilter {
        max_height,
        model_range,
        tails,
        tail_disparity_jump,
        max_disparity_std,
    } = p;
    let d = CloudFilter::default();
    CloudFilter {
        max_height,
        model_range,
        tails,
        tail_disparity_jump: tail_disparity_jump.unwrap_or(d.tail_disparity_jump),
        max_disparity_std: max_disparity_std.unwrap_or(d.max_disparity_std),
    }
}

fn ground_truth(b: Vec<u8>) -> Option<Vec<u8>> {
    (!b.is_empty()).then_some(b)
}

fn sweeps(s: Vec<pb::Sweep>) -> Vec<SweepInput> {
    s.into_iter()
        .map(
            |pb::Sweep {
                 points,
                 transform,
                 time_lag,
             }| SweepInput {
                points,
                transform,
                time_lag,
            },
        )
        .collect()
}

/// An `Estimate` request as an engine job. Destructured whole: a field
/// added to the message does not compile until it is mapped here.
pub(crate) fn estimate_job(r: pb::EstimateRequest) -> Result<Parsed> {
    let pb::EstimateRequest {
        request_id,
        left,
        right,
        calib: c,
        lidar: l,
        ground_truth_points,
        options: o,
        sweeps: s,
        // Read by EstimateStream (`stream_sweeps`), which turns the
        // stream's earlier poses into sweeps; a unary call has no history.
        pose: _,
    } = r;
    Ok(Parsed {
        body_id: request_id,
        job: Job {
            stereo: StereoSource::Model {
                left: image("left", left)?,
                right: image("right", right)?,
            },
            colour: None,
            calib: calib(c)?,
            lidar: lidar(l)?,
            ground_truth: ground_truth(ground_truth_points),
            disparity_std: None,
            sweeps: sweeps(s),
            options: options(o)?,
            deadline: None,
        },
    })
}

/// A `Correct` request as an engine job, destructured whole as
/// [`estimate_job`].
pub(crate) fn correct_job(r: pb::CorrectRequest) -> Result<Parsed> {
    let pb::CorrectRequest {
        request_id,
        depth,
        calib: c,
        lidar: l,
        ground_truth_points,
        options: o,
        left,
        disparity_std,
        sweeps: s,
    } = r;
    Ok(Parsed {
        body_id: request_id,
        job: Job {
            stereo: StereoSource::Given(depth_input(
                "depth",
                depth.ok_or_else(|| missing("depth"))?,
            )?),
            colour: left.map(|l| image("left", Some(l))).transpose()?,
            calib: calib(c)?,
            lidar: Some(lidar(l)?.ok_or_else(|| missing("lidar"))?),
            ground_truth: ground_truth(ground_truth_points),
            disparity_std: disparity_std
                .map(|d| depth_input("disparity_std", d))
                .transpose()?,
            sweeps: sweeps(s),
            options: options(o)?,
            deadline: None,
        },
    })
}

fn pb_depth(d: EncodedDepth) -> pb::DepthMap {
    pb::DepthMap {
        width: d.width as u32,
        height: d.height as u32,
        format: match d.format {
            DepthFormat::Float32 => pb::DepthFormat::Float32,
            DepthFormat::Png16 => pb::DepthFormat::Png16,
            DepthFormat::Npy => pb::DepthFormat::Npy,
        } as i32,
        data: d.data,
    }
}

fn pb_cloud(c: EncodedCloud) -> pb::PointCloud {
    pb::PointCloud {
        frame: match c.frame {
            Frame::Lidar => pb::CloudFrame::Lidar,
            Frame::Camera => pb::CloudFrame::Camera,
        } as i32,
        count: c.count as u32,
        xyz: c.xyz,
        rgb: c.rgb.unwrap_or_default(),
    }
}

fn pb_bin(b: &BinStats) -> pb::Bin {
    let v = |x: Option<f64>| x.unwrap_or(f64::NAN);
    pb::Bin {
        lo: b.lo,
        hi: b.hi,
        count: b.count as u64,
        mae: v(b.mae),
        median: v(b.median),
        rmse: v(b.rmse),
        bias: v(b.bias),
        rel: v(b.rel),
    }
}

fn pb_range(r: &Option<RangeStats>) -> Option<pb::RangeStats> {
    r.as_ref().map(|r| pb::RangeStats {
        bins: r.bins.iter().map(pb_bin).collect(),
        all: Some(pb_bin(&r.all)),
    })
}

fn pb_stats(s: &Statistics) -> pb::Statistics {
    pb::Statistics {
        stereo_vs_lidar: pb_range(&s.stereo_vs_lidar),
        stereo_vs_holdout: pb_range(&s.stereo_vs_holdout),
        corrected_vs_holdout: pb_range(&s.corrected_vs_holdout),
        stereo_vs_ground_truth: pb_range(&s.stereo_vs_ground_truth),
        corrected_vs_ground_truth: pb_range(&s.corrected_vs_ground_truth),
    }
}

fn pb_timings(o: &Outcome) -> pb::Timings {
    let t = &o.timings;
    pb::Timings {
        decode_ms: t.decode_ms,
        queue_ms: t.queue_ms,
        model_ms: t.model_ms,
        gdc_ms: t.gdc_ms,
        encode_ms: t.encode_ms,
        total_ms: t.total_ms,
        batch_size: t.batch_size as u32,
        self_check_ms: t.self_check_ms,
    }
}

fn pb_self_check(c: &SelfCheck) -> pb::SelfCheck {
    let v = |x: Option<f64>| x.unwrap_or(f64::NAN);
    pb::SelfCheck {
        hold_out: c.hold_out.name().to_string(),
        bins: c
            .bins
            .iter()
            .map(|b| pb::SelfCheckBin {
                lo: b.lo,
                hi: b.hi,
                points: b.points as u64,
                stereo_median: v(b.stereo_median),
                corrected_median: v(b.corrected_median),
                change: v(b.change),
                change_low: v(b.change_low),
                change_high: v(b.change_high),
                band_share: v(b.band_share),
                pixel_change: v(b.pixel_change),
                harm: b.harm,
            })
            .collect(),
    }
}

fn pb_rig(r: &RigEstimate) -> pb::RigEstimate {
    pb::RigEstimate {
        offset_px: r.offset_px,
        offset_sigma_px: r.offset_sigma_px,
        fb_scale: r.fb_scale,
        fb_scale_sigma: r.fb_scale_sigma,
        points: u32::try_from(r.points).unwrap_or(u32::MAX),
        inliers: u32::try_from(r.inliers).unwrap_or(u32::MAX),
    }
}

fn diag_json(o: &Outcome) -> String {
    o.diagnostics
        .as_ref()
        .and_then(|d| serde_json::to_string(d).ok())
        .unwrap_or_default()
}

/// A run's outcome and payloads as an `Estimate` response.
pub(crate) fn estimate_response(id: &str, o: Outcome, e: Encoded) -> pb::EstimateResponse {
    let (model_name, model_version) = o
        .model
        .as_ref()
        .map(|m| (m.name.clone(), m.version.clone()))
        .unwrap_or_default();
    pb::EstimateResponse {
        timings: Some(pb_timings(&o)),
        gdc_diagnostics_json: diag_json(&o),
        rig: o.rig.as_ref().map(pb_rig),
        self_check: o.self_check.as_ref().map(pb_self_check),
        request_id: id.to_string(),
        model_name,
        model_version,
        depth: e.depth.map(pb_depth),
        corrected_depth: e.corrected_depth.map(pb_depth),
        points: e.points.map(pb_cloud),
        stats: Some(pb_stats(&o.stats)),
        warnings: o.warnings,
        error: None,
    }
}

/// A run's outcome and payloads as a `Correct` response: the `Estimate`
/// response without the model's fields.
pub(crate) fn correct_response(id: &str, o: Outcome, e: Encoded) -> pb::CorrectResponse {
    let r = estimate_response(id, o, e);
    pb::CorrectResponse {
        timings: r.timings,
        gdc_diagnostics_json: r.gdc_diagnostics_json,
        rig: r.rig,
        self_check: r.self_check,
        request_id: r.request_id,
        corrected_depth: r.corrected_depth,
        points: r.points,
        stats: r.stats,
        warnings: r.warnings,
    }
}

/// The model description as protobuf.
pub(crate) fn model_info(d: ModelDescription) -> pb::ModelInfo {
    let (m, b) = (d.model, d.backend);
    pb::ModelInfo {
        name: m.name,
        version: m.version,
        kind: m.kind,
        input_height: m.input_height as u32,
        input_width: m.input_width as u32,
        size_multiple: m.size_multiple as u32,
        dynamic_shape: m.dynamic_shape,
        depth_min: m.depth_min,
        depth_max: m.depth_max,
        weights: m.weights,
        license: m.license,
        max_batch_size: d.max_batch_size as u32,
        max_queue_delay_ms: d.max_queue_delay_ms as u32,
        queue_capacity: d.queue_capacity as u32,
        gdc_workers: d.gdc_workers as u32,
        gdc_queue_capacity: d.gdc_queue_capacity as u32,
        stream_window: d.stream_window as u32,
        max_message_bytes: d.max_message_bytes as u64,
        backend: b.backend,
        device: b.device,
        precision: b.precision,
        model_file: b.model_file,
        backend_reason: b.backend_reason,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every option a gRPC caller can set reaches the engine's `Options`
    /// as set: each field below differs from its default, and the proto
    /// messages are written out in full, so a new field must be added here.
    #[test]
    fn every_grpc_option_reaches_the_engine() {
        let o = pb::Options {
            gdc: Some(false),
            gdc_json: r#"{"k": 8}"#.into(),
            simulate_beams: 2,
            holdout_fraction: 0.25,
            holdout_seed: 7,
            self_check: Some(false),
            outputs: Some(pb::OutputOptions {
                depth: Some(false),
                corrected_depth: Some(false),
                points: true,
                depth_format: pb::DepthFormat::Float32 as i32,
                cloud_frame: pb::CloudFrame::Camera as i32,
                cloud_colour: true,
                sparsify_width: 512,
                max_points: 1000,
                max_depth: Some(40.0),
                cloud_filter: Some(pb::CloudFilter {
                    max_height: Some(1.5),
                    model_range: true,
                    tails: true,
                    tail_disparity_jump: Some(3.0),
                    max_disparity_std: Some(1.5),
                }),
            }),
        };
        let expected = Options {
            gdc: false,
            gdc_options: GdcOptions {
                k: 8,
                ..GdcOptions::default()
            },
            simulate_beams: Some(2),
            holdout_fraction: 0.25,
            holdout_seed: 7,
            self_check: false,
            outputs: OutputOptions {
                depth: false,
                corrected_depth: false,
                points: true,
                depth_format: DepthFormat::Float32,
                cloud_frame: Frame::Camera,
                cloud_colour: true,
                sparsify_width: Some(512),
                max_points: Some(1000),
                max_depth: 40.0,
                cloud_filter: CloudFilter {
                    max_height: Some(1.5),
                    model_range: true,
                    tails: true,
                    tail_disparity_jump: 3.0,
                    max_disparity_std: 1.5,
                },
            },
        };
        assert_ne!(expected, Options::default());
        assert_eq!(*options(Some(o)).unwrap(), expected);
        assert_eq!(*options(None).unwrap(), Options::default());
        // unset optional fields take the engine's defaults
        let unset = pb::Options {
            outputs: Some(pb::OutputOptions::default()),
            ..Default::default()
        };
        assert_eq!(*options(Some(unset)).unwrap(), Options::default());
    }

    #[test]
    fn a_bad_grpc_gdc_setting_is_named_as_the_caller_wrote_it() {
        let o = pb::Options {
            gdc_json: r#"{"k": 0}"#.into(),
            ..Default::default()
        };
        match options(Some(o)) {
            Err(Error::Invalid { field, reason }) => {
                assert_eq!(field, "options.gdc_json.k");
                assert!(reason.contains("not in 1..=64"), "{reason}");
            }
            other => panic!("{other:?}"),
        }
        let o = pb::Options {
            outputs: Some(pb::OutputOptions {
                cloud_frame: 9,
                ..Default::default()
            }),
            ..Default::default()
        };
        let e = options(Some(o)).unwrap_err().to_string();
        assert!(e.contains("options.outputs.cloud_frame"), "{e}");
    }
}
