//! The connections of one listener: which are open, which are idle (no
//! request in flight) or waiting on their client, and the choice of the
//! one to close when the listener is at its limit.
//!
//! At the limit a new connection does not simply wait: the connection
//! idle longest is closed to make room (HTTP/2: no open stream; HTTP/1:
//! between requests, or still sending its first headers; a new connection
//! is spared for [`FRESH_GRACE`] to send its first request). With none idle,
//! the one that has waited longest on its client (a request body that does
//! not arrive, a response that is not read) for at least [`BLOCKED_AFTER`]
//! goes. Only when every connection is busy on the server's side does the
//! new one wait. An evicted connection stops counting toward the limit at
//! once; it gets a GOAWAY and is closed within a second (the listener's
//! close grace).

use std::collections::HashMap;
use std::net::IpAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicU8, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, OnceLock};
use std::time::{Duration, Instant};

use tokio::sync::Notify;

use super::stream_exec::StreamCancel;
use crate::service::metrics::Metrics;

/// How long a connection must have waited on its client before it may be
/// closed to make room for a new one: a client that reads its response a
/// moment late is not a stalled one.
pub(crate) const BLOCKED_AFTER: Duration = Duration::from_millis(500);

/// How long a new connection that has not yet sent a request is spared:
/// time to send its first one (otherwise, at the limit, each new arrival
/// would close the one before it).
pub(crate) const FRESH_GRACE: Duration = Duration::from_millis(500);

/// How often a listener at its limit with no connection to close looks
/// again (a connection turns idle with a wake-up; one that waits on its
/// client crosses [`BLOCKED_AFTER`] without one).
const ROOM_POLL: Duration = Duration::from_millis(100);

/// Why a connection ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum CloseReason {
    /// No request in flight for the idle timeout.
    Idle,
    /// Older than the maximum connection age (and its grace).
    Age,
    /// Closed to make room at the connection limit.
    Evicted,
    /// HTTP/1 request headers, or the TLS handshake, not in time.
    HeaderTimeout,
    /// An HTTP/1 response that made no progress for the write timeout.
    WriteTimeout,
    /// Over the per-peer limit: closed as soon as accepted.
    PeerLimit,
    /// An HTTP/2 keep-alive ping not answered.
    KeepAlive,
    /// The server shuts down.
    Shutdown,
    /// The client closed it, or broke the protocol.
    Client,
}

impl CloseReason {
    pub(crate) fn label(self) -> &'static str {
        match self {
            CloseReason::Idle => "idle",
            CloseReason::Age => "age",
            CloseReason::Evicted => "evicted",
            CloseReason::HeaderTimeout => "header_timeout",
            CloseReason::WriteTimeout => "write_timeout",
            CloseReason::PeerLimit => "peer_limit",
            CloseReason::KeepAlive => "keepalive",
            CloseReason::Shutdown => "shutdown",
            CloseReason::Client => "client",
        }
    }
}

/// Milliseconds since a registry's epoch, plus one, so that 0 means "not
/// set" in the atomics below.
#[derive(Clone, Copy)]
struct Clock(Instant);

impl Clock {
    fn stamp(self, at: Instant) -> u64 {
        at.saturating_duration_since(self.0).as_millis() as u64 + 1
    }

    fn instant(self, stamp: u64) -> Instant {
        self.0 + Duration::from_millis(stamp.saturating_sub(1))
    }
}

/// The connections of one listener.
pub(crate) struct Registry {
    name: &'static str,
    max_connections: usize,
    /// Connections per peer address at most (0: no limit).
    max_per_peer: usize,
    metrics: Arc<Metrics>,
    clock: Clock,
    table: Mutex<Table>,
    open: AtomicUsize,
    idle: AtomicUsize,
    /// A connection closed or turned idle.
    changed: Notify,
}

#[derive(Default)]
struct Table {
    next_id: u64,
    conns: HashMap<u64, Arc<Conn>>,
    per_peer: HashMap<IpAddr, usize>,
    /// Open and not evicted: what the limit counts.
    counted: usize,
}

