//! Compressed gRPC messages that inflate far past the message limit: a
//! gzip "bomb" (zeros: about 1 MB inflating to 1 GB at full size), sent
//! over and over on two connections until the attack ends, between
//! messages that claim deflate or zstd (which the server does not
//! accept). The server must refuse each without inflating beyond its
//! message limit: gzip RESOURCE_EXHAUSTED, the others UNIMPLEMENTED.

use std::collections::BTreeMap;
use std::io::Write;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use bytes::Bytes;
use http_body_util::{BodyExt, Full};
use hyper_util::client::legacy::Client;
use hyper_util::rt::TokioExecutor;

use super::h2raw::grpc_message;
use super::{Ctx, Notes, Outcome};

/// Senders at once.
const PARALLEL: usize = 2;

/// gzip of `inflated` zero bytes.
pub(crate) fn gzip_zeros(inflated: usize) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
    let zeros = vec![0u8; 1 << 20];
    let mut left = inflated;
    while left > 0 {
        let n = left.min(zeros.len());
        e.write_all(&zeros[..n]).expect("in-memory gzip");
        left -= n;
    }
    e.finish().expect("in-memory gzip")
}

/// The grpc-status of one call with `encoding` and a compressed `message`.
async fn call(
    client: &Client<hyper_util::client::legacy::connect::HttpConnector, Full<Bytes>>,
    addr: std::net::SocketAddr,
    encoding: &str,
    message: Bytes,
) -> String {
    let req = hyper::Request::post(format!("http://{addr}/plpp.v1.Plpp/Estimate"))
        .header("content-type", "application/grpc")
        .header("te", "trailers")
        .header("grpc-encoding", encoding)
        .body(Full::new(message));
    let Ok(req) = req else {
        return "bad request".into();
    };
    let resp =
        match tokio::time::timeout(std::time::Duration::from_secs(30), client.request(req)).await {
            Ok(Ok(r)) => r,
            Ok(Err(e)) => return format!("transport: {e}"),
            Err(_) => return "no answer in 30 s".into(),
        };
    let head = resp
        .headers()
        .get("grpc-status")
        .and_then(|v| v.to_str().ok())
        .map(str::to_string);
    let trailers = match resp.into_body().collect().await {
        Ok(c) => c
            .trailers()
            .and_then(|t| t.get("grpc-status"))
            .and_then(|v| v.to_str().ok())
            .map(str::to_string),
        Err(e) => return format!("body: {e}"),
    };
    match head.or(trailers).as_deref() {
        Some("8") => "RESOURCE_EXHAUSTED".into(),
        Some("12") => "UNIMPLEMENTED".into(),
        Some(s) => format!("grpc-status {s}"),
        None => "no grpc-status".into(),
    }
}

/// The bomb as a gRPC message (compressed flag set).
pub(crate) fn bomb(inflated: usize) -> Bytes {
    Bytes::from(grpc_message(&gzip_zeros(inflated), true))
}

pub(crate) async fn run(ctx: &Ctx) -> Outcome {
    let bomb = ctx
        .bomb
        .clone()
        .unwrap_or_else(|| bomb(ctx.scale.bomb_bytes));
    let other = Bytes::from(grpc_message(&[0x28, 0xb5, 0x2f, 0xfd, 1, 2, 3, 4], true));
    let seen: Arc<Mutex<BTreeMap<String, usize>>> = Arc::default();
    let mut tasks = Vec::new();
    for _ in 0..PARALLEL {
        let (bomb, other, seen, addr, until) = (
            bomb.clone(),
            other.clone(),
            seen.clone(),
            ctx.grpc,
            ctx.until,
        );
        tasks.push(tokio::spawn(async move {
            let client = Client::builder(TokioExecutor::new())
                .http2_only(true)
                .build_http::<Full<Bytes>>();
            let mut i = 0usize;
            while Instant::now() < until {
                let (encoding, message) = match i % 3 {
                    0 | 1 => ("gzip", bomb.clone()),
                    _ if i % 2 == 0 => ("deflate", other.clone()),
                    _ => ("zstd", other.clone()),
                };
                let got = call(&client, addr, encoding, message).await;
                *seen
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .entry(format!("{encoding}: {got}"))
                    .or_insert(0) += 1;
                i += 1;
            }
        }));
    }
    for t in tasks {
        let _ = t.await;
    }
    let seen = std::mem::take(&mut *seen.lock().unwrap_or_else(|p| p.into_inner()));
    let wrong: Vec<&String> = seen
        .keys()
        .filter(|k| {
            !matches!(
                k.as_str(),
                "gzip: RESOURCE_EXHAUSTED" | "deflate: UNIMPLEMENTED" | "zstd: UNIMPLEMENTED"
            )
        })
        .collect();
    let expected = if wrong.is_empty() && seen.contains_key("gzip: RESOURCE_EXHAUSTED") {
        Ok(())
    } else {
        Err(format!(
            "gzip bombs should get RESOURCE_EXHAUSTED, deflate and zstd UNIMPLEMENTED; seen {seen:?}"
        ))
    };
    let mut notes = Notes::new();
    notes.insert("bomb compressed bytes".into(), bomb.len().into());
    notes.insert("bomb inflated bytes".into(), ctx.scale.bomb_bytes.into());
    notes.insert(
        "answers".into(),
        serde_json::to_value(&seen).unwrap_or_default(),
    );
    Outcome::expecting(notes, expected)
}
