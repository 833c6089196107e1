//! The attack suite (`loadgen attack`): hostile clients on loopback
//! against `plpp serve`, one class at a time, with honest clients beside
//! them. Per class it reports the honest clients' health-check latency
//! (p50/p99/max) during the attack, whether readiness held, how many
//! honest requests completed, and the server's RSS before, at its peak
//! and after; and whether the class's own expectation held (a GOAWAY with
//! the right code, a refusal with the right status). `tests/attacks.rs`
//! runs a short form of every class in CI.
//!
//! ```sh
//! cargo build --release && cargo run --release --example loadgen -- attack --class all
//! cargo run --release --example loadgen -- attack --class idle-h2-grpc,slow-read --json
//! ```

pub(crate) mod cancel;
pub(crate) mod compressed;
pub(crate) mod floods;
pub(crate) mod h2_abuse;
pub(crate) mod h2raw;
pub(crate) mod hold;
pub(crate) mod honest;
pub(crate) mod idle;
pub(crate) mod payload;
pub(crate) mod server;
pub(crate) mod slow_read;
pub(crate) mod slowloris;
pub(crate) mod stream_unread;
pub(crate) mod upload;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use clap::{Parser, ValueEnum};
use plpp::api::proto as pb;
use serde::Serialize;

use honest::{Honest, Port, Seen};
use server::{rss_mib, RssPeak, Server, Spawn};

/// The attack classes.
#[derive(Clone, Copy, Debug, ValueEnum, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub(crate) enum Class {
    /// HTTP/2 connections (preface + SETTINGS, then nothing) on the gRPC port.
    IdleH2Grpc,
    /// The same on the REST port (h2c with prior knowledge).
    IdleH2Rest,
    /// TCP connections that send nothing, on the REST port.
    SilentTcp,
    /// HTTP/1 clients that post a frame asking for float32 depth + points,
    /// then never read.
    SlowRead,
    /// gRPC clients that ask the same and grant no window.
    SlowReadGrpc,
    /// HEADERS + RST_STREAM x 200 per connection.
    RapidReset,
    /// 1,000 CONTINUATION frames, no END_HEADERS.
    Continuation,
    /// A 2 MB header list.
    BigHeaders,
    /// PING frames as fast as possible.
    PingFlood,
    /// SETTINGS frames as fast as possible.
    SettingsFlood,
    /// gzip bombs (and deflate / zstd messages).
    Compressed,
    /// An EstimateStream whose responses are never read.
    StreamUnread,
    /// HTTP/1 request headers a byte a second.
    SlowHeaders,
    /// HTTP/1 request body a byte a second.
    SlowBody,
    /// Waves of calls cancelled while they wait.
    CancelWaiting,
    /// Full-frame uploads, all at once, never read: REST over HTTP/1.
    BigBurst,
    /// The same over HTTP/2 (REST, prior knowledge).
    BigBurstH2,
    /// The same over gRPC.
    BigBurstGrpc,
    /// A full frame's headers, then its body at 1 KB/s: REST over HTTP/1.
    SlowUpload,
    /// The same over HTTP/2 (REST, prior knowledge).
    SlowUploadH2,
    /// The same over gRPC.
    SlowUploadGrpc,
}

impl Class {
    pub(crate) const ALL: [Class; 21] = [
        Class::IdleH2Grpc,
        Class::IdleH2Rest,
        Class::SilentTcp,
        Class::SlowRead,
        Class::SlowReadGrpc,
        Class::RapidReset,
        Class::Continuation,
        Class::BigHeaders,
        Class::PingFlood,
        Class::SettingsFlood,
        Class::Compressed,
        Class::StreamUnread,
        Class::SlowHeaders,
        Class::SlowBody,
        Class::CancelWaiting,
        Class::BigBurst,
        Class::BigBurstH2,
        Class::BigBurstGrpc,
        Class::SlowUpload,
        Class::SlowUploadH2,
        Class::SlowUploadGrpc,
    ];

    /// The port it attacks (the honest clients' main port).
    pub(crate) fn port(self) -> Port {
        match self {
            Class::IdleH2Rest
            | Class::SilentTcp
            | Class::SlowRead
            | Class::SlowHeaders
            | Class::SlowBody
            | Class::BigBurst
            | Class::BigBurstH2
            | Class::SlowUpload
            | Class::SlowUploadH2 => Port::Http,
            _ => Port::Grpc,
        }
    }

