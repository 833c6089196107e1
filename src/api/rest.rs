//! The REST front end (axum) under `/v1/`, plus `/healthz`, `/readyz`,
//! `/metrics` and `/openapi.json`.
//!
//! `POST /v1/estimate` and `POST /v1/correct` accept `multipart/form-data`
//! (file parts `left`, `right`, `calib`, `lidar` (KITTI .bin),
//! `lidar_depth` (sparse depth PNG16/.npy), `ground_truth` (.bin), `depth`
//! (correct), and a JSON `options` part) or `application/json` (bytes as
//! base64). They answer JSON, or with `?output=depth_png|points_bin|points_ply`
//! that one binary artefact. A deadline is given with the
//! `x-request-timeout-ms` header; the request id with `x-request-id`.

use std::time::{Duration, Instant};

use axum::body::Bytes;
use axum::extract::{DefaultBodyLimit, FromRequest, Multipart, Query, Request};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::Deserialize;
use tracing::{info, info_span, Instrument};

use super::error::{status_label, ApiError};
use super::{request_id, State};
use crate::error::{Error, Result};
use crate::service::request::{
    CalibInput, CorrectRequest, DepthInput, EstimateRequest, ImageInput, LidarInput, Options,
};
use crate::service::response::{ArtefactKind, PipelineResult};

/// The header carrying a REST request's time budget in milliseconds.
pub const TIMEOUT_HEADER: &str = "x-request-timeout-ms";

#[derive(Deserialize, Default)]
pub struct OutputQuery {
    output: Option<String>,
}

/// An image in a JSON body: base64 PNG/JPEG, or raw RGB8.
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(untagged)]
pub enum ImageJson {
    Encoded(String),
    Raw {
        width: usize,
        height: usize,
        rgb: String,
    },
}

/// `POST /v1/estimate` as JSON.
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct EstimateJson {
    #[serde(default)]
    pub request_id: String,
    pub left: ImageJson,
    pub right: ImageJson,
    /// KITTI calibration text, or `{fu, fv, cu, cv, bx, by, baseline, velo_to_rect}`.
    #[schema(value_type = Object)]
    pub calib: serde_json::Value,
    /// base64 KITTI .bin scan.
    pub lidar: Option<String>,
    /// base64 sparse depth map (PNG16 or .npy), instead of `lidar`.
    pub lidar_depth: Option<String>,
    /// base64 KITTI .bin full scan for evaluation.
    pub ground_truth: Option<String>,
    #[serde(default)]
    pub options: Options,
}

/// `POST /v1/correct` as JSON.
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CorrectJson {
    #[serde(default)]
    pub request_id: String,
    /// base64 depth map: PNG16 or .npy.
    pub depth: String,
    #[schema(value_type = Object)]
    pub calib: serde_json::Value,
    pub lidar: Option<String>,
    pub lidar_depth: Option<String>,
    pub ground_truth: Option<String>,
    /// Optional left image, to colour the cloud.
    pub left: Option<ImageJson>,
    #[serde(default)]
    pub options: Options,
}

fn b64(field: &str, s: &str) -> Result<Vec<u8>> {
    use base64::Engine;
    base64::engine::general_purpose::STANDARD
        .decode(s.trim())
        .map_err(|e| Error::invalid(field, format!("not base64: {e}")))
}

fn image_json(field: &str, i: ImageJson) -> Result<ImageInput> {
    Ok(match i {
        ImageJson::Encoded(s) => ImageInput::Encoded(b64(field, &s)?),
        ImageJson::Raw { width, height, rgb } => ImageInput::Raw {
            width,
            height,
            rgb: b64(&format!("{field}.rgb"), &rgb)?,
        },
    })
}

fn calib_json(v: serde_json::Value) -> Result<CalibInput> {
    serde_json::from_value(v).map_err(|e| {
        Error::invalid(
            "calib",
            format!("neither KITTI calibration text nor structured fields: {e}"),
        )
    })
}

fn sniffed_depth(data: Vec<u8>) -> DepthInput {
    DepthInput {
        format: None,
        width: 0,
        height: 0,
        data,
    }
}

