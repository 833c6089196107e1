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

use axum::body::Body;
use axum::extract::{DefaultBodyLimit, Query, Request};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::Deserialize;

use super::admission;
use super::artefact::ArtefactKind;
use super::call::{charge_response, Call, CallHeaders};
use super::error::ApiError;
use super::model_info::ModelDescription;
use super::request_budget::{self, Counted, Drain};
use super::rest_body::{parse, Endpoint};
use super::rest_json::ResponseJson;
use super::State;
use crate::error::{Error, Result};
use crate::service::encode;
use crate::service::engine::Admission;

/// The header carrying a REST request's time budget in milliseconds.
pub(crate) const TIMEOUT_HEADER: &str = "x-request-timeout-ms";

#[derive(Deserialize, Default)]
pub(crate) struct OutputQuery {
    output: Option<String>,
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

/// What a run's payload is: the JSON body's encoded maps, or one artefact.
enum Payload {
    Json(encode::Encoded),
    Artefact(ArtefactKind, Vec<u8>),
}

/// `parse`, which reads the body, or a `ReadTimeout` (408) when the body
/// has not arrived within `limit`.
async fn read_within(
    limit: Duration,
    parse: impl std::future::Future<Output = Result<super::call::Parsed>>,
) -> Result<super::call::Parsed> {
    tokio::time::timeout(limit, parse)
        .await
        .unwrap_or_else(|_| {
            Err(Error::ReadTimeout(format!(
                "the request body did not arrive within {} s (--body-timeout-s)",
                limit.as_secs()
            )))
        })
}

/// The response for a run's payload.
fn respond(id: &str, outcome: &crate::service::Outcome, payload: Payload) -> Response {
    match payload {
        Payload::Artefact(k, bytes) => (
            [
                (header::CONTENT_TYPE, k.content_type().to_string()),
                (
                    header::CONTENT_DISPOSITION,
                    format!("attachment; filename=\"{}\"", k.file_name()),
                ),
            ],
            bytes,
        )
            .into_response(),
        Payload::Json(e) => Json(ResponseJson::new(id, outcome, &e)).into_response(),
    }
}

/// Runs an estimate or correct request through the shared wrapper.
async fn run(state: State, req: Request, endpoint: Endpoint, method: &'static str) -> Response {
    let headers = req.headers().clone();
    let call = Call::new(
        method,
        CallHeaders::read(|k| headers.get(k).and_then(|v| v.to_str().ok())),
    );
    let limit = state.settings.max_message_bytes;
    let query = Query::<OutputQuery>::try_from_uri(req.uri())
        .map(|q| q.0)
        .unwrap_or_default();
    // A bad `output` or deadline header fails the call in the wrapper, so
    // it is logged and counted like any other bad input; so does a full
    // stage or a spent budget, refused here, before the body is read. An
    // admitted request holds its place in the stage it enters first.
    let (kind, deadline) = match ArtefactKind::from_query(query.output.as_deref()) {
        Ok(kind) => (kind, deadline(&headers, call.started)),
        Err(e) => (None, Err(e)),
    };
    let stage = match endpoint {
        Endpoint::Estimate => Admission::Model,
        Endpoint::Correct => Admission::Correction,
    };
    let admitted = deadline.and_then(|d| Ok((d, admission::admit(&state, Some(stage))?)));
    let (deadline, body) = match admitted {
        Err(e) => {
            // Refused: over HTTP/1 the body is dropped as it arrives, so
            // that the client reads the refusal instead of a reset
            // connection (see `discard`); HTTP/2 ends the stream itself.
            let (parts, body) = req.into_parts();
            if parts.version < axum::http::Version::HTTP_2 {
                super::discard::in_background(
                    &parts.headers,
                    body,
                    limit,
                    state.settings.body_timeout,
                );
            }
            let body = futures_util::future::Either::Left(std::future::ready(Err(
                Error::Internal("refused before the body was read".into()),
            )));
            (Err(e), body)
        }
        Ok((d, ticket)) => {
            let lease = ticket.map(|t| admission::Lease::new(t, admission::PLACE_LEASE));
            let slot = state.requests.slot();
            let drain = (req.version() < axum::http::Version::HTTP_2).then_some(Drain {
                max_bytes: limit,
                timeout: state.settings.body_timeout,
            });
            let req = req.map(|b| {
                Body::new(Counted::new(
                    b,
                    slot.clone(),
                    request_budget::plain_refusal,
                    drain,
                ))
            });
            let requests = state.requests.clone();
            let timeout = state.settings.body_timeout;
            let body = async move {
                let parsed = read_within(timeout, parse(req, endpoint)).await;
                // A frame refused by the request budget fails the parse
                // with whatever the parser makes of a broken body: the
                // refusal is the reason.
                let parsed = match parsed {
                    Err(_) if slot.refused() => Err(requests.refusal()),
                    p => p,
                }?;
                Ok((
                    parsed,
                    admission::admitted(lease.as_ref(), Some(slot.take())),
                ))
            };
            (Ok(d), futures_util::future::Either::Right(body))
        }
    };
    let budget = state.budget.clone();
    let (id, result) = call
        .run(
            &state,
            deadline,
            body,
            move |outcome| {
                let payload = match kind {
                    Some(k) => Payload::Artefact(k, k.render(outcome)?),
                    None => Payload::Json(encode::outputs(outcome)?),
                };
                let bytes = match &payload {
                    Payload::Artefact(_, b) => b.len(),
                    // base64: 4 characters for every 3 bytes.
                    Payload::Json(e) => e.bytes().div_ceil(3) * 4,
                };
                let charge = charge_response(&budget, bytes, limit)?;
                Ok((payload, charge))
            },
            |id, outcome, (payload, charge)| {
                let mut resp = respond(id, &outcome, payload);
                // Held until the body has been handed to the connection.
                resp.extensions_mut().insert(charge);
                resp
            },
        )
        .await;
    let mut resp = match result {
        Ok(r) => r,
        Err(e) => ApiError(e).into_response(),
    };
    if let Ok(v) = HeaderValue::from_str(&id) {
        resp.headers_mut().insert("x-request-id", v);
    }
    resp
}

#[utoipa::path(post, tag = "plpp", path = "/v1/estimate",
    params(("output" = Option<String>, Query, description = "depth_png, points_bin or points_ply: one binary artefact instead of JSON"),
           ("x-request-timeout-ms" = Option<u64>, Header, description = "deadline in ms"),
           ("x-request-id" = Option<String>, Header, description = "request id")),
    request_body(description = "JSON (images base64), or multipart/form-data with one part per field",
                 content((super::rest_body::EstimateJson = "application/json"), (super::openapi::EstimateForm = "multipart/form-data"))),
    responses((status = 200, description = "statistics, timings, base64 payloads (or the artefact); with GDC and LiDAR, `self_check` (schema SelfCheck)"),
              (status = 400, body = super::openapi::ErrorEnvelope), (status = 408, body = super::openapi::ErrorEnvelope),
              (status = 401, body = super::openapi::ErrorEnvelope, description = "authentication on, no valid bearer token"),
              (status = 429, body = super::openapi::ErrorEnvelope, headers(("Retry-After" = u32, description = "seconds"))),
              (status = 503, body = super::openapi::ErrorEnvelope, headers(("Retry-After" = u32, description = "seconds")), description = "the response or request budget is spent (--response-budget-mb, --request-budget-mb)"),
              (status = 504, body = super::openapi::ErrorEnvelope), (status = 500, body = super::openapi::ErrorEnvelope)))]