impl Registry {
    pub(crate) fn new(
        name: &'static str,
        max_connections: usize,
        max_per_peer: usize,
        metrics: Arc<Metrics>,
    ) -> Arc<Self> {
        metrics.connections(name, 0, 0);
        for reason in ["idle", "age", "evicted", "header_timeout", "write_timeout"] {
            metrics.connection_closed_zero(name, reason);
        }
        Arc::new(Registry {
            name,
            max_connections: max_connections.max(1),
            max_per_peer,
            metrics,
            clock: Clock(Instant::now()),
            table: Mutex::default(),
            open: AtomicUsize::new(0),
            idle: AtomicUsize::new(0),
            changed: Notify::new(),
        })
    }

    pub(crate) fn name(&self) -> &'static str {
        self.name
    }

    pub(crate) fn metrics(&self) -> &Metrics {
        &self.metrics
    }

    fn table(&self) -> MutexGuard<'_, Table> {
        self.table.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn publish(&self) {
        self.metrics.connections(
            self.name,
            self.open.load(Ordering::Acquire),
            self.idle.load(Ordering::Acquire),
        );
    }

    /// Whether `peer` may open another connection.
    pub(crate) fn peer_allowed(&self, peer: IpAddr) -> bool {
        if self.max_per_peer == 0 {
            return true;
        }
        let ok = self.table().per_peer.get(&peer).copied().unwrap_or(0) < self.max_per_peer;
        if !ok {
            self.metrics
                .connection_closed(self.name, CloseReason::PeerLimit.label());
        }
        ok
    }

    /// Returns when a new connection fits under the limit: at once below
    /// it, else after closing a connection to make room (see the module
    /// comment), else when one closes or turns idle.
    pub(crate) async fn room(&self) {
        loop {
            let changed = self.changed.notified();
            tokio::pin!(changed);
            changed.as_mut().enable();
            {
                let mut t = self.table();
                if t.counted < self.max_connections {
                    return;
                }
                // Evicted connections still closing hold descriptors: at
                // most as many again as the limit.
                if t.conns.len() < 2 * self.max_connections {
                    if let Some(victim) = self.victim(&t) {
                        victim.activity().counted = false;
                        t.counted -= 1;
                        victim.close(CloseReason::Evicted);
                        return;
                    }
                }
            }
            let _ = tokio::time::timeout(ROOM_POLL, changed).await;
        }
    }

    /// The connection to close to make room, if any may be.
    fn victim(&self, t: &Table) -> Option<Arc<Conn>> {
        let now = Instant::now();
        let mut idle: Option<(Instant, &Arc<Conn>)> = None;
        let mut blocked: Option<(Instant, &Arc<Conn>)> = None;
        for c in t.conns.values() {
            let a = c.activity();
            if !a.counted || a.closing {
                continue;
            }
            if a.in_flight == 0 {
                let spared = !a.served && now.saturating_duration_since(c.opened) < FRESH_GRACE;
                if !spared && idle.is_none_or(|(since, _)| a.idle_since < since) {
                    idle = Some((a.idle_since, c));
                }
            } else if let Some(since) = a.blocked_since(self.clock) {
                if now.saturating_duration_since(since) >= BLOCKED_AFTER
                    && blocked.is_none_or(|(s, _)| since < s)
                {
                    blocked = Some((since, c));
                }
            }
        }
        idle.or(blocked).map(|(_, c)| c.clone())
    }

    /// Registers a new connection from `peer`.
    pub(crate) fn admit(self: &Arc<Self>, peer: IpAddr) -> Arc<Conn> {
        let mut t = self.table();
        t.next_id += 1;
        let conn = Arc::new(Conn {
            id: t.next_id,
            registry: self.clone(),
            opened: Instant::now(),
            peer,
            activity: Mutex::new(Activity {
                in_flight: 0,
                idle_since: Instant::now(),
                counted: true,
                closing: false,
                served: false,
                removed: false,
                requests: Vec::new(),
            }),
            close: Notify::new(),
            reason: Mutex::new(None),
        });
        t.conns.insert(conn.id, conn.clone());
        *t.per_peer.entry(peer).or_insert(0) += 1;
        t.counted += 1;
        drop(t);
        self.open.fetch_add(1, Ordering::AcqRel);
        self.idle.fetch_add(1, Ordering::AcqRel);
        self.publish();
        conn
    }

    /// Forgets a connection that has ended, counting why.
    pub(crate) fn remove(&self, conn: &Conn, reason: CloseReason) {
        let mut t = self.table();
        if t.conns.remove(&conn.id).is_none() {
            return;
        }
        if let Some(n) = t.per_peer.get_mut(&conn.peer) {
            *n -= 1;
            if *n == 0 {
                t.per_peer.remove(&conn.peer);
            }
        }
        let mut a = conn.activity();
        if a.counted {
            t.counted -= 1;
        }
        a.removed = true;
        if a.in_flight == 0 {
            self.idle.fetch_sub(1, Ordering::AcqRel);
        }
        drop(a);
        drop(t);
        self.open.fetch_sub(1, Ordering::AcqRel);
        self.metrics.connection_closed(self.name, reason.label());
        self.publish();
        self.changed.notify_waiters();
    }

    /// Open connections now.
    pub(crate) fn open(&self) -> usize {
        self.open.load(Ordering::Acquire)
    }

    /// Returns when no connection is open.
    pub(crate) async fn drained(&self) {
        loop {
            let changed = self.changed.notified();
            tokio::pin!(changed);
            changed.as_mut().enable();
            if self.open() == 0 {
                return;
            }
            changed.await;
        }
    }
}

