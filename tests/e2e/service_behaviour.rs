//! Queueing behaviour: batching, a full queue refuses, a passed deadline is
//! dropped, a cancelled call's work is removed, shutdown drains. A long
//! `max_queue_delay` holds requests in the queue long enough to act on them
//! with the fast tiny model.

use crate::support;

use std::time::Duration;

use serde_json::Value;

#[tokio::test]
async fn concurrent_requests_are_batched() {
    let s = support::start_fake(Default::default(), |c| {
        c.max_batch_size = 4;
        c.max_queue_delay_ms = 400;
    })
    .await;
    // two frame sizes in one batch: 1241x376 and 1226x370
    let frames = [
        support::synthetic_frame(),
        support::synthetic_frame_sized(1226, 370),
    ];
    let http = reqwest::Client::new();
    let url = format!("http://{}/v1/estimate", s.http_addr);
    let mut tasks = Vec::new();
    for i in 0..4 {
        let form = support::form(&frames[i % 2], false, None);
        let (http, url) = (http.clone(), url.clone());
        tasks.push(tokio::spawn(async move {
            let r = http.post(url).multipart(form).send().await.unwrap();
            assert_eq!(r.status(), 200);
            r.json::<Value>().await.unwrap()
        }));
    }
    let mut sizes = Vec::new();
    for t in tasks {
        let j = t.await.unwrap();
        sizes.push(j["timings"]["batch_size"].as_u64().unwrap());
    }
    let m = support::metrics(s.http_addr).await;
    let runs = support::metric(&m, "plpp_batch_size_count");
    let singles = support::metric(&m, r#"plpp_batch_size_bucket{le="1"}"#);
    assert!(
        runs < 4.0 && singles < runs,
        "batches: {runs} runs, {singles} of size 1; {sizes:?}"
    );
    assert!(sizes.iter().any(|&b| b > 1), "{sizes:?}");
    s.shutdown();
    s.wait().await.unwrap();
}

#[tokio::test]
async fn full_queue_refuses_at_once_with_retry_after() {
    let s = support::start_fake(Default::default(), |c| {
        c.max_batch_size = 8;
        c.max_queue_delay_ms = 1500;
        c.queue_capacity = 2;
    })
    .await;
    let f = support::synthetic_frame();
    let http = reqwest::Client::new();
    let url = format!("http://{}/v1/estimate", s.http_addr);
    let mut waiting = Vec::new();
    for _ in 0..2 {
        let (http, url, form) = (http.clone(), url.clone(), support::form(&f, false, None));
        waiting.push(tokio::spawn(async move {
            http.post(url)
                .multipart(form)
                .send()
                .await
                .unwrap()
                .status()
        }));
    }
    let depth =
        support::wait_metric(s.http_addr, "plpp_queue_depth", 2.0, Duration::from_secs(5)).await;
    assert_eq!(depth, 2.0);
    let t0 = std::time::Instant::now();
    let r = support::post_form(&http, &url, support::form(&f, false, None)).await;
    assert_eq!(r.status(), 429);
    assert_eq!(r.headers()["retry-after"], "1");
    let j: Value = r.json().await.unwrap();
    assert_eq!(j["error"]["code"], "RESOURCE_EXHAUSTED");
    assert!(
        t0.elapsed() < Duration::from_millis(1000),
        "refused at once: {:?}",
        t0.elapsed()
    );
    // gRPC says the same
    let mut client = support::grpc_client(s.grpc_addr).await;
    let e = client
        .estimate(support::estimate_request(&f, false))
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::ResourceExhausted);
    assert_eq!(e.metadata().get("retry-after").unwrap(), "1");
    for w in waiting {
        assert_eq!(w.await.unwrap(), 200);
    }
    let m = support::metrics(s.http_addr).await;
    assert_eq!(
        support::metric(&m, r#"plpp_dropped_total{reason="queue_full"}"#),
        2.0
    );
    s.shutdown();
    s.wait().await.unwrap();
}

#[tokio::test]
async fn passed_deadline_is_dropped_before_the_model() {
    let s = support::start_fake(Default::default(), |c| {
        c.max_batch_size = 8;
        c.max_queue_delay_ms = 600;
    })
    .await;
    let f = support::synthetic_frame();
    let r = reqwest::Client::new()
        .post(format!("http://{}/v1/estimate", s.http_addr))
        .header("x-request-timeout-ms", "150")
        .multipart(support::form(&f, false, None))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 504);
    let j: Value = r.json().await.unwrap();
    assert_eq!(j["error"]["code"], "DEADLINE_EXCEEDED");
    // gRPC: the grpc-timeout header as a client sends it (set here by hand,
    // so that the client does not race the server with its own timer)
    let mut client = support::grpc_client(s.grpc_addr).await;
    let mut req = tonic::Request::new(support::estimate_request(&f, false));
    req.metadata_mut()
        .insert("grpc-timeout", "150m".parse().unwrap());
    let e = client.estimate(req).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::DeadlineExceeded, "{e:?}");
    // when the batch window closes, both are dropped, not run
    let dropped = support::wait_metric(
        s.http_addr,
        r#"plpp_dropped_total{reason="deadline"}"#,
        2.0,
        Duration::from_secs(3),
    )
    .await;
    assert_eq!(dropped, 2.0);
    let m = support::metrics(s.http_addr).await;
    // only the warm-up ran the model (it is not a batch)
    assert_eq!(support::metric(&m, "plpp_batch_size_count"), 0.0, "{m}");
    s.shutdown();
    s.wait().await.unwrap();
}