    /// The upload classes: their honest Estimate requests must each be
    /// served or refused with RESOURCE_EXHAUSTED, never time out.
    pub(crate) fn uploads(self) -> bool {
        matches!(
            self,
            Class::BigBurst
                | Class::BigBurstH2
                | Class::BigBurstGrpc
                | Class::SlowUpload
                | Class::SlowUploadH2
                | Class::SlowUploadGrpc
        )
    }

    pub(crate) fn name(self) -> String {
        self.to_possible_value()
            .map_or_else(|| format!("{self:?}"), |v| v.get_name().to_string())
    }
}

/// What a class observed, by name.
pub(crate) type Notes = BTreeMap<String, serde_json::Value>;

/// What one class's attack saw, and whether its own expectation held.
pub(crate) struct Outcome {
    pub notes: Notes,
    pub expected: Result<(), String>,
    /// The server's RSS with the attack's connections open and its work
    /// done, where the class measures it (MiB).
    pub pinned_rss_mib: Option<f64>,
}

impl Outcome {
    pub(crate) fn observed(notes: Notes) -> Self {
        Self::expecting(notes, Ok(()))
    }

    pub(crate) fn failed(notes: Notes, why: String) -> Self {
        Self::expecting(notes, Err(why))
    }

    pub(crate) fn expecting(notes: Notes, expected: Result<(), String>) -> Self {
        Outcome {
            notes,
            expected,
            pinned_rss_mib: None,
        }
    }

    pub(crate) fn pinning(notes: Notes, pinned_rss_mib: Option<f64>) -> Self {
        Outcome {
            pinned_rss_mib,
            ..Self::observed(notes)
        }
    }
}

/// How hard and how long.
#[derive(Clone, Copy, Debug, Serialize)]
pub(crate) struct Scale {
    /// Connections of the connection-holding classes (idle, silent,
    /// slowloris): above the server's connection limit.
    pub connections: usize,
    /// Clients of the slow-read classes.
    pub slow_readers: usize,
    pub duration_s: f64,
    /// The slow-read classes (and the unread stream) run this long
    /// instead: long enough for the responses to pile up (and for the
    /// write timeout to act).
    pub slow_read_s: f64,
    /// Inflated size of the gzip bomb.
    pub bomb_bytes: usize,
    /// Messages the unread EstimateStream tries to send.
    pub stream_messages: usize,
    /// Connections of the upload classes (big-burst, slow-upload).
    pub uploads: usize,
    /// A connection the server closes is opened again.
    pub reopen: bool,
    /// An honest call gives up after this (s).
    pub honest_limit_s: f64,
    /// A new honest health check this often (s).
    pub probe_every_s: f64,
}

impl Scale {
    /// The issue's figures, against the default limits (1,024 connections,
    /// 64 MiB messages).
    pub(crate) fn full() -> Self {
        Scale {
            connections: 1100,
            slow_readers: 1024,
            duration_s: 30.0,
            slow_read_s: 60.0,
            bomb_bytes: 1 << 30,
            stream_messages: 400,
            uploads: 1024,
            reopen: true,
            honest_limit_s: 10.0,
            probe_every_s: 0.2,
        }
    }

    /// A few seconds a class, against a server with `max_connections`.
    pub(crate) fn short(max_connections: usize) -> Self {
        Scale {
            connections: max_connections + max_connections / 4,
            slow_readers: 48,
            duration_s: 3.0,
            slow_read_s: 6.0,
            bomb_bytes: 64 << 20,
            stream_messages: 40,
            uploads: 48,
            reopen: true,
            honest_limit_s: 3.0,
            probe_every_s: 0.2,
        }
    }
}

/// What a class's attack needs.
pub(crate) struct Ctx {
    pub grpc: std::net::SocketAddr,
    pub http: std::net::SocketAddr,
    pub scale: Scale,
    /// The attack ends then.
    pub until: Instant,
    /// A KITTI-sized frame asking for the largest response.
    pub largest: Arc<pb::EstimateRequest>,
    /// The same frame with the default outputs.
    pub normal: Arc<pb::EstimateRequest>,
    /// The bundled KITTI frame with its scan, asking for every map and
    /// the cloud (the upload classes).
    pub full: Arc<pb::EstimateRequest>,
    /// The gzip bomb as a gRPC message, made before the attack starts
    /// (class `compressed` only).
    pub bomb: Option<bytes::Bytes>,
    /// The server's process, when known (for RSS).
    pub pid: Option<u32>,
}

