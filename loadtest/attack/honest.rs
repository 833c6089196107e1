//! The honest clients that run beside an attack, each on a fresh
//! connection as an orchestrator's probe or a new caller would: health
//! checks (gRPC health, `GET /healthz`), readiness checks (gRPC health
//! of `plpp.v1.Plpp`, `GET /readyz`) and real requests (Estimate on a
//! small frame).

use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use plpp::api::client::{ClientSettings, Connector};
use plpp::api::proto as pb;
use serde::Serialize;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;
use tonic_health::pb::HealthCheckRequest;

/// `GET path` over a new HTTP/1.1 connection: the status and the time
/// from connecting to the whole answer.
pub(crate) async fn http_get(
    addr: SocketAddr,
    path: &str,
    limit: Duration,
) -> Result<(u16, f64), String> {
    let t0 = Instant::now();
    let (code, _) = http_text(addr, path, limit).await?;
    Ok((code, t0.elapsed().as_secs_f64()))
}

/// `GET path` over a new HTTP/1.1 connection: the status and the body.
pub(crate) async fn http_text(
    addr: SocketAddr,
    path: &str,
    limit: Duration,
) -> Result<(u16, String), String> {
    tokio::time::timeout(limit, async {
        let mut s = tokio::net::TcpStream::connect(addr)
            .await
            .map_err(|e| format!("connect: {e}"))?;
        s.write_all(
            format!("GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n").as_bytes(),
        )
        .await
        .map_err(|e| format!("write: {e}"))?;
        let mut buf = Vec::new();
        s.read_to_end(&mut buf)
            .await
            .map_err(|e| format!("read: {e}"))?;
        let text = String::from_utf8_lossy(&buf).into_owned();
        let code = text
            .split_whitespace()
            .nth(1)
            .and_then(|c| c.parse::<u16>().ok())
            .ok_or_else(|| {
                format!(
                    "no status line in {:?}",
                    text.chars().take(60).collect::<String>()
                )
            })?;
        let body = text
            .split_once("\r\n\r\n")
            .map_or("", |(_, b)| b)
            .to_string();
        Ok((code, body))
    })
    .await
    .map_err(|_| format!("no answer within {:.0} s", limit.as_secs_f64()))?
}

/// Channels that give up after `limit` (connecting, and each call).
fn connector(limit: Duration) -> Connector {
    Connector::new(ClientSettings {
        connect_timeout: Some(limit),
        timeout: Some(limit),
        ..ClientSettings::default()
    })
    .expect("no CA file or token to read")
}

/// A gRPC channel on a new connection.
async fn channel(addr: SocketAddr, limit: Duration) -> Result<tonic::transport::Channel, String> {
    connector(limit)
        .channel(&addr.to_string())
        .await
        .map_err(|e| e.to_string())
}

/// A gRPC health check of `service` ("" for the server as a whole) over a
/// new connection: whether it is SERVING, and the time it took.
pub(crate) async fn grpc_health(
    addr: SocketAddr,
    service: &str,
    limit: Duration,
) -> Result<(bool, f64), String> {
    let t0 = Instant::now();
    let serving = tokio::time::timeout(limit, async {
        let mut c = HealthClient::new(channel(addr, limit).await?);
        let r = c
            .check(HealthCheckRequest {
                service: service.into(),
            })
            .await
            .map_err(|s| format!("{:?}: {}", s.code(), s.message()))?;
        Ok::<_, String>(r.into_inner().status == ServingStatus::Serving as i32)
    })
    .await
    .map_err(|_| format!("no answer within {:.0} s", limit.as_secs_f64()))??;
    Ok((serving, t0.elapsed().as_secs_f64()))
}

