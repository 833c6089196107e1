//! gRPC probed over raw HTTP/2, without a gRPC client (whose own timer
//! and codecs would answer first): every expired `grpc-timeout` must come
//! back as DEADLINE_EXCEEDED (status 4) from the server, never CANCELLED
//! or a reset stream; gzip messages are accepted, a gzip bomb is refused
//! with RESOURCE_EXHAUSTED, and responses are gzipped when asked.

use crate::support;

use std::time::Duration;

use http_body_util::{BodyExt, Full};
use hyper_util::client::legacy::Client;
use hyper_util::rt::TokioExecutor;
use prost::Message;

#[tokio::test]
async fn expired_grpc_timeouts_answer_deadline_exceeded() {
    let fake = plpp::stereo::fake::FakeSettings {
        delay: Duration::from_millis(400),
        ..Default::default()
    };
    let s = support::start_fake(fake, |c| c.no_warmup = true).await;
    let f = support::synthetic_frame_sized(320, 96);
    let msg = support::estimate_request(&f, false).encode_to_vec();
    let mut framed = vec![0u8];
    framed.extend_from_slice(&(msg.len() as u32).to_be_bytes());
    framed.extend_from_slice(&msg);
    let client = Client::builder(TokioExecutor::new())
        .http2_only(true)
        .build_http::<Full<bytes::Bytes>>();
    let mut seen = Vec::new();
    for timeout in ["1m", "3m", "5m", "10m", "30m", "60m", "120m", "250m"] {
        for _ in 0..3 {
            let req = hyper::Request::post(format!("http://{}/plpp.v1.Plpp/Estimate", s.grpc_addr))
                .header("content-type", "application/grpc")
                .header("te", "trailers")
                .header("grpc-timeout", timeout)
                .body(Full::new(bytes::Bytes::from(framed.clone())))
                .unwrap();
            let resp = client.request(req).await.expect("a response, not a reset");
            let head_status = resp
                .headers()
                .get("grpc-status")
                .map(|v| v.to_str().unwrap().to_string());
            let collected = resp.into_body().collect().await.expect("a complete body");
            let trailer_status = collected
                .trailers()
                .and_then(|t| t.get("grpc-status"))
                .map(|v| v.to_str().unwrap().to_string());
            let status = head_status.or(trailer_status).unwrap_or_default();
            seen.push((timeout, status));
        }
    }
    assert!(
        seen.iter().all(|(_, st)| st == "4"),
        "grpc-status by timeout (4 = DEADLINE_EXCEEDED): {seen:?}"
    );
    s.shutdown();
    s.wait().await.unwrap();
}

/// A gRPC frame of `msg`, compressed (flag 1) or not.
fn grpc_frame(msg: &[u8], compressed: bool) -> Vec<u8> {
    let mut framed = vec![u8::from(compressed)];
    framed.extend_from_slice(&(msg.len() as u32).to_be_bytes());
    framed.extend_from_slice(msg);
    framed
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    use std::io::Write;
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

/// One raw Estimate call: the response's grpc-status and grpc-encoding.
async fn raw_call(
    addr: std::net::SocketAddr,
    body: Vec<u8>,
    headers: &[(&str, &str)],
) -> (String, Option<String>) {
    let client = Client::builder(TokioExecutor::new())
        .http2_only(true)
        .build_http::<Full<bytes::Bytes>>();
    let mut req = hyper::Request::post(format!("http://{addr}/plpp.v1.Plpp/Estimate"))
        .header("content-type", "application/grpc")
        .header("te", "trailers");
    for (k, v) in headers {
        req = req.header(*k, *v);
    }
    let resp = client
        .request(req.body(Full::new(bytes::Bytes::from(body))).unwrap())
        .await
        .unwrap();
    let encoding = resp
        .headers()
        .get("grpc-encoding")
        .map(|v| v.to_str().unwrap().to_string());
    let head = resp
        .headers()
        .get("grpc-status")
        .map(|v| v.to_str().unwrap().to_string());
    let collected = resp.into_body().collect().await.unwrap();
    let trailer = collected
        .trailers()
        .and_then(|t| t.get("grpc-status"))
        .map(|v| v.to_str().unwrap().to_string());
    (head.or(trailer).unwrap_or_default(), encoding)
}

#[tokio::test]
async fn gzip_is_accepted_bounded_by_the_message_limit_and_sent_when_asked() {
    let s = support::start_fake(Default::default(), |c| {
        c.no_warmup = true;
        c.max_message_mb = 8;
    })
    .await;
    let f = support::synthetic_frame_sized(320, 96);
    let msg = support::estimate_request(&f, false).encode_to_vec();
    // A gzip request, answered gzipped because the client accepts it.
    let (status, encoding) = raw_call(
        s.grpc_addr,
        grpc_frame(&gzip(&msg), true),
        &[("grpc-encoding", "gzip"), ("grpc-accept-encoding", "gzip")],
    )
    .await;
    assert_eq!(status, "0");
    assert_eq!(encoding.as_deref(), Some("gzip"));
    // Without grpc-accept-encoding the answer is plain.
    let (status, encoding) = raw_call(s.grpc_addr, grpc_frame(&msg, false), &[]).await;
    assert_eq!((status.as_str(), encoding), ("0", None));
    // 32 MiB of zeros (32 KiB of gzip) against the 8 MiB limit (the
    // attack suite's `compressed` class watches the server's RSS).
    let bomb = gzip(&vec![0u8; 32 << 20]);
    let (status, _) = raw_call(
        s.grpc_addr,
        grpc_frame(&bomb, true),
        &[("grpc-encoding", "gzip")],
    )
    .await;
    assert_eq!(status, "8", "RESOURCE_EXHAUSTED");
    // deflate and zstd are not accepted.
    for enc in ["deflate", "zstd"] {
        let (status, _) = raw_call(
            s.grpc_addr,
            grpc_frame(&bomb, true),
            &[("grpc-encoding", enc)],
        )
        .await;
        assert_eq!(status, "12", "{enc}: UNIMPLEMENTED");
    }
    s.shutdown();
    s.wait().await.unwrap();
}
