//! The real default model (PSMNet, KITTI 2015 weights) on one KITTI frame,
//! end to end through gRPC. Slow (one model run: ~6-15 s on 2 cores), so
//! it is the only test that runs it, and it checks everything that needs
//! it at once:
//! * Rust pre-/post-processing against the Python reference: the depth
//!   agrees with models/reference/000000.npy (made from this same model file
//!   by model/eval.py --save-dir, with the server's padding) within 1e-3
//!   relative;
//! * the model is still the official network: since the default model runs
//!   with maxdisp 128 instead of 192 (model/README.md, `--maxdisp`), its depth
//!   is no longer within 1e-3 of shared/reference/psmnet_depth/000000.npy
//!   (the maxdisp-192 network; measured on this frame: median relative
//!   difference 2.8e-4, p99 2.9e-2, 0.42% of pixels more than 10% apart, max
//!   1.46), so that comparison is bounded by its distribution instead: median
//!   <= 1e-3 and at most 1% of the pixels more than 10% apart;
//! * the depth agrees with the projected LiDAR within PSMNet's known error;
//! * with 4-beam LiDAR, GDC beats the stereo depth at 20-50 m.

mod support;

use plpp::api::proto as pb;

/// `|a - b| / b` over the pixels where `reference` has a depth, sorted.
fn relative_differences(depth: &[f32], reference: &[f32]) -> Vec<f64> {
    let mut e: Vec<f64> = depth
        .iter()
        .zip(reference)
        .filter(|(_, b)| **b > 0.0)
        .map(|(a, b)| ((a - b) / b).abs() as f64)
        .collect();
    e.sort_by(f64::total_cmp);
    e
}

#[tokio::test]
async fn psmnet_on_one_frame_matches_reference_and_lidar() {
    let test = "psmnet_on_one_frame_matches_reference_and_lidar";
    let (Some(k), Some(refdir)) = (support::kitti(test), support::reference(test)) else {
        return;
    };
    if !support::ort(test) {
        return;
    }
    let s = support::start_tiny(|c| {
        c.model = None; // the built-in default model
        c.no_warmup = true;
        c.stereo.intra_op_threads = 0;
        c.gdc_workers = 2;
    })
    .await;
    let f = support::kitti_frame(&k, "000000");
    let mut req = support::estimate_request(&f, true);
    req.ground_truth_points = f.velodyne.clone();
    req.options = Some(pb::Options {
        simulate_beams: 4,
        outputs: Some(pb::OutputOptions {
            depth_format: pb::DepthFormat::Float32 as i32,
            ..Default::default()
        }),
        ..Default::default()
    });
    let mut client = support::grpc_client(s.grpc_addr).await;
    let r = client.estimate(req).await.expect("estimate").into_inner();
    assert_eq!(r.model_name, "psmnet-kitti2015");
    eprintln!("timings: {:?}", r.timings);

    let d = r.depth.expect("depth");
    let depth: Vec<f32> = d
        .data
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let rel_diffs = |path: &std::path::Path| {
        let reference = plpp::depth::DepthMap::read(path).unwrap();
        assert_eq!(
            (reference.width, reference.height),
            (d.width as usize, d.height as usize)
        );
        relative_differences(&depth, &reference.data)
    };
    // same model file, Python pre-/post-processing
    let e = rel_diffs(&support::root().join("models/reference/000000.npy"));
    let worst = e.last().copied().unwrap_or(f64::INFINITY);
    eprintln!(
        "vs models/reference (this model, Python): max relative difference {worst:.3e} over {} pixels",
        e.len()
    );
    assert!(
        e.len() > 400_000 && worst <= 1e-3,
        "max relative difference {worst}"
    );
    // the official maxdisp-192 network (see the module comment)
    let e = rel_diffs(&refdir.join("psmnet_depth/000000.npy"));
    let median = e[e.len() / 2];
    let far = e.iter().filter(|x| **x > 0.1).count() as f64 / e.len() as f64;
    eprintln!(
        "vs shared/reference (maxdisp 192): median relative difference {median:.3e}, {:.3}% of {} pixels > 10%",
        100.0 * far,
        e.len()
    );
    assert!(
        e.len() > 400_000 && median <= 1e-3 && far <= 0.01,
        "median {median}, share > 10% {far}"
    );

    let st = r.stats.expect("stats");
    let lidar = st.stereo_vs_lidar.expect("stereo vs lidar");
    // PSMNet with these weights (shared/reference/README.md): median 0.06 m
    // at 0-10 m, 0.15 m at 10-20 m
    assert!(
        lidar.bins[0].median < 0.2 && lidar.bins[1].median < 0.4,
        "{:?}",
        &lidar.bins[..2]
    );
    let mae = |rs: &pb::RangeStats| {
        let bins: Vec<&pb::Bin> = rs
            .bins
            .iter()
            .filter(|b| b.lo >= 20.0 && b.hi <= 50.0)
            .collect();
        let n: u64 = bins.iter().map(|b| b.count).sum();
        bins.iter().map(|b| b.mae * b.count as f64).sum::<f64>() / n as f64
    };
    let (before, after) = (
        mae(&st.stereo_vs_ground_truth.unwrap()),
        mae(&st.corrected_vs_ground_truth.unwrap()),
    );
    eprintln!("20-50 m mean abs error: stereo {before:.3} m, corrected {after:.3} m");
    assert!(
        after < before * 0.99,
        "corrected {after} vs stereo {before}"
    );
    s.shutdown();
    s.wait().await.unwrap();
}

