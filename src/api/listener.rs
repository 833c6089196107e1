//! The accept loop both listeners use, in place of `axum::serve`, for
//! what it does not bound: connections at once (at the limit, an idle
//! connection or one stalled on its client is closed to make room:
//! [`super::connections`]), connections per peer address, how long an
//! HTTP/1 client may take to send its request headers, how long a
//! connection may sit with no request (idle timeout) or live at all
//! (maximum age), how long a response may make no progress (write
//! timeout), and how long an HTTP/2 connection may stay silent to
//! keep-alive pings. With TLS, the handshake too must finish within the
//! header timeout. Shutdown stops accepting and lets open connections
//! finish their requests.
//!
//! Each connection has one task that drives it and acts on its timers:
//! idle, age and eviction send GOAWAY (HTTP/2; HTTP/1 closes between
//! requests) and close the connection once it has no request in flight
//! for [`CLOSE_GRACE`] (age: at the latest after its grace period);
//! a stalled HTTP/1 response closes its connection, a stalled HTTP/2
//! response resets its stream.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::Router;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::server::conn::auto::Builder;
use hyper_util::service::TowerToHyperService;
use tokio::sync::watch;
use tokio_rustls::TlsAcceptor;
use tracing::{debug, warn};

use super::connections::{CloseReason, Conn, Registry};
use super::stream_exec::StreamExec;
use super::tracked::Tracked;
use crate::service::metrics::Metrics;

/// How long a connection told to go away (idle, evicted, age, shutdown)
/// may stay open once it has no request in flight: time for a client that
/// reads the GOAWAY to close it itself; a client that does not is cut off.
pub const CLOSE_GRACE: Duration = Duration::from_secs(1);

/// The largest read buffer of an HTTP/1 connection, which also bounds an
/// HTTP/1 request head (a larger one is refused with 431); bodies still
/// arrive in reads of this size.
pub const HTTP1_READ_BUFFER: usize = 64 * 1024;

/// The bounds of one listener.
#[derive(Clone, Copy, Debug)]
pub struct ConnectionLimits {
    /// Open connections at most.
    pub max_connections: usize,
    /// Open connections per peer address at most (0: no limit).
    pub max_per_peer: usize,
    /// An HTTP/1 connection is closed when a request's headers have not
    /// all arrived this long after its first byte (or after the previous
    /// response, on an idle keep-alive connection).
    pub header_timeout: Duration,
    /// HTTP/2: a ping after this much silence; no answer within it closes
    /// the connection.
    pub keep_alive: Duration,
    /// A connection with no request in flight this long goes away.
    pub idle_timeout: Duration,
    /// A connection this old goes away (jittered by up to -10%, so that
    /// connections opened together do not all reconnect together).
    pub max_age: Option<Duration>,
    /// After the GOAWAY of [`Self::max_age`], requests in flight have this
    /// long before the connection is closed under them.
    pub age_grace: Duration,
    /// A response that makes no progress this long is given up.
    pub write_timeout: Duration,
}

/// One listener: its name (the metrics' `listener` label), bounds, TLS
/// and metrics.
pub struct ListenerSetup {
    pub name: &'static str,
    pub limits: ConnectionLimits,
    pub tls: Option<TlsAcceptor>,
    pub metrics: Arc<Metrics>,
}

/// A listening socket on `addr` whose kernel queue holds `backlog`
/// connections not yet accepted (tokio's `TcpListener::bind` asks for 128:
/// fewer than arrive while an attack churns the connection limit, and a
/// SYN dropped by a full queue is retried only after a second).
pub fn bind(addr: SocketAddr, backlog: u32) -> std::io::Result<tokio::net::TcpListener> {
    let socket = if addr.is_ipv4() {
        tokio::net::TcpSocket::new_v4()?
    } else {
        tokio::net::TcpSocket::new_v6()?
    };
    // As tokio's bind does: a restarted server may rebind at once.
    socket.set_reuseaddr(true)?;
    socket.bind(addr)?;
    if let Some(cap) = somaxconn().filter(|&cap| cap < backlog) {
        warn!(
            backlog,
            cap, "the kernel caps the listen backlog at net.core.somaxconn: raise it"
        );
    }
    socket.listen(backlog)
}

