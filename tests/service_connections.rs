//! Connection bounds of the listeners: request headers and bodies must
//! arrive in time, and connections at once are limited.

mod support;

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

#[tokio::test]
async fn connections_beyond_the_limit_wait_until_one_closes() {
    let s = support::start_fake(Default::default(), |c| c.max_connections = 2).await;
    let a = TcpStream::connect(s.http_addr).await.unwrap();
    let _b = TcpStream::connect(s.http_addr).await.unwrap();
    // Let the server accept both.
    tokio::time::sleep(Duration::from_millis(200)).await;
    let mut third = TcpStream::connect(s.http_addr).await.unwrap();
    third
        .write_all(b"GET /healthz HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
        .await
        .unwrap();
    let (text, _) = read_until_closed(&mut third, Duration::from_millis(700)).await;
    assert!(text.is_empty(), "served beyond the limit: {text}");
    drop(a);
    let (text, _) = read_until_closed(&mut third, Duration::from_secs(5)).await;
    assert!(text.starts_with("HTTP/1.1 200"), "{text}");
    s.shutdown();
    s.wait().await.unwrap();
}