#[tokio::test]
async fn cancelled_call_removes_its_queued_work() {
    let s = support::start_fake(Default::default(), |c| {
        c.max_batch_size = 8;
        c.max_queue_delay_ms = 600;
    })
    .await;
    let f = support::synthetic_frame();
    let mut client = support::grpc_client(s.grpc_addr).await;
    // no deadline sent: the client gives up by dropping the call (RST_STREAM)
    let call = client.estimate(support::estimate_request(&f, false));
    assert!(tokio::time::timeout(Duration::from_millis(200), call)
        .await
        .is_err());
    let n = support::wait_metric(
        s.http_addr,
        r#"plpp_dropped_total{reason="cancelled"}"#,
        1.0,
        Duration::from_secs(3),
    )
    .await;
    assert_eq!(n, 1.0);
    let m = support::metrics(s.http_addr).await;
    assert_eq!(support::metric(&m, "plpp_batch_size_count"), 0.0, "{m}");
    assert_eq!(support::metric(&m, "plpp_queue_depth"), 0.0);
    s.shutdown();
    s.wait().await.unwrap();
}

#[tokio::test]
async fn shutdown_drains_in_flight_work_and_stops_accepting() {
    let s = support::start_fake(Default::default(), |c| {
        c.max_batch_size = 8;
        c.max_queue_delay_ms = 500;
    })
    .await;
    let f = support::synthetic_frame();
    let url = format!("http://{}/v1/estimate", s.http_addr);
    let form = support::form(&f, false, None);
    let inflight = tokio::spawn(async move {
        reqwest::Client::new()
            .post(url)
            .multipart(form)
            .send()
            .await
            .unwrap()
            .status()
    });
    let depth =
        support::wait_metric(s.http_addr, "plpp_queue_depth", 1.0, Duration::from_secs(5)).await;
    assert_eq!(depth, 1.0);
    let http_addr = s.http_addr;
    s.shutdown();
    let t0 = std::time::Instant::now();
    tokio::time::timeout(Duration::from_secs(10), s.wait())
        .await
        .expect("stops within the grace period")
        .unwrap();
    assert_eq!(inflight.await.unwrap(), 200, "the queued request finished");
    assert!(t0.elapsed() < Duration::from_secs(5));
    assert!(
        reqwest::get(format!("http://{http_addr}/healthz"))
            .await
            .is_err(),
        "no longer accepting"
    );
}

