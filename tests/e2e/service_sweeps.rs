//! Other LiDAR sweeps over the wire: REST (JSON and multipart) and gRPC
//! carry them to the correction, EstimateStream turns poses into sweeps,
//! and every bad sweep is refused naming it, the server serving on.

use base64::Engine;
use plpp::api::proto as pb;
use plpp::lidar::BeamFilter;

use crate::support;

const IDENTITY: [f64; 16] = [
    1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
];

/// The synthetic frame with its scan cut to 4 beams as the frame's own
/// LiDAR; the full scan serves as another sweep (a static scene seen
/// again from the same pose).
fn frame() -> (support::Frame, Vec<u8>) {
    let mut f = support::synthetic_frame();
    let full = f.velodyne.clone();
    let scan = plpp::kitti::decode_scan("scan", &full).unwrap();
    f.velodyne = plpp::kitti::encode_scan(&BeamFilter::four_beam().apply(&scan).points);
    (f, full)
}

fn diagnostics(json: &str) -> serde_json::Value {
    serde_json::from_str(json).unwrap()
}

fn sweep(points: &[u8], transform: &[f64], time_lag: f64) -> pb::Sweep {
    pb::Sweep {
        points: points.to_vec(),
        transform: transform.to_vec(),
        time_lag,
    }
}

#[tokio::test]
async fn grpc_sweeps_add_landmarks_and_bad_ones_are_named() {
    let s = support::start_fake(Default::default(), |_| {}).await;
    let (f, full) = frame();
    let mut client = support::grpc_client(s.grpc_addr).await;
    let single = client
        .estimate(support::estimate_request(&f, true))
        .await
        .unwrap()
        .into_inner();
    let mut req = support::estimate_request(&f, true);
    req.sweeps = vec![sweep(&full, &IDENTITY, 0.1)];
    let multi = client.estimate(req).await.unwrap().into_inner();
    let d = diagnostics(&multi.gdc_diagnostics_json);
    assert!(d["sweep_landmarks"].as_u64().unwrap() > 1000, "{d}");
    assert!(diagnostics(&single.gdc_diagnostics_json)
        .get("sweep_landmarks")
        .is_none());
    assert_ne!(multi.corrected_depth, single.corrected_depth);

    let mut mirror = IDENTITY;
    mirror[10] = -1.0;
    let mut scaled = IDENTITY;
    scaled[0] = 1.1;
    let mut nan = IDENTITY;
    nan[3] = f64::NAN;
    let cases = [
        (
            vec![sweep(&full, &IDENTITY, 0.1), sweep(&full, &mirror, 0.2)],
            "sweeps[1].transform",
        ),
        (vec![sweep(&full, &scaled, 0.1)], "sweeps[0].transform"),
        (vec![sweep(&full, &nan, 0.1)], "sweeps[0].transform"),
        (
            vec![sweep(&full, &IDENTITY[..12], 0.1)],
            "sweeps[0].transform",
        ),
        (
            vec![sweep(&full, &IDENTITY, f64::NAN)],
            "sweeps[0].time_lag",
        ),
        (vec![sweep(&[], &IDENTITY, 0.1)], "sweeps[0].points"),
        (vec![sweep(&full[..30], &IDENTITY, 0.1)], "sweeps[0].points"),
        (vec![sweep(&full, &IDENTITY, 0.1); 33], "sweeps"),
    ];
    for (sweeps, field) in cases {
        let mut req = support::estimate_request(&f, true);
        req.sweeps = sweeps;
        let e = client.estimate(req).await.unwrap_err();
        assert_eq!(e.code(), tonic::Code::InvalidArgument, "{field}: {e:?}");
        assert!(
            e.message().starts_with(&format!("invalid {field}:")),
            "{field}: {}",
            e.message()
        );
    }
    // Sweeps without the frame's own LiDAR.
    let mut req = support::estimate_request(&f, false);
    req.sweeps = vec![sweep(&full, &IDENTITY, 0.1)];
    let e = client.estimate(req).await.unwrap_err();
    assert!(
        e.message().starts_with("invalid sweeps:"),
        "{}",
        e.message()
    );
    // Still serving.
    client
        .estimate(support::estimate_request(&f, true))
        .await
        .unwrap();
}

