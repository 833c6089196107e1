//! gRPC end to end against an in-process server on loopback, on the fake
//! stereo backend and synthetic frames (hermetic; one accuracy test uses
//! the KITTI data): Estimate, EstimateStream, Correct, GetModelInfo,
//! health, bad input.

use crate::support;

use plpp::api::proto as pb;
use plpp::kitti::parse_object_calib;

#[tokio::test]
async fn estimate_returns_depth_and_a_lidar_frame_cloud_at_the_right_pixels() {
    let s = support::start_fake(Default::default(), |_| {}).await;
    let f = support::synthetic_frame();
    let mut req = support::estimate_request(&f, true);
    req.request_id = "frame-000000".into();
    req.options = Some(pb::Options {
        simulate_beams: 4,
        outputs: Some(pb::OutputOptions {
            points: true,
            depth_format: pb::DepthFormat::Float32 as i32,
            ..Default::default()
        }),
        ..Default::default()
    });
    let mut client = support::grpc_client(s.grpc_addr).await;
    let r = client.estimate(req).await.expect("estimate").into_inner();
    assert_eq!(r.request_id, "frame-000000");
    assert_eq!(r.model_name, "fake-disparity");
    let d = r.depth.expect("depth");
    assert_eq!((d.width, d.height), (1241, 376));
    assert_eq!(d.data.len(), 1241 * 376 * 4);
    let depth: Vec<f32> = d
        .data
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    // Every pixel is the fake backend's closed-form depth for this fb.
    let fb = parse_object_calib("calib", &f.calib).unwrap().fb() as f32;
    for (i, &z) in depth.iter().enumerate() {
        let want = plpp::stereo::fake::depth_at(i % 1241, i / 1241, 1241, 376, fb, 1.0, 80.0);
        assert_eq!(z, want, "pixel {i}");
    }
    let t = r.timings.expect("timings");
    assert!(
        t.model_ms > 0.0 && t.total_ms >= t.model_ms && t.batch_size == 1,
        "{t:?}"
    );
    let stats = r
        .stats
        .expect("stats")
        .stereo_vs_lidar
        .expect("stereo vs lidar");
    assert!(
        stats.all.unwrap().count > 500,
        "4-beam LiDAR pixels in the image"
    );

    // The cloud is in the LiDAR frame and built from the returned map: the
    // corrected map when GDC ran, else the stereo one. Its points, projected
    // back with the calibration, land on the pixels they came from (row-major
    // order of the pixels with a depth within 80 m) at that pixel's depth.
    let used: Vec<f32> = match &r.corrected_depth {
        Some(c) => c
            .data
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect(),
        None => depth.clone(),
    };
    let cloud = r.points.expect("points");
    assert_eq!(cloud.frame, pb::CloudFrame::Lidar as i32);
    let calib = parse_object_calib("calib", &f.calib).unwrap();
    let pixels: Vec<usize> = (0..used.len())
        .filter(|&i| used[i] > 0.0 && used[i] <= 80.0)
        .collect();
    assert_eq!(cloud.count as usize, pixels.len());
    let xyz: Vec<f32> = cloud
        .xyz
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    for k in (0..pixels.len()).step_by(997) {
        let p = [
            xyz[3 * k] as f64,
            xyz[3 * k + 1] as f64,
            xyz[3 * k + 2] as f64,
        ];
        let rect = calib.velo_to_rect(p);
        let (u, v) = calib.rect_to_image(rect).expect("in front");
        let (pu, pv) = ((pixels[k] % 1241) as f64, (pixels[k] / 1241) as f64);
        assert!(
            (u - pu).abs() < 0.01 && (v - pv).abs() < 0.01,
            "point {k}: ({u},{v}) vs ({pu},{pv})"
        );
        assert!((rect[2] - used[pixels[k]] as f64).abs() < 1e-3 * rect[2]);
    }
    s.shutdown();
    s.wait().await.unwrap();
}