fn lidar_json(points: Option<String>, depth: Option<String>) -> Result<Option<LidarInput>> {
    match (points, depth) {
        (Some(_), Some(_)) => Err(Error::invalid(
            "lidar",
            "give lidar or lidar_depth, not both",
        )),
        (Some(p), None) => Ok(Some(LidarInput::Points(b64("lidar", &p)?))),
        (None, Some(d)) => Ok(Some(LidarInput::SparseDepth(sniffed_depth(b64(
            "lidar_depth",
            &d,
        )?)))),
        (None, None) => Ok(None),
    }
}

/// The parts of a multipart body, by name.
#[derive(Default)]
struct Parts {
    request_id: String,
    left: Option<Vec<u8>>,
    right: Option<Vec<u8>>,
    calib: Option<String>,
    lidar: Option<Vec<u8>>,
    lidar_depth: Option<Vec<u8>>,
    ground_truth: Option<Vec<u8>>,
    depth: Option<Vec<u8>>,
    options: Options,
}

/// A multipart error; over the body limit it names the limit, not the part
/// that happened to cross it.
fn multipart_err(part: &str, e: axum::extract::multipart::MultipartError) -> Error {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        Error::invalid(
            "body",
            "request larger than the message size limit (--max-message-mb, PLPP_MAX_MESSAGE_MB)",
        )
    } else {
        Error::invalid(part, e.body_text())
    }
}

async fn read_parts(mut mp: Multipart) -> Result<Parts> {
    let mut p = Parts::default();
    loop {
        let field = mp
            .next_field()
            .await
            .map_err(|e| multipart_err("multipart", e))?;
        let Some(field) = field else { break };
        let name = field.name().unwrap_or("").to_string();
        let data: Bytes = field.bytes().await.map_err(|e| multipart_err(&name, e))?;
        let data = data.to_vec();
        match name.as_str() {
            "request_id" => p.request_id = String::from_utf8_lossy(&data).into_owned(),
            "left" => p.left = Some(data),
            "right" => p.right = Some(data),
            "calib" => {
                p.calib = Some(
                    String::from_utf8(data)
                        .map_err(|_| Error::invalid("calib", "not UTF-8 text"))?,
                )
            }
            "lidar" => p.lidar = Some(data),
            "lidar_depth" => p.lidar_depth = Some(data),
            "ground_truth" => p.ground_truth = Some(data),
            "depth" => p.depth = Some(data),
            "options" => {
                p.options = serde_json::from_slice(&data)
                    .map_err(|e| Error::invalid("options", e.to_string()))?
            }
            other => {
                return Err(Error::invalid(
                    other,
                    "unknown part (known: left, right, calib, lidar, lidar_depth, ground_truth, depth, options, request_id)",
                ))
            }
        }
    }
    Ok(p)
}

fn calib_text(text: String) -> CalibInput {
    // A JSON object part is the structured form; anything else is KITTI text.
    match serde_json::from_str::<crate::camera::StructuredCalibration>(&text) {
        Ok(s) => CalibInput::Structured(s),
        Err(_) => CalibInput::KittiText(text),
    }
}

fn parts_lidar(p: &mut Parts) -> Result<Option<LidarInput>> {
    match (p.lidar.take(), p.lidar_depth.take()) {
        (Some(_), Some(_)) => Err(Error::invalid(
            "lidar",
            "give lidar or lidar_depth, not both",
        )),
        (Some(b), None) => Ok(Some(LidarInput::Points(b))),
        (None, Some(d)) => Ok(Some(LidarInput::SparseDepth(sniffed_depth(d)))),
        (None, None) => Ok(None),
    }
}

fn is_multipart(headers: &HeaderMap) -> bool {
    headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("multipart/form-data"))
}

async fn json_body<T: serde::de::DeserializeOwned>(req: Request) -> Result<T> {
    let bytes = Bytes::from_request(req, &()).await.map_err(|e| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            Error::invalid(
                "body",
                "request larger than the message size limit (--max-message-mb, PLPP_MAX_MESSAGE_MB)",
            )
        } else {
            Error::invalid("body", e.body_text())
        }
    })?;
    serde_json::from_slice(&bytes).map_err(|e| Error::invalid("body", e.to_string()))
}

