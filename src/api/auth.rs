//! Optional bearer-token authentication for both listeners. Tokens come
//! from a file (one a line, so a new one can be added before the old one
//! is removed) or from an environment variable. A request must carry
//! `authorization: Bearer <token>`; the health endpoints (REST `/healthz`,
//! `/readyz`; the gRPC health service) stay open unless configured not
//! to, so that orchestrator probes need no secret. A token file is read
//! again when it changes (a Kubernetes secret volume swaps it in place):
//! tokens rotate without a restart, and a bad new file keeps the old
//! tokens (logged).

use std::path::{Path, PathBuf};
use std::sync::{Arc, RwLock};
use std::time::Duration;

use axum::extract::{Request, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use subtle::ConstantTimeEq;
use tracing::warn;

use super::error::http_error;
use super::file_stamp::{poll, Messages, Seen};
use crate::error::{Error, Result};
use crate::service::metrics::Metrics;

/// Shortest token accepted: a guessable secret is no secret.
pub(crate) const MIN_TOKEN_LEN: usize = 16;

/// The accepted tokens and which paths need none.
#[derive(Debug)]
pub struct Auth {
    /// SHA-256 of each accepted token: what a presented token's digest is
    /// compared with, so every comparison is of 32 bytes whatever the
    /// lengths (the time tells nothing of a token's length either).
    tokens: RwLock<Vec<Digest>>,
    health_open: bool,
    /// The file the tokens come from, and its stamp when last read.
    file: Option<(PathBuf, Seen)>,
}

type Digest = [u8; 32];

fn digest(token: &[u8]) -> Digest {
    let d = ring::digest::digest(&ring::digest::SHA256, token);
    let mut out = [0u8; 32];
    out.copy_from_slice(d.as_ref());
    out
}

fn digests(tokens: Vec<Vec<u8>>) -> Vec<Digest> {
    tokens.iter().map(|t| digest(t)).collect()
}

fn parse_tokens(source: &str, text: &str) -> Result<Vec<Vec<u8>>> {
    let tokens: Vec<Vec<u8>> = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(|l| l.as_bytes().to_vec())
        .collect();
    if tokens.is_empty() {
        return Err(Error::invalid(source, "no token (one a line)"));
    }
    if let Some(t) = tokens.iter().find(|t| t.len() < MIN_TOKEN_LEN) {
        return Err(Error::invalid(
            source,
            format!(
                "a token of {} bytes: each must have at least {MIN_TOKEN_LEN}",
                t.len()
            ),
        ));
    }
    if let Some(t) = tokens
        .iter()
        .find(|t| !t.iter().all(|b| b.is_ascii_graphic()))
    {
        return Err(Error::invalid(
            source,
            format!(
                "a token of {} bytes with a character that is not printable ASCII",
                t.len()
            ),
        ));
    }
    Ok(tokens)
}

/// The tokens of a token file: one a line, blank lines and `#` comments
/// skipped, each at least MIN_TOKEN_LEN bytes of printable ASCII (the file
/// names itself in the error otherwise).
pub(crate) fn read_tokens(path: &Path) -> Result<Vec<Vec<u8>>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_tokens(&path.display().to_string(), &text)
}

/// Why a request was refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Refusal {
    Missing,
    Malformed,
    Wrong,
}

impl Refusal {
    fn label(self) -> &'static str {
        match self {
            Refusal::Missing => "missing",
            Refusal::Malformed => "malformed",
            Refusal::Wrong => "wrong",
        }
    }

    fn message(self) -> &'static str {
        match self {
            Refusal::Missing => "authorization: missing (send 'authorization: Bearer <token>')",
            Refusal::Malformed => "authorization: not a 'Bearer <token>' header",
            Refusal::Wrong => "authorization: the token is not accepted",
        }
    }
}

impl Auth {
    /// Tokens from `text`, one a line (blank lines and `#` comments
    /// skipped); `source` names where they came from in errors.
    pub fn from_text(source: &str, text: &str, health_open: bool) -> Result<Self> {
        Ok(Auth {
            tokens: RwLock::new(digests(parse_tokens(source, text)?)),
            health_open,
            file: None,
        })
    }