#[tokio::test]
async fn correct_with_4_beams_beats_stereo_at_20_to_50_m() {
    // The synthetic scene seen by a stereo rig with a 0.4 px disparity bias
    // (a calibration-drift-like error that grows with depth squared).
    let scene = plpp::synthetic::render_frame(1241, 376).unwrap();
    let calib = parse_object_calib("calib", &scene.calib).unwrap();
    let stereo = plpp::synthetic::disparity_biased(&scene.truth, calib.fb(), 0.4);
    let s = support::start_fake(Default::default(), |_| {}).await;
    let scan = scene.scan_bytes();
    let req = pb::CorrectRequest {
        request_id: "c1".into(),
        depth: Some(pb::DepthMap {
            data: stereo.to_npy(),
            ..Default::default()
        }),
        calib: Some(pb::Calibration {
            kind: Some(pb::calibration::Kind::KittiText(scene.calib.clone())),
        }),
        lidar: Some(pb::Lidar {
            kind: Some(pb::lidar::Kind::Points(scan.clone())),
        }),
        ground_truth_points: scan,
        options: Some(pb::Options {
            simulate_beams: 4,
            ..Default::default()
        }),
        ..Default::default()
    };
    let mut client = support::grpc_client(s.grpc_addr).await;
    let r = client.correct(req).await.expect("correct").into_inner();
    assert!(r.corrected_depth.is_some(), "warnings: {:?}", r.warnings);
    let st = r.stats.unwrap();
    let (before, after) = (
        st.stereo_vs_ground_truth.unwrap(),
        st.corrected_vs_ground_truth.unwrap(),
    );
    // mean absolute error over the 20-50 m bins, on the same pixels (ground
    // truth pixels that were not landmarks)
    let mae = |rs: &pb::RangeStats| {
        let bins: Vec<&pb::Bin> = rs
            .bins
            .iter()
            .filter(|b| b.lo >= 20.0 && b.hi <= 50.0)
            .collect();
        let n: u64 = bins.iter().map(|b| b.count).sum();
        (
            n,
            bins.iter().map(|b| b.mae * b.count as f64).sum::<f64>() / n as f64,
        )
    };
    let ((nb, b), (na, a)) = (mae(&before), mae(&after));
    assert_eq!(nb, na);
    assert!(nb > 1000, "{nb} pixels at 20-50 m");
    assert!(
        a < b * 0.5,
        "corrected {a:.3} m vs stereo {b:.3} m at 20-50 m"
    );
    let diag: serde_json::Value = serde_json::from_str(&r.gdc_diagnostics_json).unwrap();
    assert!(diag["landmarks_used"].as_u64().unwrap() > 100, "{diag}");
    s.shutdown();
    s.wait().await.unwrap();
}

#[tokio::test]
async fn stream_answers_in_order_with_ids_and_in_band_errors() {
    let s = support::start_fake(Default::default(), |c| c.max_queue_delay_ms = 50).await;
    let f = support::synthetic_frame();
    let mut reqs = Vec::new();
    for i in 0..4 {
        let mut r = support::estimate_request(&f, false);
        r.request_id = format!("r{i}");
        if i == 2 {
            r.left = Some(pb::Image {
                kind: Some(pb::image::Kind::Encoded(b"garbage".to_vec())),
            });
        }
        reqs.push(r);
    }
    let mut client = support::grpc_client(s.grpc_addr).await;
    let mut out = client
        .estimate_stream(tokio_stream::iter(reqs))
        .await
        .expect("stream")
        .into_inner();
    let mut ids = Vec::new();
    let mut batches = Vec::new();
    while let Some(r) = out.message().await.expect("message") {
        ids.push(r.request_id.clone());
        if r.request_id == "r2" {
            let e = r.error.expect("error in band");
            assert_eq!(e.code, "INVALID_ARGUMENT");
            assert_eq!(e.field, "left");
        } else {
            assert!(r.error.is_none() && r.depth.is_some());
            batches.push(r.timings.unwrap().batch_size);
        }
    }
    assert_eq!(ids, ["r0", "r1", "r2", "r3"]);
    // the stream window lets requests of one stream share a batch
    assert!(batches.iter().any(|&b| b > 1), "batch sizes {batches:?}");
    s.shutdown();
    s.wait().await.unwrap();
}

