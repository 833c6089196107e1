//! Sending one request and naming its answer. gRPC goes through the
//! library's client ([`plpp::api::client`]): the same TLS trust, token
//! file reader and message limits as `relabel --server`; REST through
//! reqwest with the same token.

use std::time::Duration;

use plpp::api::client::{read_token_file, Client, ClientSettings, Connector};

use super::args::{Args, CallKind, Protocol};
use super::payload::Payload;

/// Largest message either way (responses carry no maps here, but a
/// request with a raw frame may be large).
const MAX_MESSAGE: usize = 256 << 20;

/// Sends requests to one server.
#[derive(Clone)]
pub(crate) enum Sender {
    Grpc(Client),
    Rest(reqwest::Client, String),
}

/// How to reach the server: the same for every connection of a run.
pub(crate) struct Target {
    pub protocol: Protocol,
    pub addr: String,
    connector: Connector,
    /// For REST (gRPC calls carry it through the connector).
    token: Option<String>,
    rest: reqwest::Client,
}

impl Target {
    /// From the flags: the token read as the server reads its token file,
    /// the CA file for `https://` targets.
    pub(crate) fn new(a: &Args, addr: String) -> plpp::Result<Target> {
        let token = a.token_file.as_deref().map(read_token_file).transpose()?;
        let connector = Connector::new(ClientSettings {
            tls_ca: a.tls_ca.clone(),
            token: token.clone(),
            max_message: MAX_MESSAGE,
            ..ClientSettings::default()
        })?;
        let mut rest = reqwest::Client::builder();
        if let Some(p) = &a.tls_ca {
            let pem = std::fs::read(p).map_err(|e| plpp::Error::io(p, e))?;
            let ca = reqwest::Certificate::from_pem(&pem)
                .map_err(|e| plpp::Error::invalid("tls-ca", e.to_string()))?;
            rest = rest.add_root_certificate(ca);
        }
        let rest = rest
            .build()
            .map_err(|e| plpp::Error::Internal(format!("HTTP client: {e}")))?;
        Ok(Target {
            protocol: a.protocol,
            addr,
            connector,
            token,
            rest,
        })
    }

    /// A sender on a new connection (gRPC) or the shared HTTP client.
    pub(crate) async fn sender(&self) -> Sender {
        match self.protocol {
            Protocol::Grpc => Sender::Grpc(
                self.connector
                    .connect(&self.addr)
                    .await
                    .expect("connect to the gRPC target"),
            ),
            Protocol::Rest => {
                let base = if self.addr.contains("://") {
                    self.addr.clone()
                } else {
                    format!("http://{}", self.addr)
                };
                Sender::Rest(self.rest.clone(), base)
            }
        }
    }
}

/// What every request of a run shares.
pub(crate) struct Ctx {
    pub payloads: Vec<Payload>,
    pub call: CallKind,
    pub deadline: Duration,
    pub token: Option<String>,
}

impl Ctx {
    pub(crate) fn new(a: &Args, target: &Target) -> Ctx {
        Ctx {
            payloads: super::payload::payloads(a),
            call: a.call,
            deadline: Duration::from_secs_f64(a.deadline_s),
            token: target.token.clone(),
        }
    }
}

/// The server's timings of an OK answer.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct ServerTimes {
    pub model_s: f64,
    pub gdc_s: f64,
    pub batch_size: u32,
}

/// An answer's status code (`OK`, a gRPC code name, the REST error
/// envelope's code, `HTTP_<n>` for a REST answer without one,
/// `TRANSPORT` when none came) and, when OK, the server's timings.
pub(crate) struct Reply {
    pub code: String,
    pub times: Option<ServerTimes>,
}

impl Reply {
    fn code(code: impl Into<String>) -> Reply {
        Reply {
            code: code.into(),
            times: None,
        }
    }
}

/// Sends request `i` (the payloads round robin).
pub(crate) async fn send(s: &mut Sender, ctx: &Ctx, i: usize) -> Reply {
    let p = &ctx.payloads[i % ctx.payloads.len()];
    match s {
        Sender::Grpc(c) => send_grpc(c, ctx, p).await,
        Sender::Rest(http, base) => send_rest(http, base, ctx, p).await,
    }
}