/// The requests, made once.
pub(crate) struct Payloads {
    pub largest: Arc<pb::EstimateRequest>,
    pub normal: Arc<pb::EstimateRequest>,
    pub full: Arc<pb::EstimateRequest>,
}

impl Payloads {
    pub(crate) fn new() -> Self {
        Payloads {
            largest: Arc::new(payload::estimate(1241, 376, true)),
            normal: Arc::new(payload::estimate(1241, 376, false)),
            full: Arc::new(payload::full_frame()),
        }
    }
}

impl Default for Payloads {
    fn default() -> Self {
        Self::new()
    }
}

async fn attack(class: Class, ctx: &Ctx) -> Outcome {
    use h2_abuse::Abuse;
    match class {
        Class::IdleH2Grpc => idle::h2_idle(ctx, true).await,
        Class::IdleH2Rest => idle::h2_idle(ctx, false).await,
        Class::SilentTcp => idle::silent_tcp(ctx).await,
        Class::SlowRead => slow_read::rest(ctx).await,
        Class::SlowReadGrpc => slow_read::grpc(ctx).await,
        Class::RapidReset => h2_abuse::run(ctx, Abuse::RapidReset, "ENHANCE_YOUR_CALM").await,
        Class::Continuation => h2_abuse::run(ctx, Abuse::Continuation, "ENHANCE_YOUR_CALM").await,
        Class::BigHeaders => h2_abuse::run(ctx, Abuse::BigHeaders, "COMPRESSION_ERROR").await,
        Class::PingFlood => floods::run(ctx, floods::Flood::Ping).await,
        Class::SettingsFlood => floods::run(ctx, floods::Flood::Settings).await,
        Class::Compressed => compressed::run(ctx).await,
        Class::StreamUnread => stream_unread::run(ctx).await,
        Class::SlowHeaders => slowloris::slow_headers(ctx).await,
        Class::SlowBody => slowloris::slow_body(ctx).await,
        Class::CancelWaiting => cancel::run(ctx).await,
        Class::BigBurst => upload::big_burst(ctx, upload::Wire::Http1).await,
        Class::BigBurstH2 => upload::big_burst(ctx, upload::Wire::H2).await,
        Class::BigBurstGrpc => upload::big_burst(ctx, upload::Wire::Grpc).await,
        Class::SlowUpload => upload::slow_upload(ctx, upload::Wire::Http1).await,
        Class::SlowUploadH2 => upload::slow_upload(ctx, upload::Wire::H2).await,
        Class::SlowUploadGrpc => upload::slow_upload(ctx, upload::Wire::Grpc).await,
    }
}

/// The value of one series (`name{labels}` exactly as rendered).
pub(crate) fn metric(text: &str, series: &str) -> Option<f64> {
    text.lines().filter(|l| !l.starts_with('#')).find_map(|l| {
        let (k, v) = l.rsplit_once(' ')?;
        (k == series).then(|| v.parse().ok())?
    })
}

/// The server's own account of connections, resets and refusals.
async fn server_counts(http: std::net::SocketAddr) -> Notes {
    let mut notes = Notes::new();
    let Ok((200, text)) = honest::http_text(http, "/metrics", Duration::from_secs(3)).await else {
        return notes;
    };
    for l in text.lines().filter(|l| !l.starts_with('#')) {
        let watched = [
            "plpp_connections_closed_total",
            "plpp_streams_reset_total",
            "plpp_dropped_total",
            "plpp_response_bytes_held",
            "plpp_request_bytes_held",
        ];
        if let Some((k, v)) = l.rsplit_once(' ') {
            if watched.iter().any(|w| k.starts_with(w)) && v != "0" {
                notes.insert(
                    k.to_string(),
                    v.parse::<f64>().map_or_else(|_| v.into(), Into::into),
                );
            }
        }
    }
    notes
}