async fn estimate_request(req: Request) -> Result<EstimateRequest> {
    let missing = |f: &str| Error::invalid(f, "missing");
    if is_multipart(req.headers()) {
        let mp = Multipart::from_request(req, &())
            .await
            .map_err(|e| Error::invalid("multipart", e.body_text()))?;
        let mut p = read_parts(mp).await?;
        let lidar = parts_lidar(&mut p)?;
        Ok(EstimateRequest {
            request_id: p.request_id,
            left: ImageInput::Encoded(p.left.ok_or_else(|| missing("left"))?),
            right: ImageInput::Encoded(p.right.ok_or_else(|| missing("right"))?),
            calib: calib_text(p.calib.ok_or_else(|| missing("calib"))?),
            lidar,
            ground_truth: p.ground_truth,
            options: p.options,
        })
    } else {
        let j: EstimateJson = json_body(req).await?;
        Ok(EstimateRequest {
            request_id: j.request_id,
            left: image_json("left", j.left)?,
            right: image_json("right", j.right)?,
            calib: calib_json(j.calib)?,
            lidar: lidar_json(j.lidar, j.lidar_depth)?,
            ground_truth: j
                .ground_truth
                .map(|g| b64("ground_truth", &g))
                .transpose()?,
            options: j.options,
        })
    }
}

async fn correct_request(req: Request) -> Result<CorrectRequest> {
    let missing = |f: &str| Error::invalid(f, "missing");
    if is_multipart(req.headers()) {
        let mp = Multipart::from_request(req, &())
            .await
            .map_err(|e| Error::invalid("multipart", e.body_text()))?;
        let mut p = read_parts(mp).await?;
        let lidar = parts_lidar(&mut p)?.ok_or_else(|| missing("lidar"))?;
        Ok(CorrectRequest {
            request_id: p.request_id,
            depth: sniffed_depth(p.depth.ok_or_else(|| missing("depth"))?),
            calib: calib_text(p.calib.ok_or_else(|| missing("calib"))?),
            lidar,
            ground_truth: p.ground_truth,
            left: p.left.map(ImageInput::Encoded),
            options: p.options,
        })
    } else {
        let j: CorrectJson = json_body(req).await?;
        Ok(CorrectRequest {
            request_id: j.request_id,
            depth: sniffed_depth(b64("depth", &j.depth)?),
            calib: calib_json(j.calib)?,
            lidar: lidar_json(j.lidar, j.lidar_depth)?.ok_or_else(|| missing("lidar"))?,
            ground_truth: j
                .ground_truth
                .map(|g| b64("ground_truth", &g))
                .transpose()?,
            left: j.left.map(|l| image_json("left", l)).transpose()?,
            options: j.options,
        })
    }
}

fn deadline(headers: &HeaderMap, now: Instant) -> Result<Option<Instant>> {
    let Some(v) = headers.get(TIMEOUT_HEADER) else {
        return Ok(None);
    };
    let ms: u64 = v
        .to_str()
        .ok()
        .and_then(|s| s.trim().parse().ok())
        .ok_or_else(|| Error::invalid(TIMEOUT_HEADER, "not a whole number of milliseconds"))?;
    Ok(now.checked_add(Duration::from_millis(ms)))
}

fn artefact(q: &OutputQuery) -> Result<Option<ArtefactKind>> {
    match q.output.as_deref() {
        None | Some("json") => Ok(None),
        Some(s) => ArtefactKind::parse(s).map(Some).ok_or_else(|| {
            Error::invalid(
                "output",
                format!("'{s}': use depth_png, points_bin or points_ply"),
            )
        }),
    }
}

fn header_id(headers: &HeaderMap) -> String {
    headers
        .get("x-request-id")
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_string()
}

