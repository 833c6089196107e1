//! REST end to end (reqwest, multipart exactly as `curl -F` sends it, and
//! JSON) against an in-process server on loopback, on the fake backend and
//! synthetic frames.

use crate::support;

use base64::Engine;
use serde_json::Value;

#[tokio::test]
async fn multipart_estimate_returns_statistics_timings_and_payloads() {
    let s = support::start_fake(Default::default(), |_| {}).await;
    let f = support::synthetic_frame();
    let http = reqwest::Client::new();
    let url = format!("http://{}/v1/estimate", s.http_addr);
    let r = http
        .post(&url)
        .header("x-request-id", "curl-1")
        .multipart(support::form(
            &f,
            true,
            Some(r#"{"simulate_beams": 4, "gdc": false}"#),
        ))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["x-request-id"], "curl-1");
    let j: Value = r.json().await.unwrap();
    assert_eq!(j["request_id"], "curl-1");
    assert_eq!(j["model_name"], "fake-disparity");
    let bins = j["stats"]["stereo_vs_lidar"]["bins"].as_array().unwrap();
    assert_eq!(bins.len(), 8);
    assert!(
        j["stats"]["stereo_vs_lidar"]["all"]["count"]
            .as_u64()
            .unwrap()
            > 500
    );
    assert!(j["timings"]["model_ms"].as_f64().unwrap() > 0.0);
    assert!(j.get("corrected_depth").is_none(), "gdc off");
    // the depth is a base64 16-bit PNG of the image's size
    let png = base64::engine::general_purpose::STANDARD
        .decode(j["depth"]["data"].as_str().unwrap())
        .unwrap();
    let d = plpp::depth::DepthMap::from_png16("depth", &png).unwrap();
    assert_eq!((d.width, d.height), (1241, 376));

    // one binary artefact instead of JSON
    for (output, check) in [
        (
            "depth_png",
            Box::new(|b: &[u8]| b.starts_with(b"\x89PNG")) as Box<dyn Fn(&[u8]) -> bool>,
        ),
        (
            "points_bin",
            Box::new(|b: &[u8]| b.len() % 16 == 0 && !b.is_empty()),
        ),
        ("points_ply", Box::new(|b: &[u8]| b.starts_with(b"ply\n"))),
    ] {
        let r = http
            .post(format!("{url}?output={output}"))
            .multipart(support::form(&f, false, None))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200, "{output}");
        let b = r.bytes().await.unwrap();
        assert!(check(&b), "{output}: {} bytes", b.len());
    }
    s.shutdown();
    s.wait().await.unwrap();
}

#[tokio::test]
async fn json_estimate_with_base64_and_a_point_cloud_cap() {
    let s = support::start_fake(Default::default(), |_| {}).await;
    let f = support::synthetic_frame();
    let b64 = |b: &[u8]| base64::engine::general_purpose::STANDARD.encode(b);
    let body = serde_json::json!({
        "request_id": "json\n1",
        "left": b64(&f.left), "right": b64(&f.right), "calib": f.calib,
        "options": {"outputs": {"points": true, "max_points": 1000, "cloud_colour": true, "depth": false}}
    });
    let r = reqwest::Client::new()
        .post(format!("http://{}/v1/estimate", s.http_addr))
        .json(&body)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let j: Value = r.json().await.unwrap();
    // a newline in an id comes back (and is logged) escaped
    assert_eq!(j["request_id"], "json\\n1");
    assert_eq!(j["points"]["count"], 1000);
    assert_eq!(j["points"]["frame"], "lidar");
    let rgb = base64::engine::general_purpose::STANDARD
        .decode(j["points"]["rgb"].as_str().unwrap())
        .unwrap();
    assert_eq!(rgb.len(), 3000);
    assert!(j.get("depth").is_none());
    // The cloud filter: off by default; a height cap keeps exactly the
    // points at or below it.
    let (http, url) = (
        reqwest::Client::new(),
        format!("http://{}/v1/estimate", s.http_addr),
    );
    let all = filtered_points(&http, &url, &f, serde_json::json!({})).await;
    let capped = filtered_points(&http, &url, &f, serde_json::json!({"max_height": 0.0})).await;
    let low = all.iter().filter(|p| p[2] <= 0.0).count();
    assert!(low > 0 && low < all.len(), "{low} of {}", all.len());
    assert_eq!(capped.len(), low);
    assert!(capped.iter().all(|p| p[2] <= 0.0));
    s.shutdown();
    s.wait().await.unwrap();
}