/// The kernel's cap on listen backlogs (net.core.somaxconn), where it can
/// be read.
pub fn somaxconn() -> Option<u32> {
    std::fs::read_to_string("/proc/sys/net/core/somaxconn")
        .ok()?
        .trim()
        .parse()
        .ok()
}

/// Serves `router` on `listener` as `setup` says until `shutdown`, then
/// waits for open connections to finish their requests.
pub async fn serve(
    listener: tokio::net::TcpListener,
    router: Router,
    setup: ListenerSetup,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let limits = setup.limits;
    let mut builder = Builder::new(StreamExec);
    builder
        .http1()
        .timer(TokioTimer::new())
        .header_read_timeout(limits.header_timeout)
        // Each connection's read buffer stays allocated while the
        // connection is open: at hyper's default (~400 KiB) the open
        // connections of a burst of uploads would pin it many times over,
        // outside the request budget (docs/service.md, Memory).
        .max_buf_size(HTTP1_READ_BUFFER);
    builder
        .http2()
        .timer(TokioTimer::new())
        .keep_alive_interval(limits.keep_alive)
        .keep_alive_timeout(limits.keep_alive);
    let registry = Registry::new(
        setup.name,
        limits.max_connections,
        limits.max_per_peer,
        setup.metrics,
    );
    let (stop, stopped) = watch::channel(false);
    tokio::pin!(shutdown);
    loop {
        let (stream, peer) = tokio::select! {
            _ = &mut shutdown => break,
            a = listener.accept() => match a {
                Ok(a) => a,
                Err(e) => {
                    // Out of file descriptors and the like: wait, go on.
                    debug!(error = %e, "accept failed");
                    tokio::time::sleep(Duration::from_millis(50)).await;
                    continue;
                }
            },
        };
        if !registry.peer_allowed(peer.ip()) {
            debug!(%peer, "over the per-peer connection limit: closed");
            continue;
        }
        tokio::select! {
            _ = &mut shutdown => break,
            _ = registry.room() => {}
        }
        let _ = stream.set_nodelay(true);
        let task = Connection {
            conn: registry.admit(peer.ip()),
            builder: builder.clone(),
            router: router.clone(),
            limits,
            stopped: stopped.clone(),
        };
        let tls = setup.tls.clone();
        tokio::spawn(async move {
            let reason = match tls {
                None => task.drive(stream).await,
                Some(tls) => task.handshake_and_drive(&tls, stream).await,
            };
            debug!(%peer, reason = reason.label(), "connection closed");
            task.conn.registry().remove(&task.conn, reason);
        });
    }
    drop(listener);
    let _ = stop.send(true);
    registry.drained().await;
    Ok(())
}

/// What a connection's task needs.
struct Connection {
    conn: Arc<Conn>,
    builder: Builder<StreamExec>,
    router: Router,
    limits: ConnectionLimits,
    stopped: watch::Receiver<bool>,
}

/// A connection told to go away: why, since when, and when it is cut off
/// even with requests in flight.
struct Leaving {
    reason: CloseReason,
    since: Instant,
    cut_off: Option<Instant>,
}

impl Connection {
    async fn handshake_and_drive(
        &self,
        tls: &TlsAcceptor,
        stream: tokio::net::TcpStream,
    ) -> CloseReason {
        let handshake = tokio::time::timeout(self.limits.header_timeout, tls.accept(stream));
        tokio::select! {
            r = handshake => match r {
                Ok(Ok(stream)) => self.drive(stream).await,
                Ok(Err(e)) => {
                    debug!(error = %e, "TLS handshake failed");
                    CloseReason::Client
                }
                Err(_) => CloseReason::HeaderTimeout,
            },
            reason = self.conn.close_requested() => reason,
        }
    }

    /// When this connection reaches its maximum age.
    fn age_deadline(&self) -> Option<Instant> {
        let age = self.limits.max_age?;
        // 0.9 to 1.0 of the age, spread by the connection's id.
        let spread =
            (self.conn.id().wrapping_mul(0x9e37_79b9_7f4a_7c15) >> 11) as f64 / (1u64 << 53) as f64;
        Some(self.conn.opened + age.mul_f64(1.0 - 0.1 * spread))
    }