/// What changes as requests come and go, under one lock.
struct Activity {
    in_flight: usize,
    /// When `in_flight` last became 0 (or the connection opened).
    idle_since: Instant,
    /// Counts toward the limit (false once evicted).
    counted: bool,
    /// Told to close (GOAWAY sent or about to be).
    closing: bool,
    /// Has had a request.
    served: bool,
    /// Gone from the registry; late request ends change no counts.
    removed: bool,
    requests: Vec<Arc<RequestState>>,
}

impl Activity {
    /// Since when every request in flight has waited on its client, if
    /// all do.
    fn blocked_since(&self, clock: Clock) -> Option<Instant> {
        let mut latest = None;
        for r in &self.requests {
            let since = r.blocked_since(clock)?;
            latest = Some(latest.map_or(since, |l: Instant| l.max(since)));
        }
        latest
    }
}

/// One open connection.
pub(crate) struct Conn {
    id: u64,
    registry: Arc<Registry>,
    pub opened: Instant,
    peer: IpAddr,
    activity: Mutex<Activity>,
    close: Notify,
    reason: Mutex<Option<CloseReason>>,
}

impl Conn {
    fn activity(&self) -> MutexGuard<'_, Activity> {
        self.activity.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub(crate) fn id(&self) -> u64 {
        self.id
    }

    pub(crate) fn registry(&self) -> &Registry {
        &self.registry
    }

    /// Asks the connection's task to close it (the first reason given wins).
    pub(crate) fn close(&self, reason: CloseReason) {
        {
            let mut r = self.reason.lock().unwrap_or_else(|p| p.into_inner());
            if r.is_some() {
                return;
            }
            *r = Some(reason);
        }
        self.activity().closing = true;
        self.close.notify_one();
    }

    /// Waits until [`Conn::close`] is called; returns the reason.
    pub(crate) async fn close_requested(&self) -> CloseReason {
        self.close.notified().await;
        self.reason
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .unwrap_or(CloseReason::Shutdown)
    }

    /// Marks the connection as going away for a reason of its own task
    /// (idle, age, shutdown): no longer a candidate to make room.
    pub(crate) fn going_away(&self) {
        self.activity().closing = true;
    }

    /// Requests in flight now, and since when there were none.
    pub(crate) fn in_flight(&self) -> (usize, Instant) {
        let a = self.activity();
        (a.in_flight, a.idle_since)
    }