fn respond(result: PipelineResult) -> Response {
    let id = HeaderValue::from_str(&result.request_id).ok();
    let mut resp = match &result.artefact {
        Some(a) => (
            [
                (header::CONTENT_TYPE, a.kind.content_type().to_string()),
                (
                    header::CONTENT_DISPOSITION,
                    format!("attachment; filename=\"{}\"", a.kind.file_name()),
                ),
            ],
            a.bytes.clone(),
        )
            .into_response(),
        None => Json(&result).into_response(),
    };
    if let Some(id) = id {
        resp.headers_mut().insert("x-request-id", id);
    }
    resp
}

/// Runs one request with its deadline, span, log line and metrics.
async fn handle<R, F, Fut>(
    state: &State,
    method: &'static str,
    headers: &HeaderMap,
    query: &OutputQuery,
    parse: F,
    run: impl FnOnce(R, Option<Instant>, Option<ArtefactKind>) -> Fut,
) -> Response
where
    F: std::future::Future<Output = Result<(String, R)>>,
    Fut: std::future::Future<Output = Result<PipelineResult>>,
{
    let t0 = Instant::now();
    let hid = header_id(headers);
    let res: Result<PipelineResult> = async {
        let deadline = deadline(headers, t0)?;
        let kind = artefact(query)?;
        let (body_id, req) = parse.await?;
        let id = request_id(if hid.is_empty() { &body_id } else { &hid });
        let span = info_span!("request", id = %id, method);
        let work = async {
            let mut out = match deadline {
                Some(d) => tokio::time::timeout_at(d.into(), run(req, deadline, kind))
                    .await
                    .unwrap_or_else(|_| {
                        Err(Error::DeadlineExceeded(
                            "deadline passed during the request".into(),
                        ))
                    })?,
                None => run(req, deadline, kind).await?,
            };
            out.request_id = id.clone();
            Ok(out)
        };
        let r = work.instrument(span.clone()).await;
        let secs = t0.elapsed().as_secs_f64();
        span.in_scope(|| match &r {
            Ok(_) => info!(status = "OK", ms = secs * 1e3, "done"),
            Err(e) => info!(status = status_label(e), ms = secs * 1e3, error = %e, "failed"),
        });
        r
    }
    .await;
    let status = res.as_ref().map_or_else(status_label, |_| "OK");
    state
        .pipeline
        .metrics
        .request(method, status, t0.elapsed().as_secs_f64());
    match res {
        Ok(r) => respond(r),
        Err(e) => ApiError(e).into_response(),
    }
}

#[utoipa::path(post, tag = "plpp", path = "/v1/estimate",
    params(("output" = Option<String>, Query, description = "depth_png, points_bin or points_ply: one binary artefact instead of JSON"),
           ("x-request-timeout-ms" = Option<u64>, Header, description = "deadline in ms"),
           ("x-request-id" = Option<String>, Header, description = "request id")),
    request_body(content = EstimateJson, description = "JSON, or multipart/form-data with parts left, right, calib, lidar | lidar_depth, ground_truth, options (JSON)",
                 content_type = "application/json"),
    responses((status = 200, description = "statistics, timings, base64 payloads (or the artefact)"),
              (status = 400, body = super::openapi::ErrorEnvelope), (status = 429, body = super::openapi::ErrorEnvelope),
              (status = 504, body = super::openapi::ErrorEnvelope), (status = 500, body = super::openapi::ErrorEnvelope)))]
async fn estimate(
    axum::extract::State(state): axum::extract::State<State>,
    req: Request,
) -> Response {
    let headers = req.headers().clone();
    let query = Query::<OutputQuery>::try_from_uri(req.uri())
        .map(|q| q.0)
        .unwrap_or_default();
    let pipeline = state.pipeline.clone();
    let parse = async move {
        let r = estimate_request(req).await?;
        Ok((r.request_id.clone(), r))
    };
    handle(
        &state,
        "POST /v1/estimate",
        &headers,
        &query,
        parse,
        |r, d, k| async move { pipeline.estimate(r, d, k).await },
    )
    .await
}

