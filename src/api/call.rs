//! The one request wrapper both front ends use: request id, deadline,
//! tracing span, the engine run, payload encoding on the blocking pool,
//! the log line and the request metrics.
//!
//! Request-id precedence, the same for both protocols: the `x-request-id`
//! header (gRPC metadata) wins over the body's `request_id` field, as
//! proxies and meshes set the header; with neither, the server makes one
//! (`<process start hex>-<counter>`). Ids are cut to 128 characters, and
//! control characters in them are escaped (`\n` for a newline), so an id
//! cannot forge log lines.

use std::future::Future;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Instant;

use tracing::{info, info_span, Instrument};

use super::error::status_label;
use super::response_budget::{Charge, ResponseBudget};
use super::State;
use crate::error::{Error, Result};
use crate::service::engine::{blocking, Admitted};
use crate::service::self_check_gauges::CLIENT_HEADER;
use crate::service::{Job, Outcome};

static NEXT_ID: AtomicU64 = AtomicU64::new(1);

/// The id of a request: `header` when given, else `body`, else a new one.
pub(crate) fn request_id(header: &str, body: &str) -> String {
    let given = if header.is_empty() { body } else { header };
    if !given.is_empty() {
        return given
            .chars()
            .take(128)
            .flat_map(|c| {
                let escaped: Vec<char> = if c.is_control() {
                    c.escape_default().collect()
                } else {
                    vec![c]
                };
                escaped
            })
            .collect();
    }
    static EPOCH: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    let epoch = *EPOCH.get_or_init(|| {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs())
    });
    format!("{epoch:x}-{}", NEXT_ID.fetch_add(1, Ordering::Relaxed))
}

/// Refuses a response of `bytes` over the message limit, naming the
/// option, instead of letting the transport fail it (gRPC: counted and
/// logged as OK) or sending it (REST).
pub(crate) fn check_response_size(bytes: usize, limit: usize) -> Result<()> {
    if bytes > limit {
        return Err(Error::invalid(
            "options",
            format!(
                "the response would be {:.1} MiB, over the server's {} MiB limit (--max-message-mb): ask for fewer or smaller outputs (return_depth, return_points, depth_format png16)",
                bytes as f64 / f64::from(1 << 20),
                limit >> 20
            ),
        ));
    }
    Ok(())
}

/// Refuses a response over the message limit (see
/// [`check_response_size`]) or one the response budget has no room for,
/// else charges it to the budget.
pub(crate) fn charge_response(
    budget: &Arc<ResponseBudget>,
    bytes: usize,
    limit: usize,
) -> Result<Charge> {
    check_response_size(bytes, limit)?;
    budget.charge(bytes)
}

/// A parsed request: the body's own id and the job.
pub(crate) struct Parsed {
    pub body_id: String,
    pub job: Job,
}

/// What a call's headers (gRPC metadata) say of it: its `x-request-id`
/// and its `x-plpp-client` tag ("" when absent).
#[derive(Clone, Debug, Default)]
pub(crate) struct CallHeaders {
    pub id: String,
    pub client: String,
}

impl CallHeaders {
    /// From a header lookup (REST headers or gRPC metadata).
    pub(crate) fn read<'a>(get: impl Fn(&str) -> Option<&'a str>) -> Self {
        let text = |k: &str| get(k).unwrap_or("").to_string();
        CallHeaders {
            id: text("x-request-id"),
            client: text(CLIENT_HEADER),
        }
    }
}

/// One call of `method` that arrived at `started`.
pub(crate) struct Call {
    pub method: &'static str,
    pub header_id: String,
    /// The caller's tag for the self-check's averages.
    pub client: String,
    pub started: Instant,
}

impl Call {
    pub(crate) fn new(method: &'static str, headers: CallHeaders) -> Self {
        Call {
            method,
            header_id: headers.id,
            client: headers.client,
            started: Instant::now(),
        }
    }

    /// Parses (the parsed request comes with what admission gave it: its
    /// place and its bytes in the request budget), runs the job within
    /// `deadline`, encodes its payload with `encode` on the blocking pool,
    /// and builds the response with `respond`. Returns the request id with
    /// the result, so the front end can echo the id on errors too.
    pub(crate) async fn run<P, T>(
        self,
        state: &State,
        deadline: Result<Option<Instant>>,
        parse: impl Future<Output = Result<(Parsed, Admitted)>>,
        encode: impl FnOnce(&Outcome) -> Result<P> + Send + 'static,
        respond: impl FnOnce(&str, Outcome, P) -> T,
    ) -> (String, Result<T>)
    where
        P: Send + 'static,
    {
        // The server's own bound: no request runs longer, deadline or not.
        let cap = self.started + state.settings.max_request;
        let parsed = match deadline {
            Ok(d) => parse
                .await
                .map(|p| (Some(d.map_or(cap, |d| d.min(cap))), p)),
            Err(e) => Err(e),
        };
        let body_id = parsed.as_ref().map_or("", |(_, (p, _))| p.body_id.as_str());
        let id = request_id(&self.header_id, body_id);
        let method = self.method;
        let span = info_span!("request", id = %id, method);
        let engine = state.engine.clone();
        let metrics = state.metrics.clone();
        let work = async move {
            let (deadline, (Parsed { mut job, .. }, admitted)) = parsed?;
            job.deadline = deadline;
            let run = async {
                let mut outcome = engine.run_admitted(job, admitted).await?;
                let t_enc = Instant::now();
                let (outcome_back, payload) = blocking(move || {
                    let p = encode(&outcome)?;
                    Ok((outcome, p))
                })
                .await?;
                outcome = outcome_back;
                let encode_s = t_enc.elapsed().as_secs_f64();
                metrics.stage("encode", encode_s);
                outcome.timings.encode_ms = encode_s * 1e3;
                Ok::<_, Error>((outcome, payload))
            };
            match deadline {
                Some(d) => tokio::time::timeout_at(d.into(), run)
                    .await
                    .unwrap_or_else(|_| {
                        Err(Error::DeadlineExceeded(
                            "deadline passed during the request".into(),
                        ))
                    }),
                None => run.await,
            }
        };
        let result = work.instrument(span.clone()).await;
        let secs = self.started.elapsed().as_secs_f64();
        let status = result.as_ref().map_or_else(status_label, |_| "OK");
        state.metrics.request(method, status, secs);
        if let Ok((outcome, _)) = &result {
            if let Some(c) = &outcome.self_check {
                state.metrics.self_check(c, &self.client);
            }
        }
        span.in_scope(|| match &result {
            Ok(_) => info!(status, ms = secs * 1e3, "done"),
            Err(e) => info!(status, ms = secs * 1e3, error = %e, "failed"),
        });
        let response = result.map(|(mut outcome, payload)| {
            outcome.timings.total_ms = secs * 1e3;
            respond(&id, outcome, payload)
        });
        (id, response)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_id_wins_over_body_id_and_ids_are_made_when_absent() {
        assert_eq!(request_id("h", "b"), "h");
        assert_eq!(request_id("", "b"), "b");
        assert!(request_id("", "").contains('-'));
        assert_ne!(request_id("", ""), request_id("", ""));
        assert_eq!(request_id(&"x".repeat(300), "").len(), 128);
        // no raw control characters reach the logs
        assert_eq!(
            request_id("", "a\nINFO forged\r\u{1b}[31m"),
            "a\\nINFO forged\\r\\u{1b}[31m"
        );
    }
}
