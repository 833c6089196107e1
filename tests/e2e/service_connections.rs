//! Connection bounds of the listeners: request headers and bodies must
//! arrive in time, connections at once are limited (an idle one makes
//! room for a new one), idle and old connections go away, responses that
//! are not read are given up, the response budget refuses new work
//! while it is spent, and a burst past the limit waits in the accept
//! queue.

use crate::support;

#[allow(dead_code)]
#[path = "../../loadtest/attack/payload.rs"]
mod payload;

use std::time::{Duration, Instant};

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

/// Reads until the peer closes or `limit` passes; what arrived and whether
/// it closed.
async fn read_until_closed(s: &mut TcpStream, limit: Duration) -> (String, bool) {
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    let end = Instant::now() + limit;
    loop {
        match tokio::time::timeout_at(end.into(), s.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => return (String::from_utf8_lossy(&out).into(), true),
            Ok(Ok(n)) => out.extend_from_slice(&buf[..n]),
            Err(_) => return (String::from_utf8_lossy(&out).into(), false),
        }
    }
}

#[tokio::test]
async fn half_sent_headers_and_idle_connections_are_closed() {
    let s = support::start_fake(Default::default(), |c| c.header_timeout_s = 1).await;
    let t0 = Instant::now();
    let mut idle = TcpStream::connect(s.http_addr).await.unwrap();
    let mut half = TcpStream::connect(s.http_addr).await.unwrap();
    half.write_all(b"POST /v1/estimate HTTP/1.1\r\nHost: x\r\n")
        .await
        .unwrap();
    let (_, closed) = read_until_closed(&mut half, Duration::from_secs(5)).await;
    assert!(closed, "half-sent headers kept the connection open");
    let (_, closed) = read_until_closed(&mut idle, Duration::from_secs(5)).await;
    assert!(closed, "an idle connection stayed open");
    assert!(t0.elapsed() < Duration::from_secs(4), "{:?}", t0.elapsed());
    // The server still serves.
    let r = reqwest::get(format!("http://{}/healthz", s.http_addr))
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    s.shutdown();
    s.wait().await.unwrap();
}

#[tokio::test]
async fn a_stalled_body_gets_408_naming_the_flag() {
    let s = support::start_fake(Default::default(), |c| c.body_timeout_s = 1).await;
    let mut c = TcpStream::connect(s.http_addr).await.unwrap();
    c.write_all(
        b"POST /v1/correct HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: 1000\r\n\r\n{\"depth\"",
    )
    .await
    .unwrap();
    let t0 = Instant::now();
    let (text, _) = read_until_closed(&mut c, Duration::from_secs(5)).await;
    assert!(text.starts_with("HTTP/1.1 408"), "{text}");
    assert!(
        text.contains("REQUEST_TIMEOUT") && text.contains("--body-timeout-s"),
        "{text}"
    );
    assert!(text.to_ascii_lowercase().contains("x-request-id"), "{text}");
    assert!(t0.elapsed() < Duration::from_secs(4));
    s.shutdown();
    s.wait().await.unwrap();
}

/// `GET /healthz` on a new connection: the answer's first line, or "" when
/// none came within `limit`.
async fn healthz(addr: std::net::SocketAddr, limit: Duration) -> String {
    let mut c = TcpStream::connect(addr).await.unwrap();
    c.write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
        .await
        .unwrap();
    let (text, _) = read_until_closed(&mut c, limit).await;
    text.lines().next().unwrap_or("").to_string()
}