/// One class's report.
#[derive(Serialize, Clone)]
pub(crate) struct Report {
    pub class: Class,
    pub port: Port,
    pub scale: Scale,
    pub attack: Notes,
    /// The class's own expectation: `None` when it held, else why not.
    pub unexpected: Option<String>,
    pub honest: Seen,
    pub rss_before_mib: Option<f64>,
    pub rss_peak_mib: Option<f64>,
    /// Just before the attack ended, its connections still open (the
    /// slow-read classes: once the server has finished the work they
    /// caused): what the attack pins.
    pub rss_end_mib: Option<f64>,
    /// 2 s after the attack ended.
    pub rss_after_mib: Option<f64>,
    pub server_alive: bool,
    /// Non-zero connection, reset and refusal counts from `/metrics`.
    pub server_counts: Notes,
}

/// What a run must keep to pass.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Bounds {
    /// Every honest health check answered within this (s).
    pub health_max_s: f64,
    /// The peak RSS at most this far above the RSS before the attack.
    pub rss_growth_mib: f64,
    /// The memory the attack's open connections pin, at most: the RSS at
    /// the end of the attack less the RSS 2 s after its connections
    /// closed.
    pub pinned_mib: f64,
}

impl Report {
    /// The RSS the attack's open connections held: at the end of the
    /// attack less 2 s after they closed (MiB).
    pub(crate) fn pinned_mib(&self) -> Option<f64> {
        Some(self.rss_end_mib? - self.rss_after_mib?)
    }

    /// Why this report fails `b` (empty: it passes).
    pub(crate) fn failures(&self, b: &Bounds) -> Vec<String> {
        let mut f = Vec::new();
        let h = &self.honest.health;
        if h.failed > 0 || h.max_s.is_some_and(|m| m > b.health_max_s) {
            f.push(format!(
                "honest health checks: {} of {} failed, slowest {:.2} s (bound {} s)",
                h.failed,
                h.sent,
                h.max_s.unwrap_or(0.0),
                b.health_max_s
            ));
        }
        if self.honest.ready.failed > 0 {
            f.push(format!(
                "readiness: {} of {} probes not ready",
                self.honest.ready.failed, self.honest.ready.sent
            ));
        }
        if let (Some(before), Some(peak)) = (self.rss_before_mib, self.rss_peak_mib) {
            if peak - before > b.rss_growth_mib {
                f.push(format!(
                    "RSS grew {:.0} MiB ({before:.0} -> {peak:.0}), bound {} MiB",
                    peak - before,
                    b.rss_growth_mib
                ));
            }
        }
        if let Some(pinned) = self.pinned_mib() {
            if pinned > b.pinned_mib {
                f.push(format!(
                    "the attack's connections pinned {pinned:.0} MiB (RSS {:.0} with them open, {:.0} after), bound {} MiB",
                    self.rss_end_mib.unwrap_or(0.0),
                    self.rss_after_mib.unwrap_or(0.0),
                    b.pinned_mib
                ));
            }
        }
        if !self.server_alive {
            f.push("the server died".into());
        }
        if self.class.uploads() {
            let q = &self.honest.requests;
            let other: Vec<String> = q
                .codes
                .iter()
                .filter(|(code, _)| {
                    !(code.as_str() == "OK"
                        || code.starts_with("RESOURCE_EXHAUSTED")
                        || code.as_str() == "ResourceExhausted")
                })
                .map(|(code, n)| format!("{code} {n}"))
                .collect();
            if !other.is_empty() {
                f.push(format!(
                    "honest Estimate requests neither served nor refused with RESOURCE_EXHAUSTED: {}",
                    other.join(", ")
                ));
            }
        }
        if let Some(u) = &self.unexpected {
            f.push(u.clone());
        }
        f
    }
}