/// The cloud of a JSON estimate with `cloud_filter`, as points.
async fn filtered_points(
    http: &reqwest::Client,
    url: &str,
    f: &support::Frame,
    filter: Value,
) -> Vec<[f32; 3]> {
    let b64 = |b: &[u8]| base64::engine::general_purpose::STANDARD.encode(b);
    let body = serde_json::json!({
        "left": b64(&f.left), "right": b64(&f.right), "calib": f.calib,
        "options": {"outputs": {"points": true, "depth": false, "cloud_filter": filter}}
    });
    let r = http.post(url).json(&body).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let j: Value = r.json().await.unwrap();
    let xyz = base64::engine::general_purpose::STANDARD
        .decode(j["points"]["xyz"].as_str().unwrap())
        .unwrap();
    xyz.chunks_exact(12)
        .map(|c| {
            let v = |k: usize| f32::from_le_bytes(c[4 * k..4 * k + 4].try_into().unwrap());
            [v(0), v(1), v(2)]
        })
        .collect()
}

#[tokio::test]
async fn bad_input_gets_400_with_the_field_named() {
    let s = support::start_fake(Default::default(), |_| {}).await;
    let f = support::synthetic_frame();
    let other = support::synthetic_frame_sized(1226, 370);
    let http = reqwest::Client::new();
    let url = format!("http://{}/v1/estimate", s.http_addr);
    let corrupt = support::Frame {
        left: b"GIF89a not really".to_vec(),
        ..support::synthetic_frame()
    };
    let mismatch = support::Frame {
        right: other.right.clone(),
        ..support::synthetic_frame()
    };
    let bad_calib = support::Frame {
        calib: "P2: 1 0 0".into(),
        ..support::synthetic_frame()
    };
    let bad_lidar = support::Frame {
        velodyne: vec![1; 30],
        ..support::synthetic_frame()
    };
    let cases = [
        (support::form(&corrupt, false, None), "left"),
        (support::form(&mismatch, false, None), "right"),
        (support::form(&bad_calib, false, None), "calib"),
        (support::form(&bad_lidar, true, None), "lidar"),
        (
            support::form(&f, true, Some(r#"{"simulate_beams": 5}"#)),
            "options.simulate_beams",
        ),
        (
            support::form(&f, false, Some(r#"{"outputs": {"max_depth": 0}}"#)),
            "options.outputs.max_depth",
        ),
        (
            support::form(
                &f,
                false,
                Some(r#"{"outputs": {"cloud_filter": {"tail_disparity_jump": -1}}}"#),
            ),
            "options.outputs.cloud_filter.tail_disparity_jump",
        ),
        (
            support::form(&f, false, Some(r#"{"simulate_beem": 4}"#)),
            "options",
        ),
    ];
    for (form, field) in cases {
        let r = http.post(&url).multipart(form).send().await.unwrap();
        assert_eq!(r.status(), 400, "{field}");
        let j: Value = r.json().await.unwrap();
        assert_eq!(j["error"]["code"], "INVALID_ARGUMENT", "{j}");
        // calibration errors name the key too: "calib: P0"
        assert!(
            j["error"]["field"].as_str().unwrap().starts_with(field),
            "{j}"
        );
        assert!(
            j["error"]["message"].as_str().unwrap().contains(field),
            "{j}"
        );
    }
    // A structured calibration missing a field is named as such, over a
    // multipart part and in a JSON body, not parsed as KITTI text.
    let structured = r#"{"fu": 707.0, "fv": 707.0, "cu": 600.0, "cv": 180.0, "velo_to_rect": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]}"#;
    let partial = support::Frame {
        calib: structured.into(),
        ..support::synthetic_frame()
    };
    let r = http
        .post(&url)
        .multipart(support::form(&partial, false, None))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400);
    let j: Value = r.json().await.unwrap();
    let msg = j["error"]["message"].as_str().unwrap_or_default();
    assert!(
        msg.contains("structured calibration") && msg.contains("baseline"),
        "{j}"
    );
    let b64 = |b: &[u8]| base64::engine::general_purpose::STANDARD.encode(b);
    let body = serde_json::json!({
        "left": b64(&f.left), "right": b64(&f.right),
        "calib": serde_json::from_str::<Value>(structured).unwrap(),
    });
    let r = http.post(&url).json(&body).send().await.unwrap();
    assert_eq!(r.status(), 400);
    let j: Value = r.json().await.unwrap();
    let msg = j["error"]["message"].as_str().unwrap_or_default();
    assert!(
        msg.contains("structured calibration") && msg.contains("baseline"),
        "{j}"
    );
    let r = http
        .post(format!("{url}?output=points_xyz"))
        .multipart(support::form(&f, false, None))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400);
    let j: Value = r.json().await.unwrap();
    assert_eq!(j["error"]["field"], "output");
    s.shutdown();
    s.wait().await.unwrap();
}

#[tokio::test]
async fn health_ready_metrics_and_openapi() {
    let s = support::start_fake(Default::default(), |_| {}).await;
    let base = format!("http://{}", s.http_addr);
    assert_eq!(
        reqwest::get(format!("{base}/healthz"))
            .await
            .unwrap()
            .status(),
        200
    );
    assert_eq!(
        reqwest::get(format!("{base}/readyz"))
            .await
            .unwrap()
            .status(),
        200
    );
    let m = reqwest::get(format!("{base}/metrics"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(m.contains("plpp_queue_depth"), "{m}");
    let doc: Value = reqwest::get(format!("{base}/openapi.json"))
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!(doc["openapi"].as_str().unwrap().starts_with('3'));
    for p in [
        "/v1/estimate",
        "/v1/correct",
        "/healthz",
        "/readyz",
        "/metrics",
    ] {
        assert!(
            doc["paths"].get(p).is_some(),
            "{p} missing in {}",
            doc["paths"]
        );
    }
    assert!(doc["components"]["schemas"].get("Options").is_some());
    // Both bodies, JSON and multipart, and every status a call can get.
    for p in ["/v1/estimate", "/v1/correct"] {
        let post = &doc["paths"][p]["post"];
        let content = &post["requestBody"]["content"];
        assert!(
            content.get("application/json").is_some()
                && content.get("multipart/form-data").is_some(),
            "{p}: {content}"
        );
        for code in ["200", "400", "401", "408", "429", "500", "503", "504"] {
            assert!(post["responses"].get(code).is_some(), "{p}: no {code}");
        }
    }
    assert_eq!(
        doc["components"]["securitySchemes"]["bearer"]["scheme"],
        "bearer"
    );
    let model: Value = reqwest::get(format!("{base}/v1/model"))
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(model["name"], "fake-disparity");
    // no route and a wrong method answer the JSON error envelope too
    let r = reqwest::get(format!("{base}/v1/nope")).await.unwrap();
    assert_eq!(r.status(), 404);
    let j: Value = r.json().await.unwrap();
    assert_eq!(j["error"]["code"], "NOT_FOUND", "{j}");
    let r = reqwest::get(format!("{base}/v1/estimate")).await.unwrap();
    assert_eq!(r.status(), 405);
    let j: Value = r.json().await.unwrap();
    assert_eq!(j["error"]["code"], "METHOD_NOT_ALLOWED", "{j}");
    assert_eq!(model["backend"], "fake");
    s.shutdown();
    s.wait().await.unwrap();
}