#[tokio::test]
async fn rest_client_that_hangs_up_removes_its_queued_work() {
    let s = support::start_fake(Default::default(), |c| {
        c.max_batch_size = 8;
        c.max_queue_delay_ms = 600;
    })
    .await;
    let f = support::synthetic_frame();
    // the client gives up after 200 ms and closes the connection
    let r = reqwest::Client::builder()
        .timeout(Duration::from_millis(200))
        .build()
        .unwrap()
        .post(format!("http://{}/v1/estimate", s.http_addr))
        .multipart(support::form(&f, false, None))
        .send()
        .await;
    assert!(r.is_err());
    let n = support::wait_metric(
        s.http_addr,
        r#"plpp_dropped_total{reason="cancelled"}"#,
        1.0,
        Duration::from_secs(3),
    )
    .await;
    assert_eq!(n, 1.0);
    let m = support::metrics(s.http_addr).await;
    assert_eq!(support::metric(&m, "plpp_batch_size_count"), 0.0, "{m}");
    s.shutdown();
    s.wait().await.unwrap();
}

#[tokio::test]
async fn a_full_gdc_stage_refuses_correct_at_once_over_both_protocols() {
    let s = support::start_fake(Default::default(), |c| c.gdc_queue_capacity = 2).await;
    let f = support::synthetic_frame();
    let m = support::metrics(s.http_addr).await;
    assert!(
        m.contains(r#"plpp_dropped_total{reason="gdc_full"} 0"#),
        "refusal counters are published at zero: {m}"
    );
    // Hold both places, as two long corrections would.
    let held = [
        s.engine.hold_gdc_place().unwrap(),
        s.engine.hold_gdc_place().unwrap(),
    ];
    let depth = plpp::synthetic::render_frame(1241, 376)
        .unwrap()
        .truth
        .to_npy();
    let form = || support::correct_form(&f, &depth);
    let url = format!("http://{}/v1/correct", s.http_addr);
    let r = reqwest::Client::new()
        .post(&url)
        .multipart(form())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 429);
    assert_eq!(r.headers()["retry-after"], "1");
    assert!(r.headers().contains_key("x-request-id"));
    let j: Value = r.json().await.unwrap();
    assert_eq!(j["error"]["code"], "RESOURCE_EXHAUSTED", "{j}");
    let mut client = support::grpc_client(s.grpc_addr).await;
    let req = support::correct_request(&f, depth.clone());
    let e = client.correct(req.clone()).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::ResourceExhausted, "{e:?}");
    assert_eq!(e.metadata().get("retry-after").unwrap(), "1");
    // An estimate needs a place after the model too.
    let e = client
        .estimate(support::estimate_request(&f, true))
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::ResourceExhausted, "{e:?}");
    let m = support::metrics(s.http_addr).await;
    assert_eq!(
        support::metric(&m, r#"plpp_dropped_total{reason="gdc_full"}"#),
        3.0,
        "{m}"
    );
    // With the places free again, the same requests are served.
    drop(held);
    let r = reqwest::Client::new()
        .post(&url)
        .multipart(form())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    client.correct(req).await.expect("served");
    s.shutdown();
    s.wait().await.unwrap();
}