    /// The requests in flight whose responses have made no progress
    /// since before `stalled_before`.
    pub(crate) fn stalled(&self, stalled_before: Instant) -> Vec<Arc<RequestState>> {
        let clock = self.registry.clock;
        self.activity()
            .requests
            .iter()
            .filter(|r| r.handed_at(clock).is_some_and(|t| t < stalled_before))
            .cloned()
            .collect()
    }

    /// The earliest time a response of this connection made progress
    /// last, among those waiting on their client to read.
    pub(crate) fn oldest_handed(&self) -> Option<Instant> {
        let clock = self.registry.clock;
        self.activity()
            .requests
            .iter()
            .filter_map(|r| r.handed_at(clock))
            .min()
    }

    /// A request begins: counted until the returned guard is dropped.
    pub(crate) fn begin(self: &Arc<Self>) -> InFlight {
        let state = Arc::new(RequestState {
            conn: self.clone(),
            clock: self.registry.clock,
            body_waiting: AtomicU64::new(0),
            response: AtomicU8::new(RESPONSE_NONE),
            handed_at: AtomicU64::new(0),
            stream: OnceLock::new(),
            aborted: AtomicBool::new(false),
        });
        let mut a = self.activity();
        a.in_flight += 1;
        a.served = true;
        a.requests.push(state.clone());
        let was_idle = a.in_flight == 1 && !a.removed;
        drop(a);
        if was_idle {
            self.registry.idle.fetch_sub(1, Ordering::AcqRel);
            self.registry.publish();
        }
        InFlight(state)
    }

    fn end(&self, state: &Arc<RequestState>) {
        let mut a = self.activity();
        a.in_flight -= 1;
        a.requests.retain(|r| !Arc::ptr_eq(r, state));
        let now_idle = a.in_flight == 0 && !a.removed;
        if a.in_flight == 0 {
            a.idle_since = Instant::now();
        }
        drop(a);
        if now_idle {
            self.registry.idle.fetch_add(1, Ordering::AcqRel);
            self.registry.publish();
            self.registry.changed.notify_waiters();
        }
    }
}

const RESPONSE_NONE: u8 = 0;
const RESPONSE_WAITING: u8 = 1;
const RESPONSE_HANDED: u8 = 2;
const RESPONSE_DONE: u8 = 3;

/// What one request in flight is waiting for, as its body wrappers see it.
pub(crate) struct RequestState {
    conn: Arc<Conn>,
    clock: Clock,
    /// Since when the request body has waited for the client (0: not).
    body_waiting: AtomicU64,
    /// RESPONSE_*: none yet (the handler runs), waiting for the handler's
    /// next frame, a frame handed to the connection and not taken since
    /// (`handed_at`), or done.
    response: AtomicU8,
    handed_at: AtomicU64,
    /// Resets this request's HTTP/2 stream (unset for HTTP/1).
    stream: OnceLock<StreamCancel>,
    /// Given up ([`RequestState::abort`]); its stream goes away soon.
    aborted: AtomicBool,
}

impl RequestState {
    /// The request body's consumer found nothing to read (`true`) or got
    /// something (`false`).
    pub(crate) fn body_waiting(&self, waiting: bool) {
        if waiting {
            let _ = self.body_waiting.compare_exchange(
                0,
                self.clock.stamp(Instant::now()),
                Ordering::AcqRel,
                Ordering::Acquire,
            );
        } else {
            self.body_waiting.store(0, Ordering::Release);
        }
    }

    /// The response body was asked for a frame and has none yet.
    pub(crate) fn response_waiting(&self) {
        self.response.store(RESPONSE_WAITING, Ordering::Release);
    }

    /// The response body handed a frame to the connection.
    pub(crate) fn response_handed(&self) {
        self.handed_at
            .store(self.clock.stamp(Instant::now()), Ordering::Release);
        self.response.store(RESPONSE_HANDED, Ordering::Release);
    }

    /// The response body is done.
    pub(crate) fn response_done(&self) {
        self.response.store(RESPONSE_DONE, Ordering::Release);
    }