/// Latencies of one kind of honest call.
#[derive(Default, Serialize, Clone)]
pub(crate) struct Stat {
    pub sent: usize,
    pub ok: usize,
    pub failed: usize,
    /// Of every answered call (OK or not), seconds.
    pub p50_s: Option<f64>,
    pub p99_s: Option<f64>,
    /// The slowest call, a failed one (counted at the time it gave up)
    /// included.
    pub max_s: Option<f64>,
    /// Answers by code (`OK`, a gRPC code, `HTTP_<n>`, `TIMEOUT`, ...).
    pub codes: std::collections::BTreeMap<String, usize>,
    /// The first few failures, as said.
    pub errors: Vec<String>,
}

#[derive(Default)]
struct Record {
    latencies: Vec<f64>,
    max: f64,
    stat: Stat,
}

impl Record {
    fn add(&mut self, code: &str, latency: f64, ok: bool, error: Option<String>) {
        self.stat.sent += 1;
        if ok {
            self.stat.ok += 1;
        } else {
            self.stat.failed += 1;
        }
        self.latencies.push(latency);
        self.max = self.max.max(latency);
        *self.stat.codes.entry(code.to_string()).or_insert(0) += 1;
        if let Some(e) = error {
            if self.stat.errors.len() < 3 {
                self.stat.errors.push(e);
            }
        }
    }

    fn finish(mut self) -> Stat {
        self.latencies.sort_by(f64::total_cmp);
        let at = |p: f64| {
            (!self.latencies.is_empty())
                .then(|| self.latencies[((self.latencies.len() - 1) as f64 * p).round() as usize])
        };
        self.stat.p50_s = at(0.5);
        self.stat.p99_s = at(0.99);
        self.stat.max_s = (self.stat.sent > 0).then_some(self.max);
        self.stat
    }
}

/// Which listener an honest client talks to.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
#[serde(rename_all = "lowercase")]
pub(crate) enum Port {
    Grpc,
    Http,
}

/// What the honest clients saw.
#[derive(Serialize, Clone)]
pub(crate) struct Seen {
    /// Liveness: gRPC health "" or `GET /healthz`, on the attacked port.
    pub health: Stat,
    /// The same on the other port.
    pub health_other_port: Stat,
    /// Readiness probes (gRPC health of `plpp.v1.Plpp` or `/readyz`, on
    /// the attacked port): answered and ready.
    pub ready: Stat,
    /// Estimate requests on a small frame, one after another.
    pub requests: Stat,
}

/// The honest clients' settings.
#[derive(Clone, Copy)]
pub(crate) struct Honest {
    pub grpc: SocketAddr,
    pub http: SocketAddr,
    /// The attacked port.
    pub port: Port,
    /// Each call gives up after this.
    pub limit: Duration,
    /// A new health check this often (each on its own connection and task).
    pub every: Duration,
}

async fn health(h: Honest, port: Port) -> (String, f64, bool, Option<String>) {
    let t0 = Instant::now();
    let r = match port {
        Port::Grpc => grpc_health(h.grpc, "", h.limit)
            .await
            .map(|(serving, s)| (if serving { "SERVING" } else { "NOT_SERVING" }, s, serving)),
        Port::Http => http_get(h.http, "/healthz", h.limit)
            .await
            .map(|(code, s)| {
                (
                    if code == 200 {
                        "HTTP_200"
                    } else {
                        "HTTP_OTHER"
                    },
                    s,
                    code == 200,
                )
            }),
    };
    match r {
        Ok((code, s, ok)) => (code.to_string(), s, ok, None),
        Err(e) => ("FAILED".into(), t0.elapsed().as_secs_f64(), false, Some(e)),
    }
}

async fn ready(h: Honest) -> (String, f64, bool, Option<String>) {
    let t0 = Instant::now();
    let r = match h.port {
        Port::Grpc => grpc_health(h.grpc, "plpp.v1.Plpp", h.limit)
            .await
            .map(|(serving, s)| {
                (
                    if serving { "SERVING" } else { "NOT_SERVING" }.to_string(),
                    s,
                    serving,
                )
            }),
        Port::Http => http_get(h.http, "/readyz", h.limit)
            .await
            .map(|(code, s)| (format!("HTTP_{code}"), s, code == 200)),
    };
    match r {
        Ok((code, s, ok)) => (code, s, ok, None),
        Err(e) => ("FAILED".into(), t0.elapsed().as_secs_f64(), false, Some(e)),
    }
}

