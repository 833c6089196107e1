//! The real default model (PSMNet, KITTI 2015 weights) on one KITTI frame,
//! end to end through gRPC. Slow (one model run: ~15-45 s on 2 cores), so
//! it is the only test that runs it, and it checks everything that needs
//! it at once:
//! * Rust pre-/post-processing against the Python reference: the depth
//!   agrees with shared/reference/psmnet_depth/000000.npy (made by this same
//!   network with model/check_reference.py's padding) within 1e-3 relative;
//! * the depth agrees with the projected LiDAR within PSMNet's known error;
//! * with 4-beam LiDAR, GDC beats the stereo depth at 20-50 m.

mod common;

use plpp::api::proto as pb;

#[tokio::test]
async fn psmnet_on_one_frame_matches_reference_and_lidar() {
    let test = "psmnet_on_one_frame_matches_reference_and_lidar";
    let (Some(k), Some(refdir)) = (common::kitti(test), common::reference(test)) else {
        return;
    };
    if !common::ort(test) {
        return;
    }
    let s = common::start_tiny(|c| {
        c.model = None; // the built-in default model
        c.no_warmup = true;
        c.intra_op_threads = 0;
        c.gdc_workers = 2;
    })
    .await;
    let f = common::frame(&k, "000000");
    let mut req = common::estimate_request(&f, true);
    req.ground_truth_points = f.velodyne.clone();
    req.options = Some(pb::Options {
        simulate_beams: 4,
        outputs: Some(pb::OutputOptions {
            depth_format: pb::DepthFormat::Float32 as i32,
            ..Default::default()
        }),
        ..Default::default()
    });
    let mut client = common::grpc_client(s.grpc_addr).await;
    let r = client.estimate(req).await.expect("estimate").into_inner();
    assert_eq!(r.model_name, "psmnet-kitti2015");
    eprintln!("timings: {:?}", r.timings);

    let d = r.depth.expect("depth");
    let depth: Vec<f32> = d
        .data
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let reference = plpp::depth::DepthMap::read(&refdir.join("000000.npy")).unwrap();
    assert_eq!(
        (reference.width, reference.height),
        (d.width as usize, d.height as usize)
    );
    let (mut worst, mut n) = (0f64, 0usize);
    for (a, b) in depth.iter().zip(&reference.data) {
        if *b > 0.0 {
            worst = worst.max(((a - b) / b).abs() as f64);
            n += 1;
        }
    }
    eprintln!("vs reference: max relative difference {worst:.3e} over {n} pixels");
    assert!(
        n > 400_000 && worst <= 1e-3,
        "max relative difference {worst}"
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
