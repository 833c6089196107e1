//! Request bodies under a budget: admission from the headers (a full stage
//! is refused before the body is read, over both protocols; an admitted
//! request holds its place while its body uploads, for a lease), and the
//! request-byte budget (a body that does not fit is refused whole and
//! holds nothing).

use crate::support;

use std::time::Duration;

use http_body_util::BodyExt;
use tokio::io::AsyncWriteExt;

const HELD: &str = "plpp_request_bytes_held";
const DROPPED: &str = r#"plpp_dropped_total{reason="request_budget"}"#;

/// Polls until `series` is exactly `value` (or `timeout` passes).
async fn wait_exact(http: std::net::SocketAddr, series: &str, value: f64) -> f64 {
    let t0 = std::time::Instant::now();
    loop {
        let v = support::metric(&support::metrics(http).await, series);
        if v == value || t0.elapsed() > Duration::from_secs(5) {
            return v;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

#[tokio::test]
async fn a_body_over_the_request_budget_is_refused_whole_over_both_protocols() {
    let s = support::start_fake(Default::default(), |c| {
        c.request_budget_mb = 1;
        c.no_warmup = true;
    })
    .await;
    let m = support::metrics(s.http_addr).await;
    assert!(
        m.contains(&format!("{DROPPED} 0")),
        "published at zero: {m}"
    );
    assert!(m.contains(&format!("{HELD} 0")), "{m}");
    // REST: a 4 MiB scan against a 1 MiB budget. The refusal comes while
    // the client still uploads, and the rest of the body is read and
    // dropped, so the client reads its 503 instead of a reset connection.
    let f = support::synthetic_frame_sized(320, 96);
    let http = reqwest::Client::new();
    let url = format!("http://{}/v1/estimate", s.http_addr);
    let scan = reqwest::multipart::Part::bytes(vec![0u8; 4 << 20]).file_name("scan.bin");
    let r = support::post_form(
        &http,
        &url,
        support::form(&f, false, None).part("lidar", scan),
    )
    .await;
    assert_eq!(r.status(), 503);
    assert_eq!(r.headers()["retry-after"], "1");
    let body: serde_json::Value = r.json().await.unwrap();
    support::assert_error(&body, "RESOURCE_EXHAUSTED", "--request-budget-mb");
    assert_eq!(
        wait_exact(s.http_addr, HELD, 0.0).await,
        0.0,
        "nothing held"
    );
    // gRPC: a 3 MiB message.
    let mut big = support::estimate_request(&f, false);
    big.ground_truth_points = vec![0u8; 3 << 20];
    let mut client = support::grpc_client(s.grpc_addr).await;
    let e = client.estimate(big).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::ResourceExhausted, "{e:?}");
    assert!(e.message().contains("--request-budget-mb"), "{e:?}");
    assert_eq!(e.metadata().get("retry-after").unwrap(), "1");
    let m = support::metrics(s.http_addr).await;
    assert_eq!(support::metric(&m, DROPPED), 2.0, "{m}");
    assert_eq!(wait_exact(s.http_addr, HELD, 0.0).await, 0.0);
    // A request that fits is served, over both protocols.
    client
        .estimate(support::estimate_request(&f, false))
        .await
        .expect("a small Estimate fits");
    let r = support::post_form(&http, &url, support::form(&f, false, None)).await;
    assert_eq!(r.status(), 200);
    assert_eq!(wait_exact(s.http_addr, HELD, 0.0).await, 0.0, "released");
    s.shutdown();
    s.wait().await.unwrap();
}

/// gRPC: with the model queue full, a call is answered from its headers
/// alone: the client's body never ends, and the answer comes anyway.
#[tokio::test]
async fn a_grpc_call_to_a_full_queue_is_refused_before_its_body() {
    let s = support::start_fake(Default::default(), |c| {
        c.queue_capacity = 1;
        c.no_warmup = true;
    })
    .await;
    let held = s.engine.hold_model_place().unwrap();
    let (tx, rx) = tokio::sync::mpsc::unbounded_channel::<
        Result<hyper::body::Frame<bytes::Bytes>, std::convert::Infallible>,
    >();
    let rx = Box::pin(futures_util::stream::unfold(rx, |mut rx| async move {
        rx.recv().await.map(|frame| (frame, rx))
    }));
    // The five-byte gRPC prefix of a 1 MiB message, and nothing more.
    let mut prefix = vec![0u8];
    prefix.extend_from_slice(&(1u32 << 20).to_be_bytes());
    tx.send(Ok(hyper::body::Frame::data(bytes::Bytes::from(prefix))))
        .unwrap();
    let client = hyper_util::client::legacy::Client::builder(hyper_util::rt::TokioExecutor::new())
        .http2_only(true)
        .build_http::<http_body_util::StreamBody<_>>();
    let req = hyper::Request::post(format!("http://{}/plpp.v1.Plpp/Estimate", s.grpc_addr))
        .header("content-type", "application/grpc")
        .header("te", "trailers")
        .body(http_body_util::StreamBody::new(rx))
        .unwrap();
    let resp = tokio::time::timeout(Duration::from_secs(5), client.request(req))
        .await
        .expect("answered without the body")
        .unwrap();
    assert_eq!(resp.headers()["grpc-status"], "8", "{:?}", resp.headers());
    assert_eq!(resp.headers()["retry-after"], "1");
    let m = support::metrics(s.http_addr).await;
    assert_eq!(
        support::metric(&m, r#"plpp_dropped_total{reason="queue_full"}"#),
        1.0,
        "{m}"
    );
    assert_eq!(
        support::metric(
            &m,
            r#"plpp_requests_total{method="Estimate",status="RESOURCE_EXHAUSTED"}"#
        ),
        1.0,
        "counted as the service counts its calls: {m}"
    );
    let _ = resp.into_body().collect().await;
    drop(tx);
    // With the place free, a call is served.
    drop(held);
    let f = support::synthetic_frame_sized(320, 96);
    let mut c = support::grpc_client(s.grpc_addr).await;
    c.estimate(support::estimate_request(&f, false))
        .await
        .expect("served");
    s.shutdown();
    s.wait().await.unwrap();
}

/// REST: an admitted upload holds the only place in the model queue, so a
/// second request is refused at once; once the upload has taken longer
/// than its lease, the place is free for others.
#[tokio::test]
async fn a_slow_upload_holds_its_place_only_for_its_lease() {
    let s = support::start_fake(Default::default(), |c| {
        c.queue_capacity = 1;
        c.no_warmup = true;
    })
    .await;
    let mut slow = tokio::net::TcpStream::connect(s.http_addr).await.unwrap();
    slow.write_all(
        b"POST /v1/estimate HTTP/1.1\r\nhost: t\r\ncontent-type: multipart/form-data; boundary=b\r\ncontent-length: 1000000\r\n\r\n--b\r\n",
    )
    .await
    .unwrap();
    let depth =
        support::wait_metric(s.http_addr, "plpp_queue_depth", 1.0, Duration::from_secs(5)).await;
    assert_eq!(depth, 1.0, "the upload holds its place");
    let f = support::synthetic_frame_sized(320, 96);
    let http = reqwest::Client::new();
    let url = format!("http://{}/v1/estimate", s.http_addr);
    let r = support::post_form(&http, &url, support::form(&f, false, None)).await;
    assert_eq!(r.status(), 429, "refused while the place is held");
    tokio::time::sleep(plpp::api::admission::PLACE_LEASE + Duration::from_millis(300)).await;
    let r = support::post_form(&http, &url, support::form(&f, false, None)).await;
    assert_eq!(r.status(), 200, "served once the lease ran out");
    drop(slow);
    s.shutdown();
    s.wait().await.unwrap();
}