async fn send_grpc(c: &mut Client, ctx: &Ctx, p: &Payload) -> Reply {
    let timings = match ctx.call {
        CallKind::Estimate => {
            let mut req = tonic::Request::new(p.grpc_estimate.clone());
            req.set_timeout(ctx.deadline);
            c.estimate(req).await.map(|r| r.into_inner().timings)
        }
        CallKind::Correct => {
            let mut req = tonic::Request::new(p.grpc_correct.clone());
            req.set_timeout(ctx.deadline);
            c.correct(req).await.map(|r| r.into_inner().timings)
        }
    };
    match timings {
        Ok(t) => {
            let t = t.unwrap_or_default();
            Reply {
                code: "OK".into(),
                times: Some(ServerTimes {
                    model_s: t.model_ms / 1e3,
                    gdc_s: t.gdc_ms / 1e3,
                    batch_size: t.batch_size,
                }),
            }
        }
        Err(s) => Reply::code(grpc_code_name(s.code())),
    }
}

fn form(p: &Payload) -> reqwest::multipart::Form {
    let mut form = reqwest::multipart::Form::new();
    for (name, file, bytes) in &p.parts {
        let part = reqwest::multipart::Part::bytes(bytes.clone());
        form = form.part(
            *name,
            match file {
                Some(f) => part.file_name(*f),
                None => part,
            },
        );
    }
    form
}

async fn send_rest(http: &reqwest::Client, base: &str, ctx: &Ctx, p: &Payload) -> Reply {
    let path = match ctx.call {
        CallKind::Estimate => "v1/estimate",
        CallKind::Correct => "v1/correct",
    };
    let mut req = http
        .post(format!("{base}/{path}"))
        .header("x-request-timeout-ms", ctx.deadline.as_millis().to_string())
        .multipart(form(p))
        .timeout(ctx.deadline + Duration::from_secs(30));
    if let Some(t) = &ctx.token {
        req = req.bearer_auth(t);
    }
    match req.send().await {
        // read the whole body: the request is done when it is
        Ok(r) if r.status().is_success() => match r.bytes().await {
            Ok(body) => Reply {
                code: "OK".into(),
                times: rest_times(&body),
            },
            Err(_) => Reply::code("TRANSPORT"),
        },
        Ok(r) => {
            let status = r.status().as_u16();
            let body: Option<serde_json::Value> = r.json().await.ok();
            Reply::code(
                body.and_then(|b| b["error"]["code"].as_str().map(str::to_string))
                    .unwrap_or_else(|| format!("HTTP_{status}")),
            )
        }
        Err(e) => {
            transport_error(&e);
            Reply::code("TRANSPORT")
        }
    }
}

/// The timings of a REST answer's JSON body, when it has them.
fn rest_times(body: &[u8]) -> Option<ServerTimes> {
    let v: serde_json::Value = serde_json::from_slice(body).ok()?;
    let t = &v["timings"];
    Some(ServerTimes {
        model_s: t["model_ms"].as_f64()? / 1e3,
        gdc_s: t["gdc_ms"].as_f64()? / 1e3,
        batch_size: t["batch_size"].as_u64()? as u32,
    })
}

/// Prints the first few transport errors (the rest are only counted).
fn transport_error(e: &(dyn std::error::Error + 'static)) {
    static SEEN: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    if SEEN.fetch_add(1, std::sync::atomic::Ordering::Relaxed) < 3 {
        let msg = plpp::api::client::error_chain(&e.to_string(), e.source());
        eprintln!("transport error: {msg}");
    }
}

fn grpc_code_name(c: tonic::Code) -> String {
    use tonic::Code::*;
    match c {
        Ok => "OK",
        Cancelled => "CANCELLED",
        Unknown => "UNKNOWN",
        InvalidArgument => "INVALID_ARGUMENT",
        DeadlineExceeded => "DEADLINE_EXCEEDED",
        NotFound => "NOT_FOUND",
        AlreadyExists => "ALREADY_EXISTS",
        PermissionDenied => "PERMISSION_DENIED",
        ResourceExhausted => "RESOURCE_EXHAUSTED",
        FailedPrecondition => "FAILED_PRECONDITION",
        Aborted => "ABORTED",
        OutOfRange => "OUT_OF_RANGE",
        Unimplemented => "UNIMPLEMENTED",
        Internal => "INTERNAL",
        Unavailable => "UNAVAILABLE",
        DataLoss => "DATA_LOSS",
        Unauthenticated => "UNAUTHENTICATED",
    }
    .into()
}