#[tokio::test]
async fn a_deadline_stops_long_gdc_work_and_frees_the_worker() {
    use plpp::api::proto as pb;
    let s = support::start_fake(Default::default(), |c| c.gdc_workers = 1).await;
    let f = support::synthetic_frame();
    // Paper mode to a residual it can never reach, on the whole image: a
    // long run without the stop.
    let endless = r#"{"mode":"paper","paper_tolerance":1e-12,"max_iterations":100000,"band":null,"voxel":null}"#;
    let options = format!(r#"{{"simulate_beams":4,"gdc_options":{endless}}}"#);
    let t0 = std::time::Instant::now();
    let r = reqwest::Client::new()
        .post(format!("http://{}/v1/estimate", s.http_addr))
        .header("x-request-timeout-ms", "1500")
        .multipart(support::form(&f, true, Some(&options)))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 504);
    let mut client = support::grpc_client(s.grpc_addr).await;
    let mut req = support::estimate_request(&f, true);
    req.options = Some(pb::Options {
        simulate_beams: 4,
        gdc_json: endless.into(),
        ..Default::default()
    });
    let mut req = tonic::Request::new(req);
    req.metadata_mut()
        .insert("grpc-timeout", "1500m".parse().unwrap());
    let e = client.estimate(req).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::DeadlineExceeded, "{e:?}");
    // The one GDC worker is free again: a normal request is answered at
    // once, not after the endless runs.
    let r = client
        .estimate(support::estimate_request(&f, true))
        .await
        .expect("served");
    assert!(r.into_inner().corrected_depth.is_some());
    assert!(
        t0.elapsed() < Duration::from_secs(20),
        "{:?}: the stopped runs held the worker",
        t0.elapsed()
    );
    s.shutdown();
    s.wait().await.unwrap();
}

#[tokio::test]
async fn readiness_turns_false_while_gdc_is_stalled_and_when_draining() {
    use tonic_health::pb::health_check_response::ServingStatus;
    let s = support::start_fake(Default::default(), |c| {
        c.gdc_workers = 1;
        c.gdc_stall_s = 1;
    })
    .await;
    let f = support::synthetic_frame();
    let http = reqwest::Client::new();
    let readyz = || async {
        let r = http
            .get(format!("http://{}/readyz", s.http_addr))
            .send()
            .await
            .unwrap();
        (r.status().as_u16(), r.text().await.unwrap())
    };
    assert_eq!(readyz().await.0, 200);
    // One long correction holds the only worker (until its 6 s deadline),
    // a second waits behind it.
    let long = r#"{"mode":"paper","paper_tolerance":1e-12,"max_iterations":100000,"band":null,"voxel":null}"#;
    let options = format!(r#"{{"simulate_beams":4,"gdc_options":{long}}}"#);
    let send = |timeout_ms: &'static str, opts: Option<String>| {
        let req = http
            .post(format!("http://{}/v1/estimate", s.http_addr))
            .header("x-request-timeout-ms", timeout_ms)
            .multipart(support::form(&f, true, opts.as_deref()));
        tokio::spawn(async move { req.send().await.unwrap().status().as_u16() })
    };
    let first = send("6000", Some(options));
    tokio::time::sleep(Duration::from_millis(500)).await;
    let second = send("20000", None);
    // Past the 1 s stall bound with work waiting: not ready, both ways.
    let mut seen = (0, String::new());
    for _ in 0..40 {
        seen = readyz().await;
        if seen.0 == 503 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(seen, (503, "GDC workers stalled\n".to_string()));
    tokio::time::sleep(Duration::from_millis(600)).await;
    assert_eq!(
        support::grpc_health(s.grpc_addr, "plpp.v1.Plpp").await,
        ServingStatus::NotServing as i32
    );
    // The long one stops at its deadline, the waiting one runs: ready again.
    assert_eq!(first.await.unwrap(), 504);
    assert_eq!(second.await.unwrap(), 200);
    assert_eq!(readyz().await.0, 200);
    tokio::time::sleep(Duration::from_millis(600)).await;
    assert_eq!(
        support::grpc_health(s.grpc_addr, "plpp.v1.Plpp").await,
        ServingStatus::Serving as i32
    );
    // Shutdown: not ready while in-flight work drains.
    s.shutdown();
    assert_eq!(
        s.engine.readiness(),
        plpp::service::engine::Readiness::Draining
    );
    s.wait().await.unwrap();
}

#[tokio::test]
async fn images_over_max_pixels_are_refused_from_their_header_both_ways() {
    use plpp::api::proto as pb;
    // The synthetic frame is 1241 x 376 = 466,616 pixels.
    let s = support::start_fake(Default::default(), |c| c.max_pixels = 400_000).await;
    let f = support::synthetic_frame();
    let r = reqwest::Client::new()
        .post(format!("http://{}/v1/estimate", s.http_addr))
        .multipart(support::form(&f, false, None))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400);
    let body: Value = r.json().await.unwrap();
    let msg = body["error"]["message"].as_str().unwrap_or_default();
    assert!(
        msg.contains("left") && msg.contains("1241x376") && msg.contains("--max-pixels"),
        "{body}"
    );
    let mut client = support::grpc_client(s.grpc_addr).await;
    let e = client
        .estimate(support::estimate_request(&f, false))
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(e.message().contains("--max-pixels"), "{e:?}");
    // A given depth map is bounded too.
    let data: Vec<u8> = (0..1241 * 376)
        .flat_map(|_| 10.0f32.to_le_bytes())
        .collect();
    let mut req = support::correct_request(&f, data);
    req.depth = req.depth.map(|d| pb::DepthMap {
        format: pb::DepthFormat::Float32 as i32,
        width: 1241,
        height: 376,
        ..d
    });
    let e = client.correct(req).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e:?}");
    assert!(
        e.message().contains("depth") && e.message().contains("--max-pixels"),
        "{e:?}"
    );
    s.shutdown();
    s.wait().await.unwrap();
}

