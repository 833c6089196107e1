//! The front ends: gRPC (tonic) and REST (axum). Everything wire-shaped
//! lives here: protobuf and JSON conversions, base64, multipart, OpenAPI
//! schemas, artefact selection, model-info rendering. Both front ends run
//! every request through one wrapper ([`call`]) and map errors in one place
//! each ([`error::grpc_status`], [`error::ApiError`]).

pub mod admission;
pub(crate) mod artefact;
pub(crate) mod auth;
pub(crate) mod call;
pub mod client;
pub(crate) mod connections;
pub(crate) mod discard;
pub(crate) mod error;
pub(crate) mod file_stamp;
pub(crate) mod grpc;
pub(crate) mod grpc_convert;
pub mod listener;
pub(crate) mod model_info;
pub(crate) mod openapi;
pub mod proto;
pub(crate) mod request_budget;
pub(crate) mod response_budget;
pub(crate) mod rest;
pub(crate) mod rest_body;
pub(crate) mod rest_json;
pub(crate) mod stream_exec;
mod stream_sweeps;
pub(crate) mod tls;
pub(crate) mod tracked;

use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::service::metrics::Metrics;
use crate::service::Engine;

/// What the front ends need from the server's configuration.
#[derive(Clone, Copy, Debug)]
pub struct ApiSettings {
    /// Largest request and response, each way (bytes).
    pub max_message_bytes: usize,
    /// Requests of one EstimateStream in flight at once.
    pub stream_window: usize,
    /// The longest any request may run, whatever deadline it asks for (or
    /// none): the bound on the work one request can cost.
    pub max_request: Duration,
    /// REST: a request body must arrive within this.
    pub body_timeout: Duration,
    /// Each listener's connection bounds.
    pub connections: listener::ConnectionLimits,
    /// Response bytes held in memory across both listeners at most
    /// ([`response_budget`]).
    pub response_budget: usize,
    /// Request body bytes held in memory across both listeners at most
    /// ([`request_budget`]).
    pub request_budget: usize,
}

/// What both front ends share.
#[derive(Clone)]
pub struct State {
    pub engine: Arc<Engine>,
    /// The server's metrics (the engine reports to the same recorder).
    pub metrics: Arc<Metrics>,
    pub settings: ApiSettings,
    /// Both listeners speak TLS when set.
    pub tls: Option<tokio_rustls::TlsAcceptor>,
    /// Requests need a bearer token when set.
    pub auth: Option<Arc<auth::Auth>>,
    /// Response bytes held, both listeners together.
    pub budget: Arc<response_budget::ResponseBudget>,
    /// Request bytes held, both listeners together.
    pub requests: Arc<request_budget::RequestBudget>,
}

impl State {
    /// Plain text, no authentication.
    pub fn new(engine: Arc<Engine>, metrics: Arc<Metrics>, settings: ApiSettings) -> Self {
        let budget =
            response_budget::ResponseBudget::new(settings.response_budget, metrics.clone());
        let requests = request_budget::RequestBudget::new(settings.request_budget, metrics.clone());
        State {
            engine,
            metrics,
            settings,
            tls: None,
            auth: None,
            budget,
            requests,
        }
    }

    /// With TLS and authentication as configured.
    pub fn secured(
        self,
        tls: Option<tokio_rustls::TlsAcceptor>,
        auth: Option<Arc<auth::Auth>>,
    ) -> Self {
        State { tls, auth, ..self }
    }
}

/// Parses a gRPC `grpc-timeout` value (`<digits><unit>`, unit one of
/// H M S m u n) into a deadline from `now`.
pub fn grpc_deadline(value: &str, now: Instant) -> Option<Instant> {
    let (digits, unit) = value.split_at(value.len().checked_sub(1)?);
    let n: u64 = digits.parse().ok()?;
    let d = match unit {
        "H" => Duration::from_secs(n.checked_mul(3600)?),
        "M" => Duration::from_secs(n.checked_mul(60)?),
        "S" => Duration::from_secs(n),
        "m" => Duration::from_millis(n),
        "u" => Duration::from_micros(n),
        "n" => Duration::from_nanos(n),
        _ => return None,
    };
    now.checked_add(d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_grpc_timeouts() {
        let now = Instant::now();
        assert_eq!(
            grpc_deadline("250m", now),
            Some(now + Duration::from_millis(250))
        );
        assert_eq!(grpc_deadline("3S", now), Some(now + Duration::from_secs(3)));
        assert_eq!(grpc_deadline("", now), None);
        assert_eq!(grpc_deadline("5x", now), None);
    }
}
