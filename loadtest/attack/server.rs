//! The server under attack: `plpp serve` started as its own process on
//! loopback (so that its RSS is its own, not the attacker's), or one
//! already running; and its RSS, sampled.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How to start a server.
#[derive(Clone, Debug)]
pub(crate) struct Spawn {
    pub bin: PathBuf,
    pub model: PathBuf,
    /// `PLPP_*` settings: a binary that does not know one ignores it, so
    /// the same suite runs against older builds.
    pub env: Vec<(String, String)>,
}

/// A server to attack.
pub(crate) struct Server {
    pub grpc: SocketAddr,
    pub http: SocketAddr,
    pub pid: Option<u32>,
    child: Option<Child>,
    log: Option<PathBuf>,
}

fn free_port() -> std::io::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

impl Server {
    /// One already running.
    pub(crate) fn running(grpc: SocketAddr, http: SocketAddr, pid: Option<u32>) -> Self {
        Server {
            grpc,
            http,
            pid,
            child: None,
            log: None,
        }
    }

    /// Starts `plpp serve` and waits until `/readyz` answers 200.
    pub(crate) async fn spawn(s: &Spawn) -> Result<Self, String> {
        let grpc: SocketAddr = format!("127.0.0.1:{}", free_port().map_err(|e| e.to_string())?)
            .parse()
            .map_err(|e| format!("{e}"))?;
        let http: SocketAddr = format!("127.0.0.1:{}", free_port().map_err(|e| e.to_string())?)
            .parse()
            .map_err(|e| format!("{e}"))?;
        let log = std::env::temp_dir().join(format!(
            "plpp-attack-{}-{}.log",
            std::process::id(),
            http.port()
        ));
        let file = std::fs::File::create(&log).map_err(|e| format!("{}: {e}", log.display()))?;
        let child = Command::new(&s.bin)
            .arg("serve")
            .env("PLPP_MODEL", &s.model)
            .env("PLPP_GRPC_ADDR", grpc.to_string())
            .env("PLPP_HTTP_ADDR", http.to_string())
            .env("RUST_LOG", "warn")
            .envs(s.env.iter().map(|(k, v)| (k, v)))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(file)
            .spawn()
            .map_err(|e| format!("{}: {e}", s.bin.display()))?;
        let mut server = Server {
            grpc,
            http,
            pid: Some(child.id()),
            child: Some(child),
            log: Some(log),
        };
        let t0 = Instant::now();
        loop {
            if let Some(Ok(Some(status))) = server.child.as_mut().map(Child::try_wait) {
                return Err(format!(
                    "the server exited ({status}): {}",
                    server.log_tail()
                ));
            }
            let ready = super::honest::http_get(http, "/readyz", Duration::from_secs(2)).await;
            if matches!(ready, Ok((200, _))) {
                return Ok(server);
            }
            if t0.elapsed() > Duration::from_secs(60) {
                return Err(format!("not ready within 60 s: {}", server.log_tail()));
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    fn log_tail(&self) -> String {
        let Some(p) = &self.log else {
            return String::new();
        };
        let text = std::fs::read_to_string(p).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(10)..].join("\n")
    }

    /// Whether a spawned server is still running (one not spawned here is
    /// assumed to be).
    pub(crate) fn alive(&mut self) -> bool {
        match self.child.as_mut() {
            Some(c) => matches!(c.try_wait(), Ok(None)),
            None => true,
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        if let Some(p) = &self.log {
            let _ = std::fs::remove_file(p);
        }
    }
}

/// The resident set of process `pid` (MiB).
pub(crate) fn rss_mib(pid: u32) -> Option<f64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find(|l| l.starts_with("VmRSS:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse::<f64>().ok())
        .map(|kb| kb / 1024.0)
}

/// The peak RSS of a process, sampled every 50 ms on a thread of its own.
pub(crate) struct RssPeak {
    peak_kib: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl RssPeak {
    pub(crate) fn start(pid: Option<u32>) -> Self {
        let peak_kib = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = pid.map(|pid| {
            let (peak, stop) = (peak_kib.clone(), stop.clone());
            std::thread::spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    if let Some(m) = rss_mib(pid) {
                        peak.fetch_max((m * 1024.0) as u64, Ordering::Relaxed);
                    }
                    std::thread::sleep(Duration::from_millis(50));
                }
            })
        });
        RssPeak {
            peak_kib,
            stop,
            thread,
        }
    }

    /// The peak so far (MiB), `None` without a process to sample.
    pub(crate) fn stop(mut self) -> Option<f64> {
        self.stop.store(true, Ordering::Relaxed);
        let t = self.thread.take()?;
        let _ = t.join();
        Some(self.peak_kib.load(Ordering::Relaxed) as f64 / 1024.0)
    }
}