#[utoipa::path(post, tag = "plpp", path = "/v1/correct",
    params(("output" = Option<String>, Query, description = "depth_png, points_bin or points_ply"),
           ("x-request-timeout-ms" = Option<u64>, Header, description = "deadline in ms")),
    request_body(content = CorrectJson, description = "JSON, or multipart/form-data with parts depth, calib, lidar | lidar_depth, ground_truth, left, options",
                 content_type = "application/json"),
    responses((status = 200, description = "corrected depth, statistics, timings"),
              (status = 400, body = super::openapi::ErrorEnvelope), (status = 504, body = super::openapi::ErrorEnvelope)))]
async fn correct(
    axum::extract::State(state): axum::extract::State<State>,
    req: Request,
) -> Response {
    let headers = req.headers().clone();
    let query = Query::<OutputQuery>::try_from_uri(req.uri())
        .map(|q| q.0)
        .unwrap_or_default();
    let pipeline = state.pipeline.clone();
    let parse = async move {
        let r = correct_request(req).await?;
        Ok((r.request_id.clone(), r))
    };
    handle(
        &state,
        "POST /v1/correct",
        &headers,
        &query,
        parse,
        |r, d, k| async move { pipeline.correct(r, d, k).await },
    )
    .await
}

#[utoipa::path(get, tag = "plpp", path = "/v1/model", responses((status = 200, description = "model and batching settings")))]
async fn model(axum::extract::State(state): axum::extract::State<State>) -> Response {
    let i = super::grpc::model_info(&state);
    Json(serde_json::json!({
        "name": i.name, "version": i.version, "kind": i.kind,
        "input_height": i.input_height, "input_width": i.input_width,
        "size_multiple": i.size_multiple, "dynamic_shape": i.dynamic_shape,
        "depth_min": i.depth_min, "depth_max": i.depth_max,
        "weights": i.weights, "license": i.license,
        "max_batch_size": i.max_batch_size, "max_queue_delay_ms": i.max_queue_delay_ms,
        "queue_capacity": i.queue_capacity, "gdc_workers": i.gdc_workers,
        "stream_window": i.stream_window, "max_message_bytes": i.max_message_bytes,
    }))
    .into_response()
}

#[utoipa::path(get, tag = "plpp", path = "/healthz", responses((status = 200, description = "alive")))]
async fn healthz() -> &'static str {
    "ok\n"
}

#[utoipa::path(get, tag = "plpp", path = "/readyz", responses((status = 200, description = "model loaded and warmed up"), (status = 503, description = "not yet")))]
async fn readyz(axum::extract::State(state): axum::extract::State<State>) -> Response {
    if state.pipeline.batcher.is_ready() {
        (StatusCode::OK, "ready\n").into_response()
    } else {
        (StatusCode::SERVICE_UNAVAILABLE, "warming up\n").into_response()
    }
}

#[utoipa::path(get, tag = "plpp", path = "/metrics", responses((status = 200, description = "Prometheus text")))]
async fn metrics(axum::extract::State(state): axum::extract::State<State>) -> Response {
    (
        [(header::CONTENT_TYPE, "text/plain; version=0.0.4")],
        state.pipeline.metrics.render(),
    )
        .into_response()
}

async fn openapi() -> Response {
    Json(super::openapi::document()).into_response()
}

/// The REST routes; the body limit is the configured message size.
pub fn router(state: State) -> Router {
    let limit = state.config.max_message_bytes();
    Router::new()
        .route("/v1/estimate", post(estimate))
        .route("/v1/correct", post(correct))
        .route("/v1/model", get(model))
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
        .route("/metrics", get(metrics))
        .route("/openapi.json", get(openapi))
        .layer(DefaultBodyLimit::max(limit))
        .with_state(state)
}

/// Serves REST on `listener` until `shutdown`, then lets in-flight requests finish.
pub async fn serve(
    state: State,
    listener: tokio::net::TcpListener,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<()> {
    axum::serve(listener, router(state))
        .with_graceful_shutdown(shutdown)
        .await
        .map_err(|e| Error::Model(format!("HTTP server: {e}")))
}