async fn estimate(
    axum::extract::State(state): axum::extract::State<State>,
    req: Request,
) -> Response {
    run(state, req, Endpoint::Estimate, "POST /v1/estimate").await
}

#[utoipa::path(post, tag = "plpp", path = "/v1/correct",
    params(("output" = Option<String>, Query, description = "depth_png, points_bin or points_ply"),
           ("x-request-timeout-ms" = Option<u64>, Header, description = "deadline in ms"),
           ("x-request-id" = Option<String>, Header, description = "request id")),
    request_body(description = "JSON (maps base64), or multipart/form-data with one part per field",
                 content((super::rest_body::CorrectJson = "application/json"), (super::openapi::CorrectForm = "multipart/form-data"))),
    responses((status = 200, description = "corrected depth, statistics, timings; with LiDAR, `self_check` (schema SelfCheck)"),
              (status = 400, body = super::openapi::ErrorEnvelope), (status = 408, body = super::openapi::ErrorEnvelope),
              (status = 401, body = super::openapi::ErrorEnvelope, description = "authentication on, no valid bearer token"),
              (status = 429, body = super::openapi::ErrorEnvelope, headers(("Retry-After" = u32, description = "seconds"))),
              (status = 503, body = super::openapi::ErrorEnvelope, headers(("Retry-After" = u32, description = "seconds")), description = "the response or request budget is spent (--response-budget-mb, --request-budget-mb)"),
              (status = 504, body = super::openapi::ErrorEnvelope), (status = 500, body = super::openapi::ErrorEnvelope)))]