#[tokio::test]
async fn a_response_over_the_message_limit_is_refused_naming_the_option_both_ways() {
    use plpp::api::proto as pb;
    let s = support::start_fake(Default::default(), |c| c.max_message_mb = 1).await;
    // A request well under 1 MiB (no scan); the float32 depth (0.47 MB)
    // and the cloud (12 bytes a point) come back over it.
    let f = support::synthetic_frame_sized(620, 188);
    let outputs = r#"{"outputs": {"depth_format": "float32", "points": true}}"#;
    let r = reqwest::Client::new()
        .post(format!("http://{}/v1/estimate", s.http_addr))
        .multipart(support::form(&f, false, Some(outputs)))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400);
    assert!(r.headers().contains_key("x-request-id"));
    let body: Value = r.json().await.unwrap();
    let msg = body["error"]["message"].as_str().unwrap_or_default();
    assert!(msg.contains("--max-message-mb"), "{body}");
    assert_eq!(body["error"]["field"], "options", "{body}");
    let mut client = support::grpc_client(s.grpc_addr).await;
    let mut req = support::estimate_request(&f, false);
    req.options = Some(pb::Options {
        outputs: Some(pb::OutputOptions {
            depth_format: pb::DepthFormat::Float32 as i32,
            points: true,
            ..Default::default()
        }),
        ..Default::default()
    });
    let e = client.estimate(req).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e:?}");
    assert!(e.message().contains("--max-message-mb"), "{e:?}");
    // Counted as what it was, not as OK.
    let text = support::metrics(s.http_addr).await;
    assert_eq!(
        support::metric(
            &text,
            r#"plpp_requests_total{method="Estimate",status="INVALID_ARGUMENT"}"#
        ),
        1.0,
        "{text}"
    );
    s.shutdown();
    s.wait().await.unwrap();
}