#[tokio::test]
async fn rest_json_and_multipart_carry_sweeps() {
    let s = support::start_fake(Default::default(), |_| {}).await;
    let (f, full) = frame();
    let http = reqwest::Client::new();
    let b64 = |b: &[u8]| base64::engine::general_purpose::STANDARD.encode(b);
    let url = format!("http://{}/v1/estimate", s.http_addr);
    let body = |sweeps: serde_json::Value| {
        serde_json::json!({
            "left": b64(&f.left),
            "right": b64(&f.right),
            "calib": f.calib,
            "lidar": b64(&f.velodyne),
            "sweeps": sweeps,
        })
    };
    let good = serde_json::json!([{"points": b64(&full), "transform": IDENTITY, "time_lag": 0.1}]);
    let r = http.post(&url).json(&body(good)).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let j: serde_json::Value = r.json().await.unwrap();
    assert!(
        j["gdc_diagnostics"]["sweep_landmarks"].as_u64().unwrap() > 1000,
        "{}",
        j["gdc_diagnostics"]
    );
    let bad = serde_json::json!([{"points": b64(&full), "transform": [2.0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1], "time_lag": 0.1}]);
    let r = http.post(&url).json(&body(bad)).send().await.unwrap();
    assert_eq!(r.status(), 400);
    let j: serde_json::Value = r.json().await.unwrap();
    assert_eq!(j["error"]["field"], "sweeps[0].transform", "{j}");

    // Multipart: one sweep_points part per sweep, their poses in order.
    let poses = r#"[{"transform": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1], "time_lag": -0.1}]"#;
    let part = || reqwest::multipart::Part::bytes(full.clone()).file_name("s.bin");
    let form = support::form(&f, true, None)
        .part("sweep_points", part())
        .text("sweep_poses", poses);
    let r = http.post(&url).multipart(form).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let j: serde_json::Value = r.json().await.unwrap();
    assert!(j["gdc_diagnostics"]["sweep_landmarks"].as_u64().unwrap() > 1000);
    for (form, field) in [
        (
            support::form(&f, true, None).part("sweep_points", part()),
            "sweep_poses",
        ),
        (
            support::form(&f, true, None)
                .part("sweep_points", part())
                .part("sweep_points", part())
                .text("sweep_poses", poses),
            "sweep_poses",
        ),
    ] {
        let r = http.post(&url).multipart(form).send().await.unwrap();
        assert_eq!(r.status(), 400);
        let j: serde_json::Value = r.json().await.unwrap();
        assert_eq!(j["error"]["field"], field, "{j}");
    }
}

#[tokio::test]
async fn a_stream_with_poses_uses_its_earlier_scans() {
    let s = support::start_fake(Default::default(), |_| {}).await;
    let (mut f, full) = frame();
    // Each frame's own LiDAR is the full scan cut to another beam band,
    // so that the earlier frames' scans add points the current one lacks.
    let scan = plpp::kitti::decode_scan("scan", &full).unwrap();
    let bands = [(-2.4, -2.0), (-1.6, -1.2), (-0.8, -0.4)];
    let mut reqs = Vec::new();
    for (i, band) in bands.iter().enumerate() {
        f.velodyne =
            plpp::kitti::encode_scan(&BeamFilter::new(vec![*band]).unwrap().apply(&scan).points);
        let mut r = support::estimate_request(&f, true);
        r.request_id = format!("r{i}");
        // The fake backend's depth is not the scene's: without the gates
        // every earlier point where the frame has none is a landmark, so
        // the counts say which scans the stream attached.
        r.options = Some(pb::Options {
            gdc_json: r#"{"sweeps":{"gate":100,"consistency":null,"visibility":null}}"#.into(),
            ..Default::default()
        });
        r.pose = Some(pb::Pose {
            lidar_to_world: IDENTITY.to_vec(),
            time: 0.1 * i as f64,
        });
        if i == 1 {
            // A bad pose: answered in band; the stream goes on.
            let mut bad = r.clone();
            bad.request_id = "bad".into();
            bad.pose.as_mut().unwrap().lidar_to_world[0] = 3.0;
            reqs.push(bad);
        }
        reqs.push(r);
    }
    let mut client = support::grpc_client(s.grpc_addr).await;
    let mut out = client
        .estimate_stream(tokio_stream::iter(reqs))
        .await
        .unwrap()
        .into_inner();
    let mut added = Vec::new();
    while let Some(r) = out.message().await.unwrap() {
        if r.request_id == "bad" {
            assert_eq!(r.error.unwrap().field, "pose.lidar_to_world");
            continue;
        }
        assert!(r.error.is_none(), "{:?}", r.error);
        let d = diagnostics(&r.gdc_diagnostics_json);
        added.push(d["sweep_landmarks"].as_u64().unwrap_or(0));
    }
    assert_eq!(added.len(), 3);
    assert_eq!(added[0], 0, "the first frame has no history");
    // Frame 1 gets frame 0's ring, frame 2 both earlier rings.
    assert!(added[1] > 100 && added[2] > added[1], "{added:?}");
}