    /// Tokens from a file, read again by [`Auth::reload`] when it changes.
    pub fn from_file(path: &Path, health_open: bool) -> Result<Self> {
        let seen = Seen::of(&[path]);
        Ok(Auth {
            tokens: RwLock::new(digests(read_tokens(path)?)),
            health_open,
            file: Some((path.to_path_buf(), seen)),
        })
    }

    /// Reads the token file again if its modification time or size
    /// changed. `Ok(true)`: new tokens in use; an error leaves the old ones.
    pub fn reload(&self) -> Result<bool> {
        let Some((path, seen)) = &self.file else {
            return Ok(false);
        };
        if !seen.changed(&[path]) {
            return Ok(false);
        }
        let tokens = digests(read_tokens(path)?);
        *self.tokens.write().unwrap_or_else(|p| p.into_inner()) = tokens;
        Ok(true)
    }

    /// Polls the token file every `every` while `self` lives.
    pub fn watch(self: &Arc<Self>, every: Duration) {
        if self.file.is_none() {
            return;
        }
        poll(
            self,
            every,
            Auth::reload,
            Messages {
                reloaded: "authentication: token file read again",
                kept: "authentication: token file not read again; the previous tokens stay",
            },
        );
    }

    /// Whether `path` (REST route or gRPC method path) is served without a
    /// token.
    pub fn is_open(&self, path: &str) -> bool {
        self.health_open
            && (path == "/healthz"
                || path == "/readyz"
                || path.starts_with("/grpc.health.v1.Health/"))
    }

    /// Checks the `authorization` header. The presented token's SHA-256 is
    /// compared with every accepted token's in constant time, without
    /// stopping at a match: the time taken tells nothing of which byte
    /// differed, nor of the accepted tokens' lengths.
    pub fn check(&self, headers: &HeaderMap) -> std::result::Result<(), Refusal> {
        let Some(value) = headers.get(header::AUTHORIZATION) else {
            return Err(Refusal::Missing);
        };
        let value = value.as_bytes();
        let Some(token) = value
            .strip_prefix(b"Bearer ")
            .or_else(|| value.strip_prefix(b"bearer "))
        else {
            return Err(Refusal::Malformed);
        };
        let presented = digest(token);
        let mut ok = subtle::Choice::from(0);
        for t in self.tokens.read().unwrap_or_else(|p| p.into_inner()).iter() {
            ok |= t.ct_eq(&presented);
        }
        if bool::from(ok) {
            Ok(())
        } else {
            Err(Refusal::Wrong)
        }
    }
}

/// What the layers need: the tokens, where refusals are counted, and the
/// bounds within which a refused body is read and dropped.
#[derive(Clone)]
pub(crate) struct Gate {
    pub auth: Arc<Auth>,
    pub metrics: Arc<Metrics>,
    pub max_body_bytes: usize,
    pub body_timeout: std::time::Duration,
}

impl Gate {
    /// The gate in front of `state`'s listeners, when authentication is on.
    pub(crate) fn of(state: &super::State) -> Option<Gate> {
        state.auth.clone().map(|auth| Gate {
            auth,
            metrics: state.metrics.clone(),
            max_body_bytes: state.settings.max_message_bytes,
            body_timeout: state.settings.body_timeout,
        })
    }

    fn admit(&self, req: &Request) -> std::result::Result<(), Refusal> {
        if self.auth.is_open(req.uri().path()) {
            return Ok(());
        }
        self.auth.check(req.headers()).inspect_err(|r| {
            self.metrics.auth_refused(r.label());
            // the path only: the header itself is a secret, right or wrong
            warn!(path = %req.uri().path(), reason = r.label(), "request refused: authorization");
        })
    }
}

/// REST: 401 with the JSON error envelope and `WWW-Authenticate`.
pub(crate) async fn rest_layer(State(gate): State<Gate>, req: Request, next: Next) -> Response {
    match gate.admit(&req) {
        Ok(()) => next.run(req).await,
        Err(r) => {
            let (parts, body) = req.into_parts();
            super::discard::in_background(
                &parts.headers,
                body,
                gate.max_body_bytes,
                gate.body_timeout,
            );
            let mut resp = http_error(
                StatusCode::UNAUTHORIZED,
                "UNAUTHENTICATED",
                r.message().to_string(),
            );
            resp.headers_mut()
                .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
            resp
        }
    }
}