/// One honest Estimate on a new connection.
async fn request(h: Honest, req: &pb::EstimateRequest) -> (String, f64, bool, Option<String>) {
    let t0 = Instant::now();
    let code = match h.port {
        Port::Grpc => match channel(h.grpc, h.limit).await {
            Ok(ch) => {
                let mut c = connector(h.limit).client(ch);
                let mut r = tonic::Request::new(req.clone());
                r.set_timeout(h.limit);
                match c.estimate(r).await {
                    Ok(_) => "OK".to_string(),
                    Err(s) => format!("{:?}", s.code()),
                }
            }
            Err(e) => return ("FAILED".into(), t0.elapsed().as_secs_f64(), false, Some(e)),
        },
        Port::Http => match super::payload::rest_estimate(h.http, req, h.limit).await {
            Ok(code) => code,
            Err(e) => return ("FAILED".into(), t0.elapsed().as_secs_f64(), false, Some(e)),
        },
    };
    let ok = code == "OK";
    (code, t0.elapsed().as_secs_f64(), ok, None)
}

/// Runs the honest clients until `until`, then waits for the calls still
/// out (each bounded by `h.limit`).
/// Runs [`run`] on a thread and runtime of its own: an orchestrator's
/// probe or another caller is a process of its own, so the honest
/// clients must not wait behind the attack's own tasks in this process's
/// scheduler (1,024 uploaders writing at full speed otherwise delay a
/// probe's connect and read here, and that delay would be charged to the
/// server). The machine's cores stay shared, as a co-located probe's are.
pub(crate) async fn run_apart(h: Honest, until: Instant, req: Arc<pb::EstimateRequest>) -> Seen {
    let (tx, rx) = tokio::sync::oneshot::channel();
    std::thread::spawn(move || {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .expect("tokio runtime for the honest clients");
        let _ = tx.send(runtime.block_on(run(h, until, req)));
    });
    rx.await.expect("the honest clients' thread reports")
}

async fn run(h: Honest, until: Instant, req: Arc<pb::EstimateRequest>) -> Seen {
    let other = match h.port {
        Port::Grpc => Port::Http,
        Port::Http => Port::Grpc,
    };
    let records: Arc<[Mutex<Record>; 4]> = Arc::new(Default::default());
    let mut tasks = Vec::new();
    // Health and readiness: a new check every `every`, not waiting for the
    // previous one (a probe that hangs does not delay the next).
    let ticker = {
        let records = records.clone();
        tokio::spawn(async move {
            let mut checks = Vec::new();
            let mut n = 0u64;
            while Instant::now() < until {
                let records = records.clone();
                let readiness = n % 3 == 0;
                checks.push(tokio::spawn(async move {
                    let (code, s, ok, e) = health(h, h.port).await;
                    lock(&records[0]).add(&code, s, ok, e);
                    let (code, s, ok, e) = health(h, other).await;
                    lock(&records[1]).add(&code, s, ok, e);
                    if readiness {
                        let (code, s, ok, e) = ready(h).await;
                        lock(&records[2]).add(&code, s, ok, e);
                    }
                }));
                n += 1;
                tokio::time::sleep(h.every).await;
            }
            for c in checks {
                let _ = c.await;
            }
        })
    };
    tasks.push(ticker);
    let records_r = records.clone();
    tasks.push(tokio::spawn(async move {
        while Instant::now() < until {
            let (code, s, ok, e) = request(h, &req).await;
            lock(&records_r[3]).add(&code, s, ok, e);
            if !ok {
                // A refusal says when to come back (Retry-After: 1).
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
        }
    }));
    for t in tasks {
        let _ = t.await;
    }
    let take = |i: usize| std::mem::take(&mut *lock(&records[i])).finish();
    Seen {
        health: take(0),
        health_other_port: take(1),
        ready: take(2),
        requests: take(3),
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}
