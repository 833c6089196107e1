//! gRPC deadlines probed over raw HTTP/2, without a gRPC client (whose own
//! timer would answer first): every expired `grpc-timeout` must come back
//! as DEADLINE_EXCEEDED (status 4) from the server, never CANCELLED or a
//! reset stream.

mod support;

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