/// Runs one class against `server`.
pub(crate) async fn run_class(
    server: &mut Server,
    class: Class,
    scale: Scale,
    payloads: &Payloads,
) -> Report {
    let bomb = (class == Class::Compressed).then(|| compressed::bomb(scale.bomb_bytes));
    let rss_before = server.pid.and_then(rss_mib);
    let peak = RssPeak::start(server.pid);
    let secs = match class {
        Class::SlowRead | Class::SlowReadGrpc | Class::StreamUnread => scale.slow_read_s,
        _ => scale.duration_s,
    };
    let until = Instant::now() + Duration::from_secs_f64(secs);
    let ctx = Ctx {
        grpc: server.grpc,
        http: server.http,
        scale,
        until,
        largest: payloads.largest.clone(),
        normal: payloads.normal.clone(),
        full: payloads.full.clone(),
        bomb,
        pid: server.pid,
    };
    let h = Honest {
        grpc: server.grpc,
        http: server.http,
        port: class.port(),
        limit: Duration::from_secs_f64(scale.honest_limit_s),
        every: Duration::from_secs_f64(scale.probe_every_s),
    };
    let pid = server.pid;
    let end_sample = tokio::spawn(async move {
        tokio::time::sleep_until((until - Duration::from_millis(200)).into()).await;
        pid.and_then(rss_mib)
    });
    let (outcome, seen) = tokio::join!(
        attack(class, &ctx),
        honest::run_apart(h, until, payloads.normal.clone())
    );
    let rss_end = outcome.pinned_rss_mib.or(end_sample.await.ok().flatten());
    let rss_peak = peak.stop();
    tokio::time::sleep(Duration::from_secs(2)).await;
    let rss_after = server.pid.and_then(rss_mib);
    let server_alive = server.alive();
    let server_counts = server_counts(server.http).await;
    Report {
        class,
        port: class.port(),
        scale,
        attack: outcome.notes,
        unexpected: outcome.expected.err(),
        honest: seen,
        rss_before_mib: rss_before,
        rss_peak_mib: rss_peak,
        rss_end_mib: rss_end,
        rss_after_mib: rss_after,
        server_alive,
        server_counts,
    }
}

/// Where the server comes from.
pub(crate) enum Under {
    /// A fresh `plpp serve` for each class.
    Spawn(Spawn),
    /// One running server for every class.
    Running(Server),
}

/// Runs `classes` one after another.
pub(crate) async fn suite(
    under: &mut Under,
    classes: &[Class],
    scale: Scale,
    mut each: impl FnMut(&Report),
) -> Result<Vec<Report>, String> {
    let payloads = Payloads::new();
    let mut reports = Vec::new();
    for &class in classes {
        let r = match under {
            Under::Spawn(s) => {
                let mut server = Server::spawn(s).await?;
                run_class(&mut server, class, scale, &payloads).await
            }
            Under::Running(server) => run_class(server, class, scale, &payloads).await,
        };
        each(&r);
        reports.push(r);
    }
    Ok(reports)
}

#[derive(Parser)]
#[command(name = "loadgen attack")]
struct Args {
    /// Classes to run, comma-separated, or `all`.
    #[arg(long, value_delimiter = ',', default_value = "all")]
    class: Vec<String>,
    /// The `plpp` binary to start for each class.
    #[arg(long, default_value = "target/release/plpp")]
    server_bin: PathBuf,
    #[arg(long, default_value = "models/tiny_random.onnx")]
    model: PathBuf,
    /// A server setting as `PLPP_NAME=value` (repeatable); an older binary
    /// ignores names it does not know.
    #[arg(long = "env")]
    env: Vec<String>,
    /// Attack a running server instead (its gRPC and HTTP addresses; its
    /// pid for RSS).
    #[arg(long, requires = "target_http")]
    target_grpc: Option<std::net::SocketAddr>,
    #[arg(long, requires = "target_grpc")]
    target_http: Option<std::net::SocketAddr>,
    #[arg(long)]
    server_pid: Option<u32>,
    /// The short scale (CI's), for a server with this connection limit.
    #[arg(long)]
    short: Option<usize>,
    #[arg(long)]
    connections: Option<usize>,
    #[arg(long)]
    slow_readers: Option<usize>,
    #[arg(long)]
    duration_s: Option<f64>,
    #[arg(long)]
    slow_read_s: Option<f64>,
    #[arg(long)]
    bomb_mb: Option<usize>,
    #[arg(long)]
    stream_messages: Option<usize>,
    /// Connections of the upload classes.
    #[arg(long)]
    uploads: Option<usize>,
    /// Attack connections the server closes stay closed.
    #[arg(long)]
    no_reopen: bool,
    /// Pass bounds: slowest honest health check (s), RSS growth (MiB).
    #[arg(long, default_value_t = 1.0)]
    health_max_s: f64,
    #[arg(long, default_value_t = 1536.0)]
    rss_growth_mib: f64,
    /// Pass bound: RSS the attack's open connections pin (MiB).
    #[arg(long, default_value_t = 1536.0)]
    pinned_mib: f64,
    #[arg(long)]
    json: bool,
}

