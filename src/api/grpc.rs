//! The gRPC front end (package plpp.v1), health and reflection.

use std::pin::Pin;
use std::time::Instant;

use futures_util::{Stream, StreamExt};
use tonic::{Request, Response, Status};
use tracing::{info, info_span, Instrument};

use super::error::{grpc_status, status_label};
use super::proto as pb;
use super::{grpc_deadline, request_id, State};
use crate::camera::StructuredCalibration;
use crate::cloud::Frame;
use crate::error::{Error, Result};
use crate::service::request::{
    CalibInput, CorrectRequest, DepthFormat, DepthInput, EstimateRequest, ImageInput, LidarInput,
    Options, OutputOptions,
};
use crate::service::response::{EncodedCloud, EncodedDepth, PipelineResult, Statistics};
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

fn options(o: Option<pb::Options>) -> Result<Options> {
    let Some(o) = o else {
        return Ok(Options::default());
    };
    let mut out = Options {
        gdc: o.gdc.unwrap_or(true),
        simulate_beams: (o.simulate_beams != 0).then_some(o.simulate_beams),
        holdout_fraction: o.holdout_fraction,
        holdout_seed: o.holdout_seed,
        ..Options::default()
    };
    if !o.gdc_json.trim().is_empty() {
        out.gdc_options = serde_json::from_str(&o.gdc_json)
            .map_err(|e| Error::invalid("options.gdc_json", e.to_string()))?;
    }
    if let Some(p) = o.outputs {
        let d = OutputOptions::default();
        out.outputs = OutputOptions {
            depth: p.depth.unwrap_or(d.depth),
            corrected_depth: p.corrected_depth.unwrap_or(d.corrected_depth),
            points: p.points,
            depth_format: depth_format("options.outputs.depth_format", p.depth_format)?
                .unwrap_or(d.depth_format),
            cloud_frame: match pb::CloudFrame::try_from(p.cloud_frame) {
                Ok(pb::CloudFrame::Lidar) => Frame::Lidar,
                Ok(pb::CloudFrame::Camera) => Frame::Camera,
                Err(_) => {
                    return Err(Error::invalid(
                        "options.outputs.cloud_frame",
                        format!("unknown frame {}", p.cloud_frame),
                    ))
                }
            },
            cloud_colour: p.cloud_colour,
            sparsify_width: (p.sparsify_width != 0).then_some(p.sparsify_width as usize),
            max_points: (p.max_points != 0).then_some(p.max_points as usize),
            max_depth: p.max_depth.unwrap_or(d.max_depth),
        };
    }
    Ok(out)
}

fn ground_truth(b: Vec<u8>) -> Option<Vec<u8>> {
    (!b.is_empty()).then_some(b)
}

/// A protobuf request as a pipeline request.
pub fn estimate_request(r: pb::EstimateRequest) -> Result<EstimateRequest> {
    Ok(EstimateRequest {
        request_id: request_id(&r.request_id),
        left: image("left", r.left)?,
        right: image("right", r.right)?,
        calib: calib(r.calib)?,
        lidar: lidar(r.lidar)?,
        ground_truth: ground_truth(r.ground_truth_points),
        options: options(r.options)?,
    })
}