/// The default model on OpenVINO bf16 against the committed reference map
/// of this model file (made by ONNX Runtime fp32's twin, model/eval.py,
/// before the cost centring, which moves fp32 depth by under 1e-6).
/// Bounds from `examples/backend_gate.rs` on the 40 public frames: the
/// bf16 maps differ from ONNX Runtime fp32 by a median 5.3e-4 (6.9e-4
/// before centring) and a 99th percentile 2.1e-2 (relative); the test
/// allows about 2.5 times that for the spread between frames.
#[test]
fn psmnet_on_openvino_bf16_stays_near_the_reference_map() {
    let test = "psmnet_on_openvino_bf16_stays_near_the_reference_map";
    let Some(k) = support::kitti(test) else {
        return;
    };
    if !support::openvino(test) {
        return;
    }
    let flags = plpp::stereo::BackendFlags {
        backend: plpp::stereo::BackendChoice::Openvino,
        precision: Some(plpp::stereo::Precision::Bf16),
        ..Default::default()
    };
    let mut model = flags
        .load(&plpp::stereo::resolve_model_path(None))
        .expect("OpenVINO loads the default model");
    let d = k.join("odometry");
    let left = plpp::rgb::RgbImage::read(&d.join("image_2/000000.png")).unwrap();
    let right = plpp::rgb::RgbImage::read(&d.join("image_3/000000.png")).unwrap();
    let calib = plpp::kitti::read_object_calib(&d.join("calib/000000.txt")).unwrap();
    let depth = model
        .infer(&[plpp::stereo::StereoPair {
            left: &left,
            right: &right,
            fb: calib.fb() as f32,
        }])
        .unwrap()
        .remove(0);
    let reference =
        plpp::depth::DepthMap::read(&support::root().join("models/reference/000000.npy")).unwrap();
    let e = relative_differences(&depth.data, &reference.data);
    let (median, p99) = (e[e.len() / 2], e[e.len() * 99 / 100]);
    eprintln!("OpenVINO bf16 vs reference: median {median:.2e}, p99 {p99:.2e}");
    assert!(e.len() > 400_000, "{} pixels", e.len());
    assert!(median <= 2e-3 && p99 <= 5e-2, "median {median}, p99 {p99}");
}

/// `auto` runs the default model on OpenVINO bf16 where the CPU computes
/// bf16, and on OpenVINO f32 where a recorded measurement found it faster
/// than ONNX Runtime on this CPU class (AVX2), each as its OpenVINO
/// variant (the plain 3D-convolution graph), which records its passed
/// gates in its metadata; ONNX Runtime runs the file asked for.
#[test]
fn auto_chooses_the_fastest_gated_backend_for_the_default_model() {
    let test = "auto_chooses_the_fastest_gated_backend_for_the_default_model";
    if !support::openvino(test) {
        return;
    }
    let model = plpp::stereo::BackendFlags::default()
        .load(&plpp::stereo::resolve_model_path(None))
        .expect("the default model loads");
    let b = model.backend();
    let cpu = plpp::stereo::CpuClass::detect();
    let f32_faster = plpp::stereo::f32_record::timing(cpu, "psmnet_kitti2015.onnx")
        .is_some_and(|t| t.openvino_ratio() < 1.0);
    let expected = if cpu == plpp::stereo::CpuClass::Bf16 {
        ("openvino", "bf16")
    } else if f32_faster {
        ("openvino", "fp32")
    } else {
        ("ort", "fp32")
    };
    assert_eq!(
        (b.backend.as_str(), b.precision.as_str()),
        expected,
        "{b:?}"
    );
    if expected.0 == "openvino" {
        assert_eq!(b.model_file, "psmnet_kitti2015_conv3d.onnx", "{b:?}");
        assert!(b.backend_reason.contains("records a passed"), "{b:?}");
    }
    let ort = plpp::stereo::BackendFlags {
        backend: plpp::stereo::BackendChoice::Ort,
        ..Default::default()
    }
    .load(&plpp::stereo::resolve_model_path(None))
    .expect("the default model loads");
    assert_eq!(ort.backend().model_file, "psmnet_kitti2015.onnx");
    assert_eq!(ort.info(), model.info(), "one contract on both files");
}

#[test]
fn an_onnx_runtime_run_stops_when_asked() {
    let test = "an_onnx_runtime_run_stops_when_asked";
    if !support::ort(test) {
        return;
    }
    let flags = plpp::stereo::BackendFlags {
        backend: plpp::stereo::BackendChoice::Ort,
        ..Default::default()
    };
    let mut model = flags
        .load(&plpp::stereo::resolve_model_path(None))
        .expect("ONNX Runtime loads the default model");
    // The committed frame: a full-size run takes seconds here.
    let d = support::root().join("tests/data/kitti");
    let left = plpp::rgb::RgbImage::read(&d.join("image_2/050004.png")).unwrap();
    let right = plpp::rgb::RgbImage::read(&d.join("image_3/050004.png")).unwrap();
    let calib = plpp::kitti::read_object_calib(&d.join("calib/050004.txt")).unwrap();
    let pair = [plpp::stereo::StereoPair {
        left: &left,
        right: &right,
        fb: calib.fb() as f32,
    }];
    let t0 = std::time::Instant::now();
    let stop_at = t0 + std::time::Duration::from_millis(300);
    let e = model
        .infer_until(&pair, &|| std::time::Instant::now() >= stop_at)
        .unwrap_err();
    let took = t0.elapsed();
    eprintln!("stopped after {took:?}: {e}");
    assert!(matches!(e, plpp::error::Error::DeadlineExceeded(_)), "{e}");
    assert!(took < std::time::Duration::from_millis(2500), "{took:?}");
    // The backend stays usable: the next run completes.
    let depth = model.infer_until(&pair, &|| false).unwrap().remove(0);
    assert_eq!((depth.width, depth.height), (left.width, left.height));
}