#[tokio::test]
async fn model_info_and_health() {
    let s = support::start_fake(Default::default(), |c| c.max_batch_size = 3).await;
    let mut client = support::grpc_client(s.grpc_addr).await;
    // the x-request-id metadata names a request that has no request_id
    let f = support::synthetic_frame();
    let mut req = tonic::Request::new(support::estimate_request(&f, false));
    req.metadata_mut()
        .insert("x-request-id", "from-metadata".parse().unwrap());
    let r = client.estimate(req).await.unwrap().into_inner();
    assert_eq!(r.request_id, "from-metadata");
    // ... and wins over the body's own id (the documented precedence)
    let mut body = support::estimate_request(&f, false);
    body.request_id = "from-body".into();
    let mut req = tonic::Request::new(body.clone());
    req.metadata_mut()
        .insert("x-request-id", "from-metadata".parse().unwrap());
    let r = client.estimate(req).await.unwrap().into_inner();
    assert_eq!(r.request_id, "from-metadata");
    let r = client.estimate(body.clone()).await.unwrap().into_inner();
    assert_eq!(r.request_id, "from-body");
    // a newline in an id comes back (and is logged) escaped
    body.request_id = "two\nlines".into();
    let r = client.estimate(body).await.unwrap().into_inner();
    assert_eq!(r.request_id, "two\\nlines");
    let i = client
        .get_model_info(pb::GetModelInfoRequest {})
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        (i.name.as_str(), i.kind.as_str()),
        ("fake-disparity", "psmnet")
    );
    assert_eq!(
        (i.backend.as_str(), i.device.as_str(), i.precision.as_str()),
        ("fake", "cpu", "fp32")
    );
    assert_eq!(
        (i.input_width, i.input_height, i.max_batch_size),
        (512, 256, 3)
    );
    assert_eq!(i.max_message_bytes, 64 << 20);
    let mut health = tonic_health::pb::health_client::HealthClient::new(
        support::grpc_channel(s.grpc_addr).await,
    );
    let mut status = 0;
    for _ in 0..100 {
        status = health
            .check(tonic_health::pb::HealthCheckRequest {
                service: "plpp.v1.Plpp".into(),
            })
            .await
            .unwrap()
            .into_inner()
            .status;
        if status == tonic_health::pb::health_check_response::ServingStatus::Serving as i32 {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
    assert_eq!(
        status,
        tonic_health::pb::health_check_response::ServingStatus::Serving as i32
    );
    s.shutdown();
    s.wait().await.unwrap();
}

#[tokio::test]
async fn bad_input_gets_invalid_argument_naming_the_field() {
    let s = support::start_fake(Default::default(), |_| {}).await;
    let f = support::synthetic_frame();
    let f2 = support::synthetic_frame_sized(1226, 370); // 1226x370
    let mut client = support::grpc_client(s.grpc_addr).await;
    let enc = |b: Vec<u8>| {
        Some(pb::Image {
            kind: Some(pb::image::Kind::Encoded(b)),
        })
    };
    let mut truncated = f.left.clone();
    truncated.truncate(f.left.len() / 3);
    type Edit<'a> = Box<dyn Fn(&mut pb::EstimateRequest) + 'a>;
    let cases: Vec<(&str, Edit)> = vec![
        ("left", Box::new(|r| r.left = enc(b"not an image".to_vec()))),
        ("left", Box::new(move |r| r.left = enc(truncated.clone()))),
        ("right", Box::new(move |r| r.right = enc(f2.right.clone()))),
        (
            "calib",
            Box::new(|r| {
                r.calib = Some(pb::Calibration {
                    kind: Some(pb::calibration::Kind::KittiText("P2: 1 2 3".into())),
                })
            }),
        ),
        (
            "lidar",
            Box::new(|r| {
                r.lidar = Some(pb::Lidar {
                    kind: Some(pb::lidar::Kind::Points(vec![0; 17])),
                })
            }),
        ),
        (
            "options.simulate_beams",
            Box::new(|r| {
                r.options = Some(pb::Options {
                    simulate_beams: 3,
                    ..Default::default()
                })
            }),
        ),
        (
            "options.holdout_fraction",
            Box::new(|r| {
                r.options = Some(pb::Options {
                    holdout_fraction: 2.0,
                    ..Default::default()
                })
            }),
        ),
        (
            "options.gdc_json",
            Box::new(|r| {
                r.options = Some(pb::Options {
                    gdc_json: "{not json".into(),
                    ..Default::default()
                })
            }),
        ),
        (
            // a bad setting is named as the gRPC caller wrote it
            "options.gdc_json.k",
            Box::new(|r| {
                r.options = Some(pb::Options {
                    gdc_json: r#"{"k": 0}"#.into(),
                    ..Default::default()
                })
            }),
        ),
        (
            "options.outputs.cloud_filter.max_disparity_std",
            Box::new(|r| {
                r.options = Some(pb::Options {
                    outputs: Some(pb::OutputOptions {
                        points: true,
                        cloud_filter: Some(pb::CloudFilter {
                            tails: true,
                            max_disparity_std: Some(0.0),
                            ..Default::default()
                        }),
                        ..Default::default()
                    }),
                    ..Default::default()
                })
            }),
        ),
        (
            // thread counts are the server's, not a request option
            "options.gdc_json",
            Box::new(|r| {
                r.options = Some(pb::Options {
                    gdc_json: r#"{"threads": 64}"#.into(),
                    ..Default::default()
                })
            }),
        ),
    ];
    for (field, edit) in cases {
        let mut req = support::estimate_request(&f, true);
        edit(&mut req);
        let e = client.estimate(req).await.expect_err(field);
        assert_eq!(e.code(), tonic::Code::InvalidArgument, "{field}: {e:?}");
        assert!(e.message().contains(field), "{field}: {}", e.message());
    }
    let mut req = support::estimate_request(&f, false);
    req.calib = None;
    let e = client.estimate(req).await.unwrap_err();
    assert!(
        e.code() == tonic::Code::InvalidArgument && e.message().contains("calib"),
        "{e:?}"
    );
    s.shutdown();
    s.wait().await.unwrap();
}