fn correct_request(r: pb::CorrectRequest) -> Result<CorrectRequest> {
    Ok(CorrectRequest {
        request_id: request_id(&r.request_id),
        depth: depth_input("depth", r.depth.ok_or_else(|| missing("depth"))?)?,
        calib: calib(r.calib)?,
        lidar: lidar(r.lidar)?.ok_or_else(|| missing("lidar"))?,
        ground_truth: ground_truth(r.ground_truth_points),
        left: r.left.map(|l| image("left", Some(l))).transpose()?,
        options: options(r.options)?,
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

fn pb_range(r: Option<RangeStats>) -> Option<pb::RangeStats> {
    r.map(|r| pb::RangeStats {
        bins: r.bins.iter().map(pb_bin).collect(),
        all: Some(pb_bin(&r.all)),
    })
}

fn pb_stats(s: Statistics) -> pb::Statistics {
    pb::Statistics {
        stereo_vs_lidar: pb_range(s.stereo_vs_lidar),
        stereo_vs_holdout: pb_range(s.stereo_vs_holdout),
        corrected_vs_holdout: pb_range(s.corrected_vs_holdout),
        stereo_vs_ground_truth: pb_range(s.stereo_vs_ground_truth),
        corrected_vs_ground_truth: pb_range(s.corrected_vs_ground_truth),
    }
}

fn pb_timings(r: &PipelineResult) -> pb::Timings {
    let t = &r.timings;
    pb::Timings {
        decode_ms: t.decode_ms,
        queue_ms: t.queue_ms,
        model_ms: t.model_ms,
        gdc_ms: t.gdc_ms,
        encode_ms: t.encode_ms,
        total_ms: t.total_ms,
        batch_size: t.batch_size as u32,
    }
}

fn diag_json(r: &PipelineResult) -> String {
    r.gdc_diagnostics
        .as_ref()
        .map(|v| v.to_string())
        .unwrap_or_default()
}

/// A pipeline result as a protobuf response.
pub fn estimate_response(r: PipelineResult) -> pb::EstimateResponse {
    pb::EstimateResponse {
        timings: Some(pb_timings(&r)),
        gdc_diagnostics_json: diag_json(&r),
        request_id: r.request_id,
        model_name: r.model_name,
        model_version: r.model_version,
        depth: r.depth.map(pb_depth),
        corrected_depth: r.corrected_depth.map(pb_depth),
        points: r.points.map(pb_cloud),
        stats: Some(pb_stats(r.stats)),
        warnings: r.warnings,
        error: None,
    }
}

fn correct_response(r: PipelineResult) -> pb::CorrectResponse {
    pb::CorrectResponse {
        timings: Some(pb_timings(&r)),
        gdc_diagnostics_json: diag_json(&r),
        request_id: r.request_id,
        corrected_depth: r.corrected_depth.map(pb_depth),
        points: r.points.map(pb_cloud),
        stats: Some(pb_stats(r.stats)),
        warnings: r.warnings,
    }
}

/// The deadline of a call, from its `grpc-timeout` header, brought forward
/// by a small margin: tonic's transport cancels the call itself at the
/// exact deadline (as CANCELLED), so answering DEADLINE_EXCEEDED a little
/// earlier is what lets the caller see the true reason.
fn deadline<T>(req: &Request<T>) -> Option<Instant> {
    let now = Instant::now();
    let d = req
        .metadata()
        .get("grpc-timeout")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| grpc_deadline(v, now))?;
    let margin = ((d - now) / 10).min(std::time::Duration::from_millis(10));
    Some(d - margin)
}

/// The `x-request-id` metadata of a call ("" when absent); the request's
/// own `request_id` field wins over it.
fn metadata_id<T>(req: &Request<T>) -> String {
    req.metadata()
        .get("x-request-id")
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_string()
}

/// Runs `work` within the call's deadline: the pipeline refuses stages that
/// start late; this also bounds a stage that ends late.
async fn within<T>(
    deadline: Option<Instant>,
    work: impl std::future::Future<Output = Result<T>>,
) -> Result<T> {
    match deadline {
        Some(d) => tokio::time::timeout_at(d.into(), work)
            .await
            .unwrap_or_else(|_| {
                Err(Error::DeadlineExceeded(
                    "deadline passed during the request".into(),
                ))
            }),
        None => work.await,
    }
}

#[derive(Clone)]
pub struct PlppService {
    state: State,
}

impl PlppService {
    async fn estimate_one(
        &self,
        r: pb::EstimateRequest,
        deadline: Option<Instant>,
        method: &'static str,
    ) -> Result<pb::EstimateResponse> {
        let t0 = Instant::now();
        let req = estimate_request(r);
        let id = req
            .as_ref()
            .map(|r| r.request_id.clone())
            .unwrap_or_else(|_| request_id(""));
        let span = info_span!("request", id = %id, method);
        let pipeline = self.state.pipeline.clone();
        let res = async move {
            let req = req?;
            let mut out = within(deadline, pipeline.estimate(req, deadline, None)).await?;
            out.request_id = id;
            Ok(out)
        }
        .instrument(span.clone())
        .await;
        self.finish(method, &span, t0, &res);
        res.map(estimate_response)
    }

    fn finish<T>(&self, method: &str, span: &tracing::Span, t0: Instant, res: &Result<T>) {
        let status = res.as_ref().map_or_else(status_label, |_| "OK");
        let secs = t0.elapsed().as_secs_f64();
        self.state.pipeline.metrics.request(method, status, secs);
        span.in_scope(|| match res {
            Ok(_) => info!(status, ms = secs * 1e3, "done"),
            Err(e) => info!(status, ms = secs * 1e3, error = %e, "failed"),
        });
    }
}

type ResponseStream =
    Pin<Box<dyn Stream<Item = std::result::Result<pb::EstimateResponse, Status>> + Send>>;

#[tonic::async_trait]
impl pb::plpp_server::Plpp for PlppService {
    async fn estimate(
        &self,
        request: Request<pb::EstimateRequest>,
    ) -> std::result::Result<Response<pb::EstimateResponse>, Status> {
        let deadline = deadline(&request);
        let header_id = metadata_id(&request);
        let mut r = request.into_inner();
        if r.request_id.is_empty() {
            r.request_id = header_id;
        }
        self.estimate_one(r, deadline, "Estimate")
            .await
            .map(Response::new)
            .map_err(|e| grpc_status(&e))
    }

    type EstimateStreamStream = ResponseStream;

    async fn estimate_stream(
        &self,
        request: Request<tonic::Streaming<pb::EstimateRequest>>,
    ) -> std::result::Result<Response<ResponseStream>, Status> {
        let deadline = deadline(&request);
        let window = self.state.config.stream_window();
        let svc = self.clone();
        let inbound = request.into_inner();
        // `buffered` keeps request order and polls at most `window` requests
        // at once, so they can share model batches; it reads no further
        // ahead, which lets HTTP/2 flow control push back on the client.
        let out = inbound
            .map(move |msg| {
                let svc = svc.clone();
                async move {
                    match msg {
                        Ok(r) => {
                            let id = r.request_id.clone();
                            Ok(svc
                                .estimate_one(r, deadline, "EstimateStream")
                                .await
                                .unwrap_or_else(|e| {
                                    let body = super::error::ErrorBody::from_error(&e);
                                    pb::EstimateResponse {
                                        request_id: id,
                                        error: Some(pb::ErrorDetail {
                                            code: body.code.into(),
                                            field: body.field,
                                            message: body.message,
                                        }),
                                        ..Default::default()
                                    }
                                }))
                        }
                        Err(status) => Err(status),
                    }
                }
            })
            .buffered(window);
        Ok(Response::new(Box::pin(out)))
    }

    async fn correct(
        &self,
        request: Request<pb::CorrectRequest>,
    ) -> std::result::Result<Response<pb::CorrectResponse>, Status> {
        let deadline = deadline(&request);
        let t0 = Instant::now();
        let header_id = metadata_id(&request);
        let mut r = request.into_inner();
        if r.request_id.is_empty() {
            r.request_id = header_id;
        }
        let req = correct_request(r);
        let id = req
            .as_ref()
            .map(|r| r.request_id.clone())
            .unwrap_or_else(|_| request_id(""));
        let span = info_span!("request", id = %id, method = "Correct");
        let pipeline = self.state.pipeline.clone();
        let res = async move {
            let req = req?;
            let mut out = within(deadline, pipeline.correct(req, deadline, None)).await?;
            out.request_id = id;
            Ok(out)
        }
        .instrument(span.clone())
        .await;
        self.finish("Correct", &span, t0, &res);
        res.map(|r| Response::new(correct_response(r)))
            .map_err(|e| grpc_status(&e))
    }

    async fn get_model_info(
        &self,
        _request: Request<pb::GetModelInfoRequest>,
    ) -> std::result::Result<Response<pb::ModelInfo>, Status> {
        Ok(Response::new(model_info(&self.state)))
    }
}

/// The model and batching settings (also served by REST `/v1/model`).
pub fn model_info(state: &State) -> pb::ModelInfo {
    let b = &state.pipeline.batcher;
    let i = b.info();
    let s = b.settings();
    pb::ModelInfo {
        name: i.name.clone(),
        version: i.version.clone(),
        kind: i.kind.clone(),
        input_height: i.input_height as u32,
        input_width: i.input_width as u32,
        size_multiple: i.size_multiple as u32,
        dynamic_shape: i.dynamic_shape,
        depth_min: i.depth_min,
        depth_max: i.depth_max,
        weights: i.weights.clone(),
        license: i.license.clone(),
        max_batch_size: s.max_batch_size as u32,
        max_queue_delay_ms: s.max_queue_delay.as_millis() as u32,
        queue_capacity: s.capacity as u32,
        gdc_workers: state.pipeline.gdc.size() as u32,
        stream_window: state.config.stream_window() as u32,
        max_message_bytes: state.config.max_message_bytes() as u64,
    }
}

/// Serves gRPC on `listener` until `shutdown`: the plpp service, the
/// standard health service (SERVING once the model is warmed up) and
/// reflection.
pub fn serve(
    state: State,
    listener: tokio::net::TcpListener,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<impl std::future::Future<Output = Result<()>>> {
    let limit = state.config.max_message_bytes();
    let svc = pb::plpp_server::PlppServer::new(PlppService {
        state: state.clone(),
    })
    .max_decoding_message_size(limit)
    .max_encoding_message_size(limit);
    let (reporter, health) = tonic_health::server::health_reporter();
    let reflection = || {
        tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(pb::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
    };
    let reflection_v1 = reflection()
        .build_v1()
        .map_err(|e| Error::Model(format!("reflection service: {e}")))?;
    // grpcurl before 1.9 and many other tools speak only v1alpha.
    let reflection_v1alpha = reflection()
        .build_v1alpha()
        .map_err(|e| Error::Model(format!("reflection service: {e}")))?;
    let pipeline = state.pipeline.clone();
    let watcher = tokio::spawn(async move {
        reporter
            .set_not_serving::<pb::plpp_server::PlppServer<PlppService>>()
            .await;
        while !pipeline.batcher.is_ready() {
            tokio::time::sleep(std::time::Duration::from_millis(20)).await;
        }
        reporter
            .set_serving::<pb::plpp_server::PlppServer<PlppService>>()
            .await;
        // Keep the reporter (and so the health status) alive while serving.
        std::future::pending::<()>().await;
    });
    let incoming = tokio_stream::wrappers::TcpListenerStream::new(listener);
    Ok(async move {
        let r = tonic::transport::Server::builder()
            .add_service(health)
            .add_service(reflection_v1)
            .add_service(reflection_v1alpha)
            .add_service(svc)
            .serve_with_incoming_shutdown(incoming, shutdown)
            .await
            .map_err(|e| Error::Model(format!("gRPC server: {e}")));
        watcher.abort();
        r
    })
}
