//! The one mapping from library errors to gRPC statuses and to HTTP
//! responses: `Invalid` -> INVALID_ARGUMENT / 400 (the field in the
//! `plpp-error-field` metadata / the body), `Overloaded` ->
//! RESOURCE_EXHAUSTED / 429 (with Retry-After), `Unavailable` (the
//! response budget is spent) -> RESOURCE_EXHAUSTED / 503 (with
//! Retry-After), `DeadlineExceeded` ->
//! DEADLINE_EXCEEDED / 504, `ReadTimeout` (REST only: a body that did not
//! arrive in time) -> 408, anything else INTERNAL / 500. HTTP bodies are
//! `{"error": {"code", "field", "message"}}`.

use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

use crate::error::Error;

/// Seconds a refused client should wait: about one model run on this
/// hardware class; clients back off further themselves.
pub(crate) const RETRY_AFTER_S: u32 = 1;

/// gRPC metadata naming the field of an INVALID_ARGUMENT (the HTTP body's
/// `field`).
pub(crate) const FIELD_METADATA: &str = "plpp-error-field";

/// The error as the API shows it.
#[derive(Clone, Debug, Serialize, PartialEq, utoipa::ToSchema)]
pub(crate) struct ErrorBody {
    /// INVALID_ARGUMENT, RESOURCE_EXHAUSTED, DEADLINE_EXCEEDED,
    /// REQUEST_TIMEOUT or INTERNAL.
    pub code: &'static str,
    /// The request field at fault (INVALID_ARGUMENT), else empty.
    pub field: String,
    pub message: String,
}

impl ErrorBody {
    pub(crate) fn from_error(e: &Error) -> Self {
        let (code, field) = match e {
            Error::Invalid { field, .. } => ("INVALID_ARGUMENT", field.clone()),
            Error::Overloaded(_) | Error::Unavailable(_) => ("RESOURCE_EXHAUSTED", String::new()),
            Error::DeadlineExceeded(_) => ("DEADLINE_EXCEEDED", String::new()),
            Error::ReadTimeout(_) => ("REQUEST_TIMEOUT", "body".to_string()),
            Error::Io { .. } | Error::Model(_) | Error::Internal(_) => ("INTERNAL", String::new()),
        };
        ErrorBody {
            code,
            field,
            message: e.to_string(),
        }
    }
}

/// The gRPC status for an error (the message starts with the field).
pub(crate) fn grpc_status(e: &Error) -> tonic::Status {
    use tonic::Code;
    let msg = e.to_string();
    match e {
        Error::Invalid { field, .. } => {
            let mut s = tonic::Status::new(Code::InvalidArgument, msg);
            // The field exactly, for clients (a field may hold ": ", which
            // the message cannot delimit); skipped if not ASCII metadata.
            if let Ok(v) = field.parse() {
                s.metadata_mut().insert(FIELD_METADATA, v);
            }
            s
        }
        Error::Overloaded(_) | Error::Unavailable(_) => {
            let mut s = tonic::Status::new(Code::ResourceExhausted, msg);
            s.metadata_mut().insert("retry-after", RETRY_AFTER_S.into());
            s
        }
        Error::DeadlineExceeded(_) | Error::ReadTimeout(_) => {
            tonic::Status::new(Code::DeadlineExceeded, msg)
        }
        Error::Io { .. } | Error::Model(_) | Error::Internal(_) => {
            tonic::Status::new(Code::Internal, msg)
        }
    }
}

/// The status label used in metrics.
pub(crate) fn status_label(e: &Error) -> &'static str {
    ErrorBody::from_error(e).code
}

/// A library error as an HTTP response.
#[derive(Debug)]
pub(crate) struct ApiError(pub Error);

impl From<Error> for ApiError {
    fn from(e: Error) -> Self {
        ApiError(e)
    }
}

#[derive(Serialize)]
struct Envelope {
    error: ErrorBody,
}

/// An HTTP error that is not a library error (no route, wrong method), in
/// the same `{"error": {...}}` envelope.
pub(crate) fn http_error(status: StatusCode, code: &'static str, message: String) -> Response {
    let body = Envelope {
        error: ErrorBody {
            code,
            field: String::new(),
            message,
        },
    };
    (status, axum::Json(body)).into_response()
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status = match &self.0 {
            Error::Invalid { .. } => StatusCode::BAD_REQUEST,
            Error::Overloaded(_) => StatusCode::TOO_MANY_REQUESTS,
            Error::Unavailable(_) => StatusCode::SERVICE_UNAVAILABLE,
            Error::DeadlineExceeded(_) => StatusCode::GATEWAY_TIMEOUT,
            Error::ReadTimeout(_) => StatusCode::REQUEST_TIMEOUT,
            Error::Io { .. } | Error::Model(_) | Error::Internal(_) => {
                StatusCode::INTERNAL_SERVER_ERROR
            }
        };
        let body = Envelope {
            error: ErrorBody::from_error(&self.0),
        };
        let mut resp = (status, axum::Json(body)).into_response();
        if matches!(
            status,
            StatusCode::TOO_MANY_REQUESTS | StatusCode::SERVICE_UNAVAILABLE
        ) {
            resp.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from(RETRY_AFTER_S));
        }
        resp
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_error_maps_to_its_code() {
        let cases = [
            (
                Error::invalid("left", "bad"),
                tonic::Code::InvalidArgument,
                400,
                "left",
            ),
            (
                Error::Overloaded("full".into()),
                tonic::Code::ResourceExhausted,
                429,
                "",
            ),
            (
                Error::DeadlineExceeded("late".into()),
                tonic::Code::DeadlineExceeded,
                504,
                "",
            ),
            (
                Error::Unavailable("budget".into()),
                tonic::Code::ResourceExhausted,
                503,
                "",
            ),
            (Error::Model("boom".into()), tonic::Code::Internal, 500, ""),
        ];
        for (e, code, http, field) in cases {
            let s = grpc_status(&e);
            assert_eq!(s.code(), code);
            assert_eq!(ErrorBody::from_error(&e).field, field);
            let r = ApiError(e).into_response();
            assert_eq!(r.status().as_u16(), http);
            assert_eq!(
                r.headers().contains_key(header::RETRY_AFTER),
                http == 429 || http == 503
            );
        }
        let s = grpc_status(&Error::Overloaded("x".into()));
        assert_eq!(s.metadata().get("retry-after").unwrap(), "1");
        let s = grpc_status(&Error::invalid("calib: P2", "missing"));
        assert_eq!(s.metadata().get(FIELD_METADATA).unwrap(), "calib: P2");
    }
}