    /// When the response last handed a frame that is still waiting to be
    /// taken (none once given up).
    fn handed_at(&self, clock: Clock) -> Option<Instant> {
        (self.response.load(Ordering::Acquire) == RESPONSE_HANDED
            && !self.aborted.load(Ordering::Acquire))
        .then(|| clock.instant(self.handed_at.load(Ordering::Acquire)))
    }

    /// Since when this request has waited on its client, or `None` while
    /// the server works on it.
    fn blocked_since(&self, clock: Clock) -> Option<Instant> {
        if self.aborted.load(Ordering::Acquire) {
            return Some(Instant::now());
        }
        match self.response.load(Ordering::Acquire) {
            RESPONSE_HANDED => self.handed_at(clock),
            RESPONSE_DONE => Some(Instant::now()),
            _ => match self.body_waiting.load(Ordering::Acquire) {
                0 => None,
                s => Some(clock.instant(s)),
            },
        }
    }

    /// Ties this request to its HTTP/2 stream (see [`super::stream_exec`]).
    pub(crate) fn bind_stream(&self, cancel: StreamCancel) {
        let _ = self.stream.set(cancel);
    }

    /// Gives up on this request's response: resets its HTTP/2 stream, or
    /// closes its HTTP/1 connection. Returns whether a stream was reset.
    pub(crate) fn abort(&self, reason: CloseReason) -> bool {
        self.aborted.store(true, Ordering::Release);
        match self.stream.get() {
            Some(s) => {
                s.cancel();
                true
            }
            None => {
                self.conn.close(reason);
                false
            }
        }
    }
}

/// A request in flight on a connection; dropping it ends the request.
pub(crate) struct InFlight(Arc<RequestState>);

impl InFlight {
    pub(crate) fn state(&self) -> &Arc<RequestState> {
        &self.0
    }
}

impl Drop for InFlight {
    fn drop(&mut self) {
        self.0.conn.end(&self.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn registry(max: usize) -> Arc<Registry> {
        Registry::new("test", max, 0, Arc::new(Metrics::new()))
    }

    #[tokio::test]
    async fn at_the_limit_the_longest_idle_connection_goes() {
        let r = registry(2);
        let ip: IpAddr = [127, 0, 0, 1].into();
        let a = r.admit(ip);
        drop(a.begin()); // served a request: idle, not spared
        tokio::time::sleep(Duration::from_millis(5)).await;
        let b = r.admit(ip);
        let busy = b.begin();
        // `a` is idle, `b` busy: `a` is evicted, and stops counting.
        tokio::time::timeout(Duration::from_secs(1), r.room())
            .await
            .expect("room at once");
        assert_eq!(*a.reason.lock().unwrap(), Some(CloseReason::Evicted));
        assert!(b.reason.lock().unwrap().is_none());
        let c = r.admit(ip);
        let _c_busy = c.begin();
        // Both counted connections busy on the server's side: no room.
        assert!(
            tokio::time::timeout(Duration::from_millis(300), r.room())
                .await
                .is_err(),
            "made room while every connection was busy"
        );
        // `b` waits on its client to read a response: after BLOCKED_AFTER
        // it may go.
        busy.state().response_handed();
        tokio::time::timeout(BLOCKED_AFTER * 3, r.room())
            .await
            .expect("room once b is blocked on its client");
        assert_eq!(*b.reason.lock().unwrap(), Some(CloseReason::Evicted));
        r.remove(&a, CloseReason::Evicted);
        drop(busy);
        r.remove(&b, CloseReason::Evicted);
        assert_eq!(r.open(), 1);
    }

    #[test]
    fn the_per_peer_limit_counts_open_connections() {
        let r = Registry::new("test", 10, 2, Arc::new(Metrics::new()));
        let ip: IpAddr = [10, 0, 0, 1].into();
        let other: IpAddr = [10, 0, 0, 2].into();
        let a = r.admit(ip);
        let _b = r.admit(ip);
        assert!(!r.peer_allowed(ip));
        assert!(r.peer_allowed(other));
        r.remove(&a, CloseReason::Client);
        assert!(r.peer_allowed(ip));
    }
}