#[tokio::test]
async fn an_idle_open_estimate_stream_does_not_hold_shutdown() {
    let s = support::start_fake(Default::default(), |c| c.shutdown_grace_s = 20).await;
    let f = support::synthetic_frame();
    let mut client = support::grpc_client(s.grpc_addr).await;
    let (tx, rx) = tokio::sync::mpsc::channel(4);
    tx.send(support::estimate_request(&f, false)).await.unwrap();
    let mut out = client
        .estimate_stream(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
        .expect("stream")
        .into_inner();
    let first = out.message().await.expect("message").expect("a response");
    assert!(first.error.is_none() && first.depth.is_some());
    // The client keeps the stream open and sends nothing more.
    let t0 = std::time::Instant::now();
    s.shutdown();
    // The stream ends cleanly, with OK, at once.
    let end = tokio::time::timeout(Duration::from_secs(5), out.message()).await;
    assert!(end.expect("ended").expect("OK trailer").is_none());
    s.wait().await.unwrap();
    assert!(
        t0.elapsed() < Duration::from_secs(5),
        "shutdown waited {:?} for an idle stream",
        t0.elapsed()
    );
    drop(tx);
}

#[tokio::test]
async fn a_model_run_nobody_waits_for_stops_and_frees_the_model() {
    let fake = plpp::stereo::fake::FakeSettings {
        delay: Duration::from_secs(3),
        ..Default::default()
    };
    let s = support::start_fake(fake, |c| {
        c.max_batch_size = 1;
        c.no_warmup = true;
    })
    .await;
    let f = support::synthetic_frame();
    let http = reqwest::Client::new();
    for protocol in ["rest", "grpc"] {
        let t0 = std::time::Instant::now();
        // A: a 500 ms deadline, its 3 s model run under way when it passes.
        let a = {
            let (http, f, addr) = (http.clone(), f.clone(), (s.http_addr, s.grpc_addr));
            tokio::spawn(async move {
                if protocol == "rest" {
                    let r = http
                        .post(format!("http://{}/v1/estimate", addr.0))
                        .header("x-request-timeout-ms", "500")
                        .multipart(support::form(&f, false, None))
                        .send()
                        .await
                        .unwrap();
                    r.status().as_u16() == 504
                } else {
                    let mut client = support::grpc_client(addr.1).await;
                    let mut req = tonic::Request::new(support::estimate_request(&f, false));
                    req.set_timeout(Duration::from_millis(500));
                    let e = client.estimate(req).await.unwrap_err();
                    matches!(
                        e.code(),
                        tonic::Code::DeadlineExceeded | tonic::Code::Cancelled
                    )
                }
            })
        };
        tokio::time::sleep(Duration::from_millis(150)).await;
        // B: no deadline, queued behind A.
        let r = support::post_form(
            &http,
            &format!("http://{}/v1/estimate", s.http_addr),
            support::form(&f, false, None),
        )
        .await;
        assert_eq!(r.status(), 200, "{protocol}");
        assert!(
            a.await.unwrap(),
            "{protocol}: A was not refused at its deadline"
        );
        // B ran after A's stopped run (~0.5 s) plus its own 3 s, not after
        // A's whole 3 s.
        assert!(
            t0.elapsed() < Duration::from_millis(5000),
            "{protocol}: B waited {:?}",
            t0.elapsed()
        );
    }
    let text = support::metrics(s.http_addr).await;
    assert_eq!(
        support::metric(&text, r#"plpp_dropped_total{reason="abandoned_run"}"#),
        2.0,
        "{text}"
    );
    s.shutdown();
    s.wait().await.unwrap();
}

/// Refused before its body was read, a slow large upload still gets its
/// 429: the server reads and drops the rest of the body instead of closing
/// the connection under the client, whose kernel would then reset it.
#[tokio::test]
async fn an_early_refusal_reaches_a_client_still_uploading() {
    let s = support::start_fake(Default::default(), |c| c.gdc_queue_capacity = 1).await;
    let _held = s.engine.hold_gdc_place().unwrap();
    let addr = s.http_addr;
    let status = tokio::task::spawn_blocking(move || {
        support::slow_upload_status(addr, "/v1/correct", "", 16 << 20)
    })
    .await
    .unwrap();
    assert_eq!(status, Ok(429));
    s.shutdown();
    s.wait().await.unwrap();
}
