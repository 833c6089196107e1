//! Slowloris on HTTP/1: request headers, or a request body, sent a byte
//! at a time, a second apart, never finished.

use std::time::Duration;

use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;

use super::hold::{held, until_closed};
use super::{Ctx, Outcome};

/// Writes `head`, then `drip` a byte a second until the server closes the
/// connection (or answers: a refusal ends the trickle too).
async fn trickle(s: TcpStream, head: &'static [u8], drip: u8) {
    let (mut r, mut w) = s.into_split();
    let writer = async move {
        if w.write_all(head).await.is_err() {
            return;
        }
        loop {
            tokio::time::sleep(Duration::from_secs(1)).await;
            if w.write_all(&[drip]).await.is_err() {
                return;
            }
        }
    };
    let reader = async move { until_closed(&mut r).await };
    tokio::select! {
        _ = writer => {}
        _ = reader => {}
    }
}

async fn headers(s: TcpStream) {
    trickle(s, b"GET /healthz HTTP/1.1\r\nHost: x\r\nX-Slow: ", b'a').await
}

async fn body(s: TcpStream) {
    trickle(
        s,
        b"POST /v1/correct HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\nContent-Length: 1000000\r\n\r\n{\"depth\":\"",
        b'A',
    )
    .await
}

/// Headers a byte a second.
pub(crate) async fn slow_headers(ctx: &Ctx) -> Outcome {
    held(ctx.http, ctx.scale.connections, ctx, headers).await
}

/// A body a byte a second (the headers complete: the request is in flight).
pub(crate) async fn slow_body(ctx: &Ctx) -> Outcome {
    held(ctx.http, ctx.scale.connections, ctx, body).await
}