    /// Serves the connection's requests until it ends or is closed;
    /// returns why it ended.
    async fn drive<S>(&self, io: S) -> CloseReason
    where
        S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send + 'static,
    {
        let service =
            TowerToHyperService::new(Tracked::new(self.router.clone(), self.conn.clone()));
        let served = self
            .builder
            .serve_connection_with_upgrades(TokioIo::new(io), service);
        tokio::pin!(served);
        let limits = self.limits;
        let registry = self.conn.registry();
        let age_deadline = self.age_deadline();
        let mut stopped = self.stopped.clone();
        let mut leaving: Option<Leaving> = None;
        // New requests and idle spells start without a wake-up; looking
        // again this often catches each at its own deadline.
        let recheck = limits.write_timeout.min(limits.idle_timeout);
        loop {
            let now = Instant::now();
            let (in_flight, idle_since) = self.conn.in_flight();
            let mut next = now + recheck;
            let mut leave = None;
            match &leaving {
                Some(l) => {
                    let idle_close =
                        (in_flight == 0).then(|| idle_since.max(l.since) + CLOSE_GRACE);
                    for t in [idle_close, l.cut_off].into_iter().flatten() {
                        if now >= t {
                            return l.reason;
                        }
                        next = next.min(t);
                    }
                }
                None => {
                    if in_flight == 0 {
                        let idle_end = idle_since + limits.idle_timeout;
                        if now >= idle_end {
                            leave = Some(CloseReason::Idle);
                        }
                        next = next.min(idle_end);
                    }
                    if let Some(t) = age_deadline {
                        if now >= t {
                            leave = Some(CloseReason::Age);
                        }
                        next = next.min(t);
                    }
                }
            }
            // (No response can have stalled longer than the clock has run.)
            let stalled_before = now.checked_sub(limits.write_timeout);
            for stalled in stalled_before
                .map(|t| self.conn.stalled(t))
                .unwrap_or_default()
            {
                if !stalled.abort(CloseReason::WriteTimeout) {
                    return CloseReason::WriteTimeout;
                }
                registry
                    .metrics()
                    .stream_reset(registry.name(), "write_timeout");
            }
            if let Some(t) = self.conn.oldest_handed() {
                next = next.min(t + limits.write_timeout);
            }
            if let Some(reason) = leave {
                served.as_mut().graceful_shutdown();
                leaving = Some(self.leaving(reason));
                continue;
            }
            tokio::select! {
                r = served.as_mut() => return ended(r, leaving.map(|l| l.reason)),
                reason = self.conn.close_requested() => {
                    if reason == CloseReason::WriteTimeout {
                        return reason;
                    }
                    if leaving.is_none() {
                        served.as_mut().graceful_shutdown();
                        leaving = Some(self.leaving(reason));
                    }
                }
                _ = stopped.wait_for(|s| *s), if leaving.is_none() => {
                    served.as_mut().graceful_shutdown();
                    leaving = Some(self.leaving(CloseReason::Shutdown));
                }
                _ = tokio::time::sleep_until(next.into()) => {}
            }
        }
    }

    /// Marks the connection as going away (its GOAWAY, or HTTP/1's close
    /// after the current request, has just been started).
    fn leaving(&self, reason: CloseReason) -> Leaving {
        self.conn.going_away();
        let now = Instant::now();
        let cut_off = match reason {
            CloseReason::Age => Some(now + self.limits.age_grace),
            CloseReason::Shutdown => None,
            _ => Some(now + CLOSE_GRACE),
        };
        Leaving {
            reason,
            since: now,
            cut_off,
        }
    }
}

/// Why a connection whose protocol task returned `r` ended.
fn ended(
    r: Result<(), Box<dyn std::error::Error + Send + Sync>>,
    leaving: Option<CloseReason>,
) -> CloseReason {
    let Err(e) = r else {
        return leaving.unwrap_or(CloseReason::Client);
    };
    if let Some(reason) = leaving {
        return reason;
    }
    let mut source: Option<&(dyn std::error::Error + 'static)> = Some(e.as_ref());
    while let Some(s) = source {
        if s.downcast_ref::<hyper::Error>()
            .is_some_and(hyper::Error::is_timeout)
        {
            return CloseReason::HeaderTimeout;
        }
        // hyper's keep-alive error type is private; its text is not.
        if s.to_string() == "keep-alive timed out" {
            return CloseReason::KeepAlive;
        }
        source = s.source();
    }
    debug!(error = %e, "connection ended with an error");
    CloseReason::Client
}
