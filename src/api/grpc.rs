//! The gRPC front end (package plpp.v1), health and reflection.

use std::pin::Pin;
use std::time::Instant;

use futures_util::{Stream, StreamExt};
use tonic::{Request, Response, Status};

use super::admission;
use super::call::{charge_response, Call, CallHeaders, Parsed};
use super::error::grpc_status;
use super::grpc_convert::{
    correct_job, correct_response, estimate_job, estimate_response, model_info,
};
use super::model_info::ModelDescription;
use super::proto as pb;
use super::response_budget::Charge;
use super::stream_sweeps::StreamSweeps;
use super::{grpc_deadline, State};
use crate::error::{Error, Result};
use crate::service::encode::{self, Encoded};
use crate::service::engine::{Admitted, Readiness};
use crate::service::Outcome;

/// When a call's headers arrived (stamped before the body is read).
#[derive(Clone, Copy)]
struct Arrived(Instant);

/// The deadline of a call: its `grpc-timeout` counted from the arrival of
/// its headers (the client counts from sending them, not from when its
/// body finished uploading), brought forward by a margin (a tenth of the
/// timeout, at most 100 ms: room for a loaded server's answer) so that the
/// server's DEADLINE_EXCEEDED reaches the client before its own timer
/// turns the call into a local "cancelled".
fn deadline<T>(req: &Request<T>) -> Option<Instant> {
    let arrived = req
        .extensions()
        .get::<Arrived>()
        .map_or_else(Instant::now, |a| a.0);
    let d = req
        .metadata()
        .get("grpc-timeout")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| grpc_deadline(v, arrived))?;
    let margin =
        (d.saturating_duration_since(arrived) / 10).min(std::time::Duration::from_millis(100));
    Some(d - margin)
}

/// The `x-request-id` metadata of a call ("" when absent), which wins over
/// the request's own `request_id` field (see [`super::call`]), and its
/// client tag.
fn call_headers<T>(req: &Request<T>) -> CallHeaders {
    CallHeaders::read(|k| req.metadata().get(k).and_then(|v| v.to_str().ok()))
}

#[derive(Clone)]
pub(crate) struct PlppService {
    state: State,
}

impl PlppService {
    /// One call through the shared wrapper: `job` converts the message,
    /// `respond` builds the response from the outcome and its payloads;
    /// `admitted` is what the admission layer gave the call (its place,
    /// its message's bytes in the request budget). The response comes with
    /// its share of the response budget.
    #[allow(clippy::too_many_arguments)]
    async fn run<R, T>(
        &self,
        method: &'static str,
        headers: CallHeaders,
        deadline: Option<Instant>,
        message: R,
        admitted: Admitted,
        job: fn(R) -> Result<Parsed>,
        respond: fn(&str, Outcome, Encoded) -> T,
    ) -> (String, Result<(T, Charge)>) {
        let limit = self.state.settings.max_message_bytes;
        let budget = self.state.budget.clone();
        Call::new(method, headers)
            .run(
                &self.state,
                self.state.budget.admit().map(|()| deadline),
                async move { job(message).map(|p| (p, admitted)) },
                move |outcome| {
                    let e = encode::outputs(outcome)?;
                    // Statistics and diagnostics add little beside the payloads.
                    let charge = charge_response(&budget, e.bytes(), limit)?;
                    Ok((e, charge))
                },
                move |id, outcome, (e, charge)| (respond(id, outcome, e), charge),
            )
            .await
    }

    /// A unary call: the response, or the error as a status.
    async fn unary<R, T>(
        &self,
        method: &'static str,
        request: Request<R>,
        job: fn(R) -> Result<Parsed>,
        respond: fn(&str, Outcome, Encoded) -> T,
    ) -> std::result::Result<Response<T>, Status> {
        let deadline = deadline(&request);
        let headers = call_headers(&request);
        let lease = admission::grpc_lease(&request);
        // The message is decoded: what its body charged moves to the job.
        let raw = admission::grpc_slot(&request).map(|s| s.take());
        let admitted = admission::admitted(lease.as_ref(), raw);
        self.run(
            method,
            headers,
            deadline,
            request.into_inner(),
            admitted,
            job,
            respond,
        )
        .await
        .1
        .map(|(message, charge)| {
            // Held until the encoded response has been handed to the
            // connection (see `listener`).
            let mut r = Response::new(message);
            r.extensions_mut().insert(charge);
            r
        })
        .map_err(|e| grpc_status(&e))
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
        self.unary("Estimate", request, estimate_job, estimate_response)
            .await
    }

    type EstimateStreamStream = ResponseStream;

