//! The server's configuration: flags, each with a `PLPP_*` environment
//! variable and a working default.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use clap::{Args, Parser};

use crate::api::ApiSettings;
use crate::stereo::BackendFlags;

#[derive(Args, Clone, Debug)]
pub struct Config {
    /// ONNX stereo model with the plpp contract [default: models/psmnet_kitti2015.onnx of this checkout].
    #[arg(long, env = "PLPP_MODEL")]
    pub model: Option<PathBuf>,
    /// gRPC listen address.
    #[arg(long, env = "PLPP_GRPC_ADDR", default_value = "127.0.0.1:50051")]
    pub grpc_addr: SocketAddr,
    /// REST listen address.
    #[arg(long, env = "PLPP_HTTP_ADDR", default_value = "127.0.0.1:8080")]
    pub http_addr: SocketAddr,
    /// Most requests in one model run.
    #[arg(long, env = "PLPP_MAX_BATCH_SIZE", default_value_t = 4)]
    pub max_batch_size: usize,
    /// Longest wait for more requests after the first of a batch (ms).
    #[arg(long, env = "PLPP_MAX_QUEUE_DELAY_MS", default_value_t = 10)]
    pub max_queue_delay_ms: u64,
    /// Requests that may wait for the model; beyond it: 429 / RESOURCE_EXHAUSTED.
    #[arg(long, env = "PLPP_QUEUE_CAPACITY", default_value_t = 32)]
    pub queue_capacity: usize,
    /// GDC worker threads (0 = one per core).
    #[arg(long, env = "PLPP_GDC_WORKERS", default_value_t = 0)]
    pub gdc_workers: usize,
    /// Requests that may wait for or run GDC at once; beyond it: 429 /
    /// RESOURCE_EXHAUSTED.
    #[arg(long, env = "PLPP_GDC_QUEUE_CAPACITY", default_value_t = 16)]
    pub gdc_queue_capacity: usize,
    /// Readiness (`/readyz`, gRPC health) turns false while work waits for
    /// GDC and every worker has been on its current request longer than
    /// this (s).
    #[arg(long, env = "PLPP_GDC_STALL_S", default_value_t = 60, value_parser = clap::value_parser!(u64).range(1..))]
    pub gdc_stall_s: u64,
    #[command(flatten)]
    pub stereo: BackendFlags,
    /// Largest request and response, each way, gRPC and REST (MiB). A
    /// full-resolution float32 depth map is ~1.9 MB, a cloud ~7 MB, a
    /// request with two PNGs and two scans ~6 MB: tonic's 4 MiB default is
    /// too small.
    #[arg(long, env = "PLPP_MAX_MESSAGE_MB", default_value_t = 64)]
    pub max_message_mb: usize,
    /// Largest image or depth map accepted (pixels); larger ones are refused
    /// (400 / INVALID_ARGUMENT naming the field) before they are decoded.
    #[arg(long, env = "PLPP_MAX_PIXELS", default_value_t = crate::service::decode::DEFAULT_MAX_PIXELS, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    pub max_pixels: usize,
    /// Requests of one EstimateStream in flight at once (0 = max batch size).
    #[arg(long, env = "PLPP_STREAM_WINDOW", default_value_t = 0)]
    pub stream_window: usize,
    /// The longest any request may run (s), whatever deadline it asks for
    /// or without one; beyond it: 504 / DEADLINE_EXCEEDED. Bounds the work
    /// one request can cost (GDC stops at the deadline).
    #[arg(long, env = "PLPP_MAX_REQUEST_S", default_value_t = 300, value_parser = clap::value_parser!(u64).range(1..=86_400))]
    pub max_request_s: u64,
    /// REST: a request body must arrive within this (s); else 408.
    #[arg(long, env = "PLPP_BODY_TIMEOUT_S", default_value_t = 60, value_parser = clap::value_parser!(u64).range(1..))]
    pub body_timeout_s: u64,
    /// HTTP/1: request headers must arrive within this (s) of the first
    /// byte (or of the last response, on a kept-alive connection); else the
    /// connection is closed.
    #[arg(long, env = "PLPP_HEADER_TIMEOUT_S", default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    pub header_timeout_s: u64,
    /// Open connections per listener. At the limit, the connection idle
    /// longest (no request in flight) is closed to make room, else the one
    /// stalled longest on its client; only when every connection is busy
    /// does a new one wait in the kernel's backlog.
    #[arg(long, env = "PLPP_MAX_CONNECTIONS", default_value_t = 1024, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    pub max_connections: usize,
    /// Open connections per peer address and listener (0 = no limit);
    /// beyond it a new connection is closed at once. Leave it 0 behind a
    /// proxy or load balancer, whose one address carries every client.
    #[arg(long, env = "PLPP_MAX_CONNECTIONS_PER_PEER", default_value_t = 0)]
    pub max_connections_per_peer: usize,
    /// Connections the kernel queues for each listener before they are
    /// accepted (listen(2)'s backlog; the kernel caps it at
    /// net.core.somaxconn). It must hold every connection that arrives
    /// while the server makes room at the connection limit: a full queue
    /// drops new SYNs, and a client's retry comes only after a second.
    #[arg(long, env = "PLPP_LISTEN_BACKLOG", default_value_t = 4096, value_parser = clap::value_parser!(u32).range(1..=65_535))]
    pub listen_backlog: u32,
    /// A connection with no request in flight (HTTP/2: no open stream)
    /// for this many seconds gets a GOAWAY and is closed (gRPC's
    /// MAX_CONNECTION_IDLE).
    #[arg(long, env = "PLPP_IDLE_TIMEOUT_S", default_value_t = 20, value_parser = clap::value_parser!(u64).range(1..))]
    pub idle_timeout_s: u64,
    /// A connection older than this many seconds (less up to 10%, spread
    /// per connection) gets a GOAWAY, so that long-lived clients spread over
    /// replicas again (gRPC's MAX_CONNECTION_AGE); 0 = no limit.
    #[arg(long, env = "PLPP_MAX_CONNECTION_AGE_S", default_value_t = 1800)]
    pub max_connection_age_s: u64,
    /// After the age GOAWAY, requests in flight have this many seconds
    /// before the connection is closed under them
    /// (MAX_CONNECTION_AGE_GRACE).
    #[arg(long, env = "PLPP_MAX_CONNECTION_AGE_GRACE_S", default_value_t = 60)]
    pub max_connection_age_grace_s: u64,
    /// A response whose client takes none of it for this many seconds is
    /// given up: HTTP/1 closes the connection, HTTP/2 resets the stream
    /// (nginx's send_timeout).
    #[arg(long, env = "PLPP_WRITE_TIMEOUT_S", default_value_t = 30, value_parser = clap::value_parser!(u64).range(1..))]
    pub write_timeout_s: u64,
    /// Encoded responses held in memory while their clients read them,
    /// both listeners together (MiB); while it is spent, new requests are
    /// refused (503 / RESOURCE_EXHAUSTED) before any work.
    #[arg(long, env = "PLPP_RESPONSE_BUDGET_MB", default_value_t = 512, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    pub response_budget_mb: usize,
    /// Request bodies held in memory from their first byte until their
    /// inputs are decoded, both listeners together (MiB); a body that does
    /// not fit is refused (503 / RESOURCE_EXHAUSTED) and nothing of it is
    /// kept, and while it is spent new requests are refused before their
    /// bodies are read. The default fits the 4 GiB Kubernetes limit with
    /// the default model and response budget (docs/service.md, Memory).
    #[arg(long, env = "PLPP_REQUEST_BUDGET_MB", default_value_t = 256, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    pub request_budget_mb: usize,
    /// HTTP/2 (gRPC and REST): a silent connection is pinged after this
    /// many seconds and closed if the ping is not answered within as many.
    #[arg(long, env = "PLPP_KEEPALIVE_S", default_value_t = 60, value_parser = clap::value_parser!(u64).range(1..))]
    pub keepalive_s: u64,
    /// On SIGTERM/SIGINT, how long in-flight requests may take to finish (s).
    #[arg(long, env = "PLPP_SHUTDOWN_GRACE_S", default_value_t = 30)]
    pub shutdown_grace_s: u64,
    /// TLS certificate chain (PEM) for both listeners; needs `--tls-key`.
    #[arg(long, env = "PLPP_TLS_CERT", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// TLS private key (PEM, PKCS#8, PKCS#1 or SEC1); needs `--tls-cert`.
    #[arg(long, env = "PLPP_TLS_KEY", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// How often the TLS certificate and key files are checked for changes
    /// (s); a changed pair serves new connections without a restart.
    #[arg(long, env = "PLPP_TLS_RELOAD_S", default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    pub tls_reload_s: u64,
    /// Bearer tokens, one a line: every request must send
    /// `authorization: Bearer <token>` (401 / UNAUTHENTICATED otherwise).
    #[arg(long, env = "PLPP_AUTH_TOKEN_FILE", conflicts_with = "auth_token")]
    pub auth_token_file: Option<PathBuf>,
    /// One bearer token, given directly (prefer the file: an environment
    /// is easier to leak than a mounted secret).
    #[arg(long, env = "PLPP_AUTH_TOKEN", hide_env_values = true)]
    pub auth_token: Option<String>,
    /// How often the token file is checked for changes (s); a changed
    /// file's tokens replace the old ones without a restart.
    #[arg(long, env = "PLPP_AUTH_RELOAD_S", default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    pub auth_reload_s: u64,
    /// With authentication on, keep `/healthz`, `/readyz` and the gRPC
    /// health service open (orchestrator probes carry no token).
    #[arg(long, env = "PLPP_AUTH_HEALTH_OPEN", default_value_t = true, action = clap::ArgAction::Set)]
    pub auth_health_open: bool,
    /// Skip the warm-up run at start (readiness then means "loaded").
    #[arg(long, env = "PLPP_NO_WARMUP")]
    pub no_warmup: bool,
}

