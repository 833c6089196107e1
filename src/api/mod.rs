//! The front ends: gRPC (tonic) and REST (axum). They translate requests
//! into `service::request` values, call the pipeline, and translate results
//! and errors back; errors are mapped in exactly one place each
//! ([`error::grpc_status`], [`error::ApiError`]).

pub mod error;
pub mod grpc;
pub mod openapi;
pub mod proto;
pub mod rest;

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::service::pipeline::Pipeline;
use crate::service::Config;

/// What both front ends share.
#[derive(Clone)]
pub struct State {
    pub pipeline: Arc<Pipeline>,
    pub config: Arc<Config>,
}

impl State {
    pub fn new(pipeline: Arc<Pipeline>, config: Arc<Config>) -> Self {
        State { pipeline, config }
    }
}

static NEXT_ID: AtomicU64 = AtomicU64::new(1);

/// The caller's request id, or a new one (`<process start hex>-<counter>`).
pub fn request_id(given: &str) -> String {
    if !given.is_empty() {
        return given.chars().take(128).collect();
    }
    static EPOCH: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    let epoch = *EPOCH.get_or_init(|| {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs())
    });
    format!("{epoch:x}-{}", NEXT_ID.fetch_add(1, Ordering::Relaxed))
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
        assert!(request_id("").contains('-'));
        assert_eq!(request_id("abc"), "abc");
    }
}