async fn correct(
    axum::extract::State(state): axum::extract::State<State>,
    req: Request,
) -> Response {
    run(state, req, Endpoint::Correct, "POST /v1/correct").await
}

#[utoipa::path(get, tag = "plpp", path = "/v1/model", responses((status = 200, description = "model and batching settings")))]
async fn model(axum::extract::State(state): axum::extract::State<State>) -> Response {
    Json(ModelDescription::of(&state)).into_response()
}

#[utoipa::path(get, tag = "plpp", path = "/healthz", responses((status = 200, description = "alive")))]
async fn healthz() -> &'static str {
    "ok\n"
}

#[utoipa::path(get, tag = "plpp", path = "/readyz", responses((status = 200, description = "model loaded and warmed up"), (status = 503, description = "warming up, draining, or GDC workers stalled (the body says which)")))]
async fn readyz(axum::extract::State(state): axum::extract::State<State>) -> Response {
    let r = state.engine.readiness();
    let status = if r == crate::service::engine::Readiness::Ready {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    (status, format!("{}\n", r.reason())).into_response()
}

#[utoipa::path(get, tag = "plpp", path = "/metrics", responses((status = 200, description = "Prometheus text")))]
async fn metrics(axum::extract::State(state): axum::extract::State<State>) -> Response {
    let ready = state.engine.readiness() == crate::service::engine::Readiness::Ready;
    state.metrics.ready(ready);
    (
        [(header::CONTENT_TYPE, "text/plain; version=0.0.4")],
        state.metrics.render(),
    )
        .into_response()
}

async fn not_found(req: Request) -> Response {
    super::error::http_error(
        StatusCode::NOT_FOUND,
        "NOT_FOUND",
        format!(
            "no route {} {} (the routes are in /openapi.json)",
            req.method(),
            req.uri().path()
        ),
    )
}

async fn method_not_allowed(req: Request) -> Response {
    super::error::http_error(
        StatusCode::METHOD_NOT_ALLOWED,
        "METHOD_NOT_ALLOWED",
        format!(
            "{} is not allowed on {} (see /openapi.json)",
            req.method(),
            req.uri().path()
        ),
    )
}

async fn openapi() -> Response {
    Json(super::openapi::document()).into_response()
}

/// The REST routes; the body limit is the configured message size.
pub(crate) fn router(state: State) -> Router {
    let limit = state.settings.max_message_bytes;
    let gate = super::auth::Gate::of(&state);
    let router = Router::new()
        .route("/v1/estimate", post(estimate))
        .route("/v1/correct", post(correct))
        .route("/v1/model", get(model))
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz))
        .route("/metrics", get(metrics))
        .route("/openapi.json", get(openapi))
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(limit))
        .with_state(state);
    // Outermost: a request without a valid token is refused before its
    // body is read.
    match gate {
        Some(g) => router.layer(axum::middleware::from_fn_with_state(
            g,
            super::auth::rest_layer,
        )),
        None => router,
    }
}

/// Serves REST on `listener` until `shutdown`, then lets in-flight requests finish.
pub(crate) async fn serve(
    state: State,
    listener: tokio::net::TcpListener,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<()> {
    let setup = super::listener::ListenerSetup {
        name: "http",
        limits: state.settings.connections,
        tls: state.tls.clone(),
        metrics: state.metrics.clone(),
    };
    super::listener::serve(listener, router(state), setup, shutdown)
        .await
        .map_err(|e| Error::Internal(format!("HTTP server: {e}")))
}