#[derive(Parser)]
struct Defaults {
    #[command(flatten)]
    config: Config,
}

impl Config {
    /// The defaults (and `PLPP_*` variables), as `plpp serve` with no flags.
    pub fn from_env() -> Self {
        Defaults::parse_from(["plpp"]).config
    }

    pub fn max_queue_delay(&self) -> Duration {
        Duration::from_millis(self.max_queue_delay_ms)
    }

    pub fn max_message_bytes(&self) -> usize {
        self.max_message_mb.saturating_mul(1 << 20)
    }

    pub fn gdc_workers(&self) -> usize {
        match self.gdc_workers {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            n => n,
        }
    }

    pub fn stream_window(&self) -> usize {
        match self.stream_window {
            0 => self.max_batch_size.max(1),
            n => n,
        }
    }

    /// The TLS acceptor and its files, when `--tls-cert` and `--tls-key`
    /// are given.
    pub fn tls(&self) -> crate::Result<Option<crate::api::tls::Tls>> {
        match (&self.tls_cert, &self.tls_key) {
            (Some(c), Some(k)) => crate::api::tls::acceptor(c, k).map(Some),
            (None, None) => Ok(None),
            _ => Err(crate::Error::invalid(
                "--tls-cert",
                "--tls-cert and --tls-key go together",
            )),
        }
    }