fn closed(listener: &str, reason: &str) -> String {
    format!(r#"plpp_connections_closed_total{{listener="{listener}",reason="{reason}"}}"#)
}

/// Checks the count of closes of `listener` for `reason`, then stops the
/// server.
async fn closes_were(s: plpp::server::RunningServer, listener: &str, reason: &str, n: f64) {
    let text = support::metrics(s.http_addr).await;
    assert_eq!(
        support::metric(&text, &closed(listener, reason)),
        n,
        "{text}"
    );
    s.shutdown();
    s.wait().await.unwrap();
}

#[tokio::test]
async fn at_the_limit_the_longest_idle_connection_makes_room() {
    let s = support::start_fake(Default::default(), |c| c.max_connections = 2).await;
    let mut oldest = TcpStream::connect(s.http_addr).await.unwrap();
    tokio::time::sleep(Duration::from_millis(100)).await;
    let _newer = TcpStream::connect(s.http_addr).await.unwrap();
    tokio::time::sleep(Duration::from_millis(100)).await;
    let t0 = Instant::now();
    assert_eq!(
        healthz(s.http_addr, Duration::from_secs(3)).await,
        "HTTP/1.1 200 OK"
    );
    assert!(t0.elapsed() < Duration::from_secs(1), "{:?}", t0.elapsed());
    let (_, was_closed) = read_until_closed(&mut oldest, Duration::from_secs(3)).await;
    assert!(was_closed, "the longest-idle connection stayed open");
    closes_were(s, "http", "evicted", 1.0).await;
}

/// `n` connects to `addr` at once, each given `limit`: the ones that
/// connected. Nothing accepts them here, so they wait in the kernel's
/// accept queue; a connect whose SYN a full queue dropped is retried only
/// after 1 s, past any `limit` under it.
async fn connect_burst(addr: std::net::SocketAddr, n: usize, limit: Duration) -> Vec<TcpStream> {
    let tries: Vec<_> = (0..n)
        .map(|_| tokio::spawn(tokio::time::timeout(limit, TcpStream::connect(addr))))
        .collect();
    let mut held = Vec::new();
    for t in tries {
        if let Ok(Ok(Ok(c))) = t.await {
            held.push(c);
        }
    }
    held
}

/// Whether the kernel caps listen backlogs below `backlog` (the test that
/// asks for it says SKIPPED).
fn backlog_capped_below(backlog: u32, test: &str) -> bool {
    match plpp::api::listener::somaxconn().filter(|&cap| cap < backlog) {
        Some(cap) => {
            eprintln!("SKIPPED {test}: net.core.somaxconn is {cap}, under the {backlog} it needs");
            true
        }
        None => false,
    }
}

/// The kernel queues as many connections as the backlog asked for (well
/// past tokio's 128), so a burst that arrives while the accept loop makes
/// room at the connection limit is not dropped.
#[tokio::test]
async fn the_backlog_holds_a_burst_of_connections_not_yet_accepted() {
    if backlog_capped_below(
        1024,
        "the_backlog_holds_a_burst_of_connections_not_yet_accepted",
    ) {
        return;
    }
    let limit = Duration::from_millis(500);
    let listener = plpp::api::listener::bind("127.0.0.1:0".parse().unwrap(), 1024).expect("bind");
    let addr = listener.local_addr().expect("local address");
    assert_eq!(connect_burst(addr, 400, limit).await.len(), 400);
    // The same burst against tokio's own bind: the queue overflows
    // (this shows the test can fail).
    let small = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let addr = small.local_addr().expect("local address");
    assert!(connect_burst(addr, 400, limit).await.len() < 400);
}

/// A burst past the limit, all fresh (so none may yet be closed to make
/// room), waits in the kernel's accept queue: every connection completes
/// its handshake at once. With tokio's default backlog of 128 most of the
/// burst was dropped.
#[tokio::test]
async fn a_burst_past_the_limit_is_queued_not_dropped() {
    if backlog_capped_below(1024, "a_burst_past_the_limit_is_queued_not_dropped") {
        return;
    }
    let s = support::start_fake(Default::default(), |c| c.max_connections = 2).await;
    let held = connect_burst(s.http_addr, 400, Duration::from_millis(800)).await;
    assert_eq!(
        held.len(),
        400,
        "connections dropped by a full accept queue"
    );
    drop(held);
    s.shutdown();
    s.wait().await.unwrap();
}

#[tokio::test]
async fn a_new_connection_waits_only_while_every_connection_is_busy() {
    let s = support::start_slow_fake(Duration::from_millis(1500), |c| c.max_connections = 1).await;
    let f = support::synthetic_frame_sized(320, 96);
    let http = reqwest::Client::new();
    let url = format!("http://{}/v1/estimate", s.http_addr);
    // The one connection runs a request the model takes 1.5 s over.
    let busy = tokio::spawn(async move {
        support::post_form(&http, &url, support::form(&f, false, None))
            .await
            .status()
    });
    tokio::time::sleep(Duration::from_millis(500)).await;
    let t0 = Instant::now();
    assert_eq!(
        healthz(s.http_addr, Duration::from_secs(5)).await,
        "HTTP/1.1 200 OK"
    );
    let waited = t0.elapsed();
    assert!(
        waited > Duration::from_millis(500),
        "served beside a busy connection at the limit after {waited:?}"
    );
    assert_eq!(busy.await.unwrap(), 200, "the busy request was cut short");
    s.shutdown();
    s.wait().await.unwrap();
}

#[tokio::test]
async fn the_per_peer_limit_closes_a_peers_extra_connection() {
    let s = support::start_fake(Default::default(), |c| c.max_connections_per_peer = 1).await;
    let _first = TcpStream::connect(s.http_addr).await.unwrap();
    tokio::time::sleep(Duration::from_millis(100)).await;
    let mut second = TcpStream::connect(s.http_addr).await.unwrap();
    let (_, was_closed) = read_until_closed(&mut second, Duration::from_secs(2)).await;
    assert!(
        was_closed,
        "a second connection from one address stayed open"
    );
    s.shutdown();
    s.wait().await.unwrap();
}

/// An HTTP/2 connection (preface and SETTINGS) that then sends nothing.
async fn silent_h2(addr: std::net::SocketAddr) -> TcpStream {
    let mut c = TcpStream::connect(addr).await.unwrap();
    c.write_all(b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n\x00\x00\x00\x04\x00\x00\x00\x00\x00")
        .await
        .unwrap();
    c
}

/// Whether a GOAWAY frame (type 7) is among the frames in `bytes`.
fn has_goaway(bytes: &[u8]) -> bool {
    let mut i = 0;
    while i + 9 <= bytes.len() {
        let len = u32::from_be_bytes([0, bytes[i], bytes[i + 1], bytes[i + 2]]) as usize;
        if bytes[i + 3] == 7 {
            return true;
        }
        i += 9 + len;
    }
    false
}

async fn read_bytes_until_closed(s: &mut TcpStream, limit: Duration) -> (Vec<u8>, bool) {
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    let end = Instant::now() + limit;
    loop {
        match tokio::time::timeout_at(end.into(), s.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => return (out, true),
            Ok(Ok(n)) => out.extend_from_slice(&buf[..n]),
            Err(_) => return (out, false),
        }
    }
}

#[tokio::test]
async fn an_idle_http2_connection_gets_a_goaway_and_is_closed() {
    let s = support::start_fake(Default::default(), |c| c.idle_timeout_s = 1).await;
    for addr in [s.grpc_addr, s.http_addr] {
        let t0 = Instant::now();
        let mut c = silent_h2(addr).await;
        let (bytes, was_closed) = read_bytes_until_closed(&mut c, Duration::from_secs(5)).await;
        assert!(was_closed, "{addr}: still open after 5 s");
        assert!(has_goaway(&bytes), "{addr}: closed without a GOAWAY");
        // 1 s idle, then at most the 1 s close grace (the client never
        // answers the GOAWAY's ping).
        assert!(
            t0.elapsed() < Duration::from_millis(3500),
            "{:?}",
            t0.elapsed()
        );
    }
    let text = support::metrics(s.http_addr).await;
    for listener in ["grpc", "http"] {
        assert_eq!(
            support::metric(&text, &closed(listener, "idle")),
            1.0,
            "{text}"
        );
    }
    s.shutdown();
    s.wait().await.unwrap();
}

#[tokio::test]
async fn an_old_connection_gets_a_goaway_even_while_used() {
    let s = support::start_fake(Default::default(), |c| {
        c.max_connection_age_s = 1;
        c.max_connection_age_grace_s = 1;
    })
    .await;
    let mut c = silent_h2(s.grpc_addr).await;
    let (bytes, was_closed) = read_bytes_until_closed(&mut c, Duration::from_secs(5)).await;
    assert!(was_closed && has_goaway(&bytes));
    closes_were(s, "grpc", "age", 1.0).await;
}

const HELD: &str = "plpp_response_bytes_held";

/// The KITTI-sized frame asking for float32 depth and every point (a
/// response of about 10 MB of JSON), sent on a connection whose client
/// reads nothing and keeps a small receive buffer.
async fn unread_largest(http: std::net::SocketAddr) -> TcpStream {
    let sock = tokio::net::TcpSocket::new_v4().unwrap();
    sock.set_recv_buffer_size(4096).unwrap();
    let mut c = sock.connect(http).await.unwrap();
    c.write_all(&payload::rest_raw(&payload::estimate(1241, 376, true)))
        .await
        .unwrap();
    c
}

#[tokio::test]
async fn an_unread_response_is_given_up_and_the_budget_refuses_work_meanwhile() {
    let s = support::start_fake(Default::default(), |c| {
        c.write_timeout_s = 1;
        c.response_budget_mb = 1;
        c.no_warmup = true;
    })
    .await;
    let stalled = unread_largest(s.http_addr).await;
    let held = support::wait_metric(s.http_addr, HELD, 1.0, Duration::from_secs(10)).await;
    assert!(held > 1e6, "the response is charged: {held}");
    // Spent: a new request is refused before any work, naming the flag.
    let f = support::synthetic_frame_sized(320, 96);
    let http = reqwest::Client::new();
    let url = format!("http://{}/v1/estimate", s.http_addr);
    let r = support::post_form(&http, &url, support::form(&f, false, None)).await;
    assert_eq!(r.status(), 503);
    assert_eq!(r.headers()["retry-after"], "1");
    let body: serde_json::Value = r.json().await.unwrap();
    support::assert_error(&body, "RESOURCE_EXHAUSTED", "--response-budget-mb");
    // The write timeout closes the stalled connection and frees the budget.
    let n = support::wait_metric(
        s.http_addr,
        &closed("http", "write_timeout"),
        1.0,
        Duration::from_secs(5),
    )
    .await;
    assert_eq!(n, 1.0);
    let text = support::metrics(s.http_addr).await;
    assert_eq!(support::metric(&text, HELD), 0.0, "{text}");
    let r = support::post_form(&http, &url, support::form(&f, false, None)).await;
    assert_eq!(r.status(), 200);
    drop(stalled);
    s.shutdown();
    s.wait().await.unwrap();
}

#[tokio::test]
async fn an_unread_http2_response_has_its_stream_reset() {
    use http_body_util::{BodyExt, Full};
    use prost::Message;
    let s = support::start_fake(Default::default(), |c| {
        c.write_timeout_s = 1;
        c.no_warmup = true;
    })
    .await;
    let client = hyper_util::client::legacy::Client::builder(hyper_util::rt::TokioExecutor::new())
        .http2_only(true)
        .http2_initial_stream_window_size(65_535)
        .http2_initial_connection_window_size(65_535)
        .build_http::<Full<bytes::Bytes>>();
    let msg = payload::estimate(1241, 376, true).encode_to_vec();
    let mut framed = vec![0u8];
    framed.extend_from_slice(&(msg.len() as u32).to_be_bytes());
    framed.extend_from_slice(&msg);
    let req = hyper::Request::post(format!("http://{}/plpp.v1.Plpp/Estimate", s.grpc_addr))
        .header("content-type", "application/grpc")
        .header("te", "trailers")
        .body(Full::new(bytes::Bytes::from(framed)))
        .unwrap();
    let resp = client.request(req).await.unwrap();
    // Not read: the server can send 64 KiB of its ~7.5 MB, then nothing.
    let reset = support::wait_metric(
        s.http_addr,
        r#"plpp_streams_reset_total{listener="grpc",reason="write_timeout"}"#,
        1.0,
        Duration::from_secs(10),
    )
    .await;
    assert_eq!(reset, 1.0);
    let got = resp.into_body().collect().await;
    assert!(got.is_err(), "the reset stream delivered a whole body");
    let text = support::metrics(s.http_addr).await;
    assert_eq!(support::metric(&text, HELD), 0.0, "{text}");
    // The server still answers gRPC.
    assert_eq!(support::grpc_health(s.grpc_addr, "").await, 1, "SERVING");
    s.shutdown();
    s.wait().await.unwrap();
}
