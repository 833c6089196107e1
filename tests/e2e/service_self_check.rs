//! The self-check over the wire: gRPC and REST carry the same estimate,
//! `options.self_check` turns it off without changing the correction, a
//! request without LiDAR or with sweeps gets the hold-out it should, and
//! the metrics follow each caller's `x-plpp-client` tag.

use base64::Engine;
use plpp::api::proto as pb;
use plpp::lidar::BeamFilter;

use crate::support;

const IDENTITY: [f64; 16] = [
    1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
];

fn four_beam(mut f: support::Frame) -> (support::Frame, Vec<u8>) {
    let full = f.velodyne.clone();
    let scan = plpp::kitti::decode_scan("scan", &full).unwrap();
    f.velodyne = plpp::kitti::encode_scan(&BeamFilter::four_beam().apply(&scan).points);
    (f, full)
}

/// NaN (absent) as JSON's null, as the REST body writes it.
fn num(x: f64) -> serde_json::Value {
    if x.is_nan() {
        serde_json::Value::Null
    } else {
        serde_json::json!(x)
    }
}

#[tokio::test]
async fn grpc_and_rest_carry_the_same_self_check_and_the_metrics_follow_the_client_tag() {
    let s = support::start_fake(Default::default(), |_| {}).await;
    let (f, full) = four_beam(support::synthetic_frame());
    let mut client = support::grpc_client(s.grpc_addr).await;
    let mut req = tonic::Request::new(support::estimate_request(&f, true));
    req.metadata_mut()
        .insert("x-plpp-client", "drive-7".parse().unwrap());
    let g = client.estimate(req).await.unwrap().into_inner();
    let check = g
        .self_check
        .clone()
        .expect("a self-check with GDC and LiDAR");
    assert_eq!(check.hold_out, "column_blocks");
    assert_eq!(check.bins.len(), 8);
    let estimated: Vec<&pb::SelfCheckBin> =
        check.bins.iter().filter(|b| !b.change.is_nan()).collect();
    assert!(estimated.len() >= 2, "{check:?}");
    for b in &estimated {
        assert!(b.points >= 20, "{b:?}");
        assert!(
            b.change_low <= b.change && b.change <= b.change_high,
            "{b:?}"
        );
        let want = b.corrected_median / b.stereo_median - 1.0;
        assert!((b.change - want).abs() < 1e-9, "{b:?}");
        assert_eq!(b.harm, b.change_low > 0.0);
        if !b.band_share.is_nan() {
            assert!(
                (b.pixel_change - b.change * b.band_share).abs() < 1e-12,
                "{b:?}"
            );
        }
    }
    let t = g.timings.unwrap();
    assert!(t.self_check_ms > 0.0 && t.self_check_ms < t.gdc_ms, "{t:?}");

    // REST JSON: the same figures, NaN written as null
    let http = reqwest::Client::new();
    let b64 = |b: &[u8]| base64::engine::general_purpose::STANDARD.encode(b);
    let body = serde_json::json!({
        "left": b64(&f.left), "right": b64(&f.right), "calib": f.calib, "lidar": b64(&f.velodyne),
    });
    let url = format!("http://{}/v1/estimate", s.http_addr);
    let r = http
        .post(&url)
        .header("x-plpp-client", "drive 8\"}")
        .json(&body)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let j: serde_json::Value = r.json().await.unwrap();
    let rest = &j["self_check"];
    assert_eq!(rest["hold_out"], "column_blocks");
    for (b, w) in check.bins.iter().zip(rest["bins"].as_array().unwrap()) {
        assert_eq!(w["points"], b.points, "{w}");
        assert_eq!(w["harm"], b.harm, "{w}");
        for (k, v) in [
            ("lo", b.lo),
            ("hi", b.hi),
            ("stereo_median", b.stereo_median),
            ("corrected_median", b.corrected_median),
            ("change", b.change),
            ("change_low", b.change_low),
            ("change_high", b.change_high),
            ("band_share", b.band_share),
            ("pixel_change", b.pixel_change),
        ] {
            // serde_json's parser may miss the last bit of a float
            match (w[k].as_f64(), num(v).as_f64()) {
                (Some(a), Some(b)) => assert!((a - b).abs() <= 1e-12 * b.abs(), "{k}: {w}"),
                _ => assert_eq!(w[k], num(v), "{k}: {w}"),
            }
        }
    }

    // off: no self-check, the same correction
    let mut req = support::estimate_request(&f, true);
    req.options = Some(pb::Options {
        self_check: Some(false),
        ..Default::default()
    });
    let off = client.estimate(req).await.unwrap().into_inner();
    assert!(off.self_check.is_none());
    assert_eq!(off.timings.unwrap().self_check_ms, 0.0);
    assert_eq!(off.corrected_depth, g.corrected_depth);
    // no LiDAR, no GDC: no self-check
    let bare = client
        .estimate(support::estimate_request(&f, false))
        .await
        .unwrap()
        .into_inner();
    assert!(bare.self_check.is_none());
    // with another sweep, the own sweep is held out
    let mut req = support::estimate_request(&f, true);
    req.sweeps = vec![pb::Sweep {
        points: full,
        transform: IDENTITY.to_vec(),
        time_lag: 0.1,
    }];
    let multi = client.estimate(req).await.unwrap().into_inner();
    let own = multi.self_check.expect("self-check with sweeps");
    assert_eq!(own.hold_out, "own_sweep");
    assert!(own.bins.iter().any(|b| !b.change.is_nan()), "{own:?}");

    // the metrics: per range, and per client tag (sanitized)
    let m = http
        .get(format!("http://{}/metrics", s.http_addr))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let range = format!("{}-{}", estimated[0].lo, estimated[0].hi);
    for client in ["drive-7", "drive_8__", "none"] {
        let series = format!(r#"plpp_self_check_change_ewma{{range="{range}",client="{client}"}}"#);
        assert!(m.contains(&series), "{series} missing:\n{m}");
    }
    assert!(m.contains(&format!(r#"plpp_self_check_change{{range="{range}"}}"#)));
    // the held-out run's time, on its own beside the gdc stage's: three
    // of the five answers above had a self-check (not "off", not "bare")
    assert!(
        m.contains(r#"plpp_stage_seconds_count{stage="self_check"} 3"#),
        "{m}"
    );
}