/// gRPC: a trailers-only UNAUTHENTICATED status.
pub(crate) async fn grpc_layer(State(gate): State<Gate>, req: Request, next: Next) -> Response {
    match gate.admit(&req) {
        Ok(()) => next.run(req).await,
        Err(r) => tonic::Status::unauthenticated(r.message())
            .into_http::<axum::body::Body>()
            .into_response(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::SystemTime;

    fn headers(v: &str) -> HeaderMap {
        let mut h = HeaderMap::new();
        h.insert(header::AUTHORIZATION, HeaderValue::from_str(v).unwrap());
        h
    }

    #[test]
    fn tokens_are_checked_and_validated() {
        let a =
            Auth::from_text("t", "# old\n0123456789abcdef\n\nfedcba9876543210\n", true).unwrap();
        assert_eq!(a.check(&headers("Bearer 0123456789abcdef")), Ok(()));
        assert_eq!(a.check(&headers("Bearer fedcba9876543210")), Ok(()));
        assert_eq!(
            a.check(&headers("Bearer 0123456789abcdeg")),
            Err(Refusal::Wrong)
        );
        assert_eq!(
            a.check(&headers("Bearer 0123456789abcde")),
            Err(Refusal::Wrong)
        );
        assert_eq!(
            a.check(&headers("Bearer 0123456789abcdef0")),
            Err(Refusal::Wrong)
        );
        assert_eq!(a.check(&headers("Bearer ")), Err(Refusal::Wrong));
        assert!(
            !format!("{a:?}").contains("0123456789abcdef"),
            "the tokens are held as digests only"
        );
        assert_eq!(
            a.check(&headers("Basic 0123456789abcdef")),
            Err(Refusal::Malformed)
        );
        assert_eq!(a.check(&HeaderMap::new()), Err(Refusal::Missing));
        assert!(a.is_open("/readyz") && a.is_open("/grpc.health.v1.Health/Check"));
        assert!(!a.is_open("/v1/estimate") && !a.is_open("/metrics"));
        let closed = Auth::from_text("t", "0123456789abcdef", false).unwrap();
        assert!(!closed.is_open("/healthz"));

        let short = Auth::from_text("file", "short", true)
            .unwrap_err()
            .to_string();
        assert!(
            short.contains("file") && short.contains("at least 16"),
            "{short}"
        );
        let empty = Auth::from_text("file", "# none\n", true)
            .unwrap_err()
            .to_string();
        assert!(empty.contains("no token"), "{empty}");
        let spaced = Auth::from_text("f", "0123456789 abcdef", true).unwrap_err();
        assert!(spaced.to_string().contains("printable"), "{spaced}");
    }

    #[test]
    fn a_changed_token_file_is_read_again_and_a_bad_one_keeps_the_old_tokens() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("tokens");
        let write = |text: &str, secs: u64| {
            std::fs::write(&path, text).unwrap();
            // mtime set explicitly: two writes within a second can share it
            let f = std::fs::File::options().write(true).open(&path).unwrap();
            f.set_modified(SystemTime::UNIX_EPOCH + Duration::from_secs(secs))
                .unwrap();
        };
        write("first-token-0123456789\n", 1_000);
        let a = Auth::from_file(&path, true).unwrap();
        assert!(!a.reload().unwrap(), "unchanged");
        assert!(a.check(&headers("Bearer first-token-0123456789")).is_ok());
        write("second-token-0123456789\n", 2_000);
        assert!(a.reload().unwrap(), "changed");
        assert_eq!(
            a.check(&headers("Bearer first-token-0123456789")),
            Err(Refusal::Wrong)
        );
        assert!(a.check(&headers("Bearer second-token-0123456789")).is_ok());
        write("short\n", 3_000);
        assert!(a.reload().unwrap_err().to_string().contains("at least 16"));
        assert!(
            a.check(&headers("Bearer second-token-0123456789")).is_ok(),
            "a bad file keeps the tokens in use"
        );
    }
}