fn fmt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "-".into(), |x| format!("{x:.digits$}"))
}

/// One markdown row.
pub(crate) fn row(r: &Report, b: &Bounds) -> String {
    let h = &r.honest.health;
    let q = &r.honest.requests;
    let fails = r.failures(b);
    format!(
        "| {} | {:?} | {} / {} / {} | {}/{} | {} | {}/{} ({}) | {} -> {} -> {} -> {} | {} | {} |",
        r.class.name(),
        r.port,
        fmt(h.p50_s, 3),
        fmt(h.p99_s, 3),
        fmt(h.max_s, 3),
        h.ok,
        h.sent,
        if r.honest.ready.failed == 0 {
            "yes"
        } else {
            "no"
        },
        q.ok,
        q.sent,
        q.codes
            .iter()
            .map(|(k, v)| format!("{k} {v}"))
            .collect::<Vec<_>>()
            .join(", "),
        fmt(r.rss_before_mib, 0),
        fmt(r.rss_peak_mib, 0),
        fmt(r.rss_end_mib, 0),
        fmt(r.rss_after_mib, 0),
        serde_json::to_string(&r.attack)
            .unwrap_or_default()
            .replace('|', "/"),
        if fails.is_empty() {
            "pass".to_string()
        } else {
            format!("FAIL: {}", fails.join("; "))
        },
    )
}

pub(crate) const HEADER: &str = "| class | port | honest health p50 / p99 / max (s) | health OK | ready throughout | honest Estimate OK/sent (codes) | server RSS before -> peak -> end -> after (MiB) | attack | verdict |\n|---|---|---|---|---|---|---|---|---|";

/// `loadgen attack ...`: runs the suite; the exit status is 1 when a class
/// fails its bounds.
pub(crate) fn main(argv: impl Iterator<Item = String>) -> i32 {
    let a = Args::parse_from(argv);
    let classes: Vec<Class> = if a.class.iter().any(|c| c == "all") {
        Class::ALL.to_vec()
    } else {
        let mut v = Vec::new();
        for c in &a.class {
            match Class::from_str(c, true) {
                Ok(c) => v.push(c),
                Err(e) => {
                    eprintln!("--class {c}: {e}");
                    return 2;
                }
            }
        }
        v
    };
    let mut scale = a.short.map_or_else(Scale::full, Scale::short);
    scale.connections = a.connections.unwrap_or(scale.connections);
    scale.slow_readers = a.slow_readers.unwrap_or(scale.slow_readers);
    scale.duration_s = a.duration_s.unwrap_or(scale.duration_s);
    scale.slow_read_s = a.slow_read_s.unwrap_or(scale.slow_read_s);
    scale.bomb_bytes = a.bomb_mb.map_or(scale.bomb_bytes, |m| m << 20);
    scale.stream_messages = a.stream_messages.unwrap_or(scale.stream_messages);
    scale.uploads = a.uploads.unwrap_or(scale.uploads);
    scale.reopen = !a.no_reopen;
    let bounds = Bounds {
        health_max_s: a.health_max_s,
        rss_growth_mib: a.rss_growth_mib,
        pinned_mib: a.pinned_mib,
    };
    let mut env = Vec::new();
    for e in &a.env {
        match e.split_once('=') {
            Some((k, v)) => env.push((k.to_string(), v.to_string())),
            None => {
                eprintln!("--env {e}: give NAME=value");
                return 2;
            }
        }
    }
    let mut under = match (a.target_grpc, a.target_http) {
        (Some(g), Some(h)) => Under::Running(Server::running(g, h, a.server_pid)),
        _ => Under::Spawn(Spawn {
            bin: a.server_bin.clone(),
            model: a.model.clone(),
            env,
        }),
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("tokio runtime");
    let json = a.json;
    if !json {
        println!("{HEADER}");
    }
    let reports = runtime.block_on(suite(&mut under, &classes, scale, |r| {
        if !json {
            println!("{}", row(r, &bounds));
        }
    }));
    let reports = match reports {
        Ok(r) => r,
        Err(e) => {
            eprintln!("{e}");
            return 1;
        }
    };
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&reports).expect("reports serialise")
        );
    }
    i32::from(reports.iter().any(|r| !r.failures(&bounds).is_empty()))
}