    /// The accepted tokens, when authentication is configured.
    pub fn auth(&self) -> crate::Result<Option<std::sync::Arc<crate::api::auth::Auth>>> {
        use crate::api::auth::Auth;
        let auth = match (&self.auth_token_file, &self.auth_token) {
            (Some(f), _) => Auth::from_file(f, self.auth_health_open)?,
            (None, Some(t)) => Auth::from_text("PLPP_AUTH_TOKEN", t, self.auth_health_open)?,
            (None, None) => return Ok(None),
        };
        Ok(Some(std::sync::Arc::new(auth)))
    }

    /// What the front ends need to know.
    pub fn api_settings(&self) -> ApiSettings {
        ApiSettings {
            max_message_bytes: self.max_message_bytes(),
            stream_window: self.stream_window(),
            max_request: Duration::from_secs(self.max_request_s),
            body_timeout: Duration::from_secs(self.body_timeout_s),
            connections: crate::api::listener::ConnectionLimits {
                max_connections: self.max_connections,
                max_per_peer: self.max_connections_per_peer,
                header_timeout: Duration::from_secs(self.header_timeout_s),
                keep_alive: Duration::from_secs(self.keepalive_s),
                idle_timeout: Duration::from_secs(self.idle_timeout_s),
                max_age: (self.max_connection_age_s > 0)
                    .then(|| Duration::from_secs(self.max_connection_age_s)),
                age_grace: Duration::from_secs(self.max_connection_age_grace_s),
                write_timeout: Duration::from_secs(self.write_timeout_s),
            },
            response_budget: self.response_budget_mb.saturating_mul(1 << 20),
            request_budget: self.request_budget_mb.saturating_mul(1 << 20),
        }
    }
}
