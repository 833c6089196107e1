//! Injected faults: a model file missing or corrupt at start, a failing
//! model batch. (A panicking GDC worker: `service::pool`'s unit test.)

use crate::support;

use std::process::Command;
use std::time::Duration;

/// `plpp serve` on free ports with `model`; its exit status and stderr.
fn serve_with_model(model: &std::path::Path) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_plpp"))
        .args([
            "serve",
            "--backend",
            "ort",
            "--grpc-addr",
            "127.0.0.1:0",
            "--http-addr",
            "127.0.0.1:0",
        ])
        .arg("--model")
        .arg(model)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

#[test]
fn a_missing_or_corrupt_model_stops_the_start_with_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.onnx");
    let (code, err) = serve_with_model(&missing);
    assert!(code.is_some_and(|c| c != 0), "exit {code:?}: {err}");
    assert!(err.contains("nope.onnx"), "{err}");
    let corrupt = dir.path().join("corrupt.onnx");
    std::fs::write(&corrupt, b"this is not an ONNX model").unwrap();
    let (code, err) = serve_with_model(&corrupt);
    assert!(code.is_some_and(|c| c != 0), "exit {code:?}: {err}");
    assert!(err.contains("corrupt.onnx"), "{err}");
}

#[tokio::test]
async fn a_failing_model_batch_fails_only_its_requests() {
    let fake = plpp::stereo::fake::FakeSettings {
        fail_batches: std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(1)),
        ..Default::default()
    };
    let s = support::start_fake(fake, |c| c.no_warmup = true).await;
    let f = support::synthetic_frame();
    let url = format!("http://{}/v1/estimate", s.http_addr);
    let http = reqwest::Client::new();
    let r = support::post_form(&http, &url, support::form(&f, false, None)).await;
    assert_eq!(r.status(), 500);
    let body: serde_json::Value = r.json().await.unwrap();
    assert_eq!(body["error"]["code"], "INTERNAL", "{body}");
    // The next batch runs, over both protocols.
    let r = support::post_form(&http, &url, support::form(&f, false, None)).await;
    assert_eq!(r.status(), 200);
    let mut client = support::grpc_client(s.grpc_addr).await;
    client
        .estimate(support::estimate_request(&f, false))
        .await
        .expect("served after a failed batch");
    tokio::time::sleep(Duration::from_millis(10)).await;
    s.shutdown();
    s.wait().await.unwrap();
}