    async fn estimate_stream(
        &self,
        request: Request<tonic::Streaming<pb::EstimateRequest>>,
    ) -> std::result::Result<Response<ResponseStream>, Status> {
        let deadline = deadline(&request);
        let headers = call_headers(&request);
        let slot = admission::grpc_slot(&request);
        let window = self.state.settings.stream_window;
        let svc = self.clone();
        let inbound = request.into_inner();
        // `buffered` keeps request order and polls at most `window` requests
        // at once, so they can share model batches; it reads no further
        // ahead, which lets HTTP/2 flow control push back on the client.
        // On shutdown the stream stops reading: what it has started
        // finishes and is sent, then it ends with OK, so an idle open
        // stream does not hold the drain for the whole grace period.
        let mut readiness = self.state.engine.watch_readiness();
        let draining = async move {
            // Err: the engine is gone, which ends the stream too.
            let _ = readiness.wait_for(|r| *r == Readiness::Draining).await;
        };
        // Frames with poses get the stream's last scans as sweeps; the
        // history is updated here, in request order.
        let mut history = StreamSweeps::default();
        let out = inbound
            .take_until(Box::pin(draining))
            .map(move |msg| {
                let svc = svc.clone();
                let headers = headers.clone();
                let prepared = msg.map(|mut r| {
                    let attached = history.attach(&mut r);
                    (r, attached)
                });
                // The bytes read with this message move to its job; each
                // message takes its own place in the engine.
                let raw = slot.as_ref().map(|s| s.take());
                async move {
                    match prepared {
                        Ok((r, Ok(()))) => {
                            let (id, res) = svc
                                .run(
                                    "EstimateStream",
                                    headers,
                                    deadline,
                                    r,
                                    admission::admitted(None, raw),
                                    estimate_job,
                                    estimate_response,
                                )
                                .await;
                            // A streamed response's budget share is
                            // released as it is handed to tonic: the
                            // stream window bounds what waits behind it.
                            Ok(res
                                .map(|(r, _charge)| r)
                                .unwrap_or_else(|e| stream_error(id, &e)))
                        }
                        Ok((r, Err(e))) => Ok(stream_error(r.request_id, &e)),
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
        self.unary("Correct", request, correct_job, correct_response)
            .await
    }

    async fn get_model_info(
        &self,
        _request: Request<pb::GetModelInfoRequest>,
    ) -> std::result::Result<Response<pb::ModelInfo>, Status> {
        Ok(Response::new(model_info(ModelDescription::of(&self.state))))
    }
}

/// A stream item's error, in its response.
fn stream_error(request_id: String, e: &Error) -> pb::EstimateResponse {
    let body = super::error::ErrorBody::from_error(e);
    pb::EstimateResponse {
        request_id,
        error: Some(pb::ErrorDetail {
            code: body.code.into(),
            field: body.field,
            message: body.message,
        }),
        ..Default::default()
    }
}

/// Serves gRPC on `listener` until `shutdown`: the plpp service, the
/// standard health service (SERVING while the engine is ready) and
/// reflection.
pub(crate) fn serve(
    state: State,
    listener: tokio::net::TcpListener,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<impl std::future::Future<Output = Result<()>>> {
    let limit = state.settings.max_message_bytes;
    let svc = pb::plpp_server::PlppServer::new(PlppService {
        state: state.clone(),
    })
    // The decoding limit bounds a gzip message's inflated size too
    // (RESOURCE_EXHAUSTED once it is passed, nothing more inflated).
    // Responses are gzipped for clients that ask (grpc-accept-encoding).
    .accept_compressed(tonic::codec::CompressionEncoding::Gzip)
    .send_compressed(tonic::codec::CompressionEncoding::Gzip)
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
        .map_err(|e| Error::Internal(format!("reflection service: {e}")))?;
    // grpcurl before 1.9 and many other tools speak only v1alpha.
    let reflection_v1alpha = reflection()
        .build_v1alpha()
        .map_err(|e| Error::Internal(format!("reflection service: {e}")))?;
    let mut readiness = state.engine.watch_readiness();
    let watcher = tokio::spawn(async move {
        // The health status follows the engine's readiness; the channel
        // closes when the engine is gone.
        let mut serving = None;
        loop {
            let now = *readiness.borrow_and_update() == Readiness::Ready;
            if serving != Some(now) {
                if now {
                    reporter
                        .set_serving::<pb::plpp_server::PlppServer<PlppService>>()
                        .await;
                } else {
                    reporter
                        .set_not_serving::<pb::plpp_server::PlppServer<PlppService>>()
                        .await;
                }
                serving = Some(now);
            }
            if readiness.changed().await.is_err() {
                return;
            }
        }
    });
    // Served by hyper through axum, not tonic's transport: the transport
    // enforces `grpc-timeout` itself and answers CANCELLED "Timeout
    // expired" (or resets the stream), which hides the true reason. Here
    // only the request wrapper enforces the deadline, as DEADLINE_EXCEEDED.
    let router = tonic::service::Routes::new(health)
        .add_service(reflection_v1)
        .add_service(reflection_v1alpha)
        .add_service(svc)
        .prepare()
        .into_axum_router()
        .layer(axum::middleware::map_request(
            |mut req: axum::extract::Request| async move {
                req.extensions_mut().insert(Arrived(Instant::now()));
                req
            },
        ))
        // Admission from the headers, before tonic reads the body.
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            admission::grpc_layer,
        ));
    let gate = super::auth::Gate::of(&state);
    let router = match gate {
        Some(g) => router.layer(axum::middleware::from_fn_with_state(
            g,
            super::auth::grpc_layer,
        )),
        None => router,
    };
    let setup = super::listener::ListenerSetup {
        name: "grpc",
        limits: state.settings.connections,
        tls: state.tls.clone(),
        metrics: state.metrics.clone(),
    };
    Ok(async move {
        let r = super::listener::serve(listener, router, setup, shutdown)
            .await
            .map_err(|e| Error::Internal(format!("gRPC server: {e}")));
        watcher.abort();
        r
    })
}
