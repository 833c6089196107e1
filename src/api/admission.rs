//! Admission before the body, both front ends: a request that would be
//! refused for a full stage (the model queue, the GDC pool), a spent
//! response budget or a spent request budget is refused from its headers
//! alone, and an admitted request takes its place in the stage it enters
//! first ([`crate::service::engine::Ticket`]) and a [`Slot`] in the
//! request budget, which its body is charged to as it arrives.
//!
//! REST does this in its handler, which takes the raw request and reads
//! the body only after admission. gRPC does it in [`grpc_layer`], an axum
//! middleware in front of tonic's routes: tonic reads and decodes the
//! whole message before it calls the service, so the layer, which sees
//! the request's path and headers before tonic polls the body, is the
//! earliest point; it hands the place and the slot to the service in the
//! request's extensions and wraps the body in [`Counted`].
//!
//! A place is leased for the body's upload: a body not in within
//! [`PLACE_LEASE`] gives its place back (and takes one again, or is
//! refused, before it is decoded), so that slow uploads cannot hold every
//! place of a stage until their body timeout.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::body::Body;
use axum::extract::{Request, State as AxumState};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use super::error::{grpc_status, status_label};
use super::request_budget::{Counted, RawBytes, Slot};
use super::State;
use crate::error::{Error, Result};
use crate::service::engine::{Admission, Admitted, Ticket};

/// How long an admitted request keeps its place while its body uploads:
/// ample for a full frame on the networks a stereo service sits on, short
/// enough that uploads which take longer leave the place to others.
pub const PLACE_LEASE: Duration = Duration::from_secs(2);

/// A place leased to one request; the lease's timer takes it back.
#[derive(Clone)]
pub struct Lease(Arc<Mutex<Option<Ticket>>>);

impl Lease {
    /// Leases `ticket` for `for_`, then gives it back unless taken.
    pub fn new(ticket: Ticket, for_: Duration) -> Self {
        let held = Arc::new(Mutex::new(Some(ticket)));
        let weak = Arc::downgrade(&held);
        tokio::spawn(async move {
            tokio::time::sleep(for_).await;
            if let Some(h) = weak.upgrade() {
                drop(lock(&h).take());
            }
        });
        Lease(held)
    }

    /// The place, when the lease has not run out.
    pub fn take(&self) -> Option<Ticket> {
        lock(&self.0).take()
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Refuses from the headers, or takes the request's place in `stage`
/// (none: the engine takes a place for each message, EstimateStream).
pub fn admit(state: &State, stage: Option<Admission>) -> Result<Option<Ticket>> {
    state.budget.admit()?;
    state.requests.admit()?;
    stage.map(|s| state.engine.admit(s)).transpose()
}

/// What a parsed request hands the engine: its place while leased, and
/// its body's bytes (released once decoded).
pub fn admitted(lease: Option<&Lease>, raw: Option<RawBytes>) -> Admitted {
    Admitted {
        ticket: lease.and_then(Lease::take),
        raw: raw.map(|r| Box::new(r) as Box<dyn std::any::Any + Send>),
    }
}

/// The stage a gRPC method enters first: `None` for a method the layer
/// leaves alone, `Some(None)` for one admitted per message.
fn grpc_stage(path: &str) -> Option<(&'static str, Option<Admission>)> {
    match path {
        "/plpp.v1.Plpp/Estimate" => Some(("Estimate", Some(Admission::Model))),
        "/plpp.v1.Plpp/Correct" => Some(("Correct", Some(Admission::Correction))),
        "/plpp.v1.Plpp/EstimateStream" => Some(("EstimateStream", None)),
        _ => None,
    }
}

/// The refusal of a body frame over gRPC: a status in the body's error,
/// which tonic returns as the call's status.
fn grpc_refusal(e: Error) -> Box<dyn std::error::Error + Send + Sync> {
    Box::new(grpc_status(&e))
}

/// gRPC admission, before tonic reads the body (see the module's notes).
/// Health, reflection and `GetModelInfo` pass untouched.
pub async fn grpc_layer(AxumState(state): AxumState<State>, req: Request, next: Next) -> Response {
    let Some((method, stage)) = grpc_stage(req.uri().path()) else {
        return next.run(req).await;
    };
    let t0 = Instant::now();
    match admit(&state, stage) {
        Ok(ticket) => {
            let slot = state.requests.slot();
            let (mut parts, body) = req.into_parts();
            parts.extensions.insert(slot.clone());
            if let Some(t) = ticket {
                parts.extensions.insert(Lease::new(t, PLACE_LEASE));
            }
            let counted = Counted::new(body, slot, grpc_refusal, None);
            // A stream's body lasts as long as the stream; a unary
            // message must arrive within the body timeout.
            let counted = match stage {
                Some(_) => counted.within(state.settings.body_timeout),
                None => counted,
            };
            let body = Body::new(counted);
            next.run(Request::from_parts(parts, body)).await
        }
        Err(e) => {
            // Counted and logged as the service counts its own calls.
            let status = status_label(&e);
            state
                .metrics
                .request(method, status, t0.elapsed().as_secs_f64());
            tracing::info!(method, status, error = %e, "refused before the body");
            grpc_status(&e).into_http::<Body>().into_response()
        }
    }
}

/// The slot the gRPC layer opened for a call.
pub fn grpc_slot<T>(req: &tonic::Request<T>) -> Option<Arc<Slot>> {
    req.extensions().get::<Arc<Slot>>().cloned()
}

/// The place the gRPC layer leased a call.
pub fn grpc_lease<T>(req: &tonic::Request<T>) -> Option<Lease> {
    req.extensions().get::<Lease>().cloned()
}
