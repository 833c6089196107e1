//! Shared helpers of the integration tests: data locations (with skips that
//! say why), an in-process server on loopback ports, metrics parsing.
#![allow(dead_code)]

use std::path::PathBuf;
use std::time::Duration;

use plpp::service::{Config, RunningServer};

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The KITTI sample folder (`PLPP_KITTI`, else `../shared/kitti`), or `None`
/// after printing why the test skips.
pub fn kitti(test: &str) -> Option<PathBuf> {
    let p = std::env::var_os("PLPP_KITTI")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("../shared/kitti"));
    if p.join("odometry/image_2/000000.png").is_file() {
        Some(p)
    } else {
        eprintln!(
            "SKIPPED {test}: KITTI frames not found at {} (set PLPP_KITTI)",
            p.display()
        );
        None
    }
}

/// The reference PSMNet depth maps (`../shared/reference/psmnet_depth`).
pub fn reference(test: &str) -> Option<PathBuf> {
    let p = root().join("../shared/reference/psmnet_depth");
    if p.join("000000.npy").is_file() {
        Some(p)
    } else {
        eprintln!(
            "SKIPPED {test}: reference depth maps not found at {}",
            p.display()
        );
        None
    }
}

/// Whether ONNX Runtime can be loaded. Outside CI a test without it skips
/// (saying so); in CI (`CI` set) its absence is a failure, because the
/// README's test command runs scripts/setup-ort.sh first.
pub fn ort(test: &str) -> bool {
    match plpp::stereo::runtime::dylib_path() {
        Ok(_) => true,
        Err(e) if std::env::var_os("CI").is_some() => panic!("{test}: {e}"),
        Err(e) => {
            eprintln!("SKIPPED {test}: {e}");
            false
        }
    }
}

pub fn tiny_model() -> PathBuf {
    root().join("models/tiny_random.onnx")
}

/// A server with the tiny model on free loopback ports; `tweak` adjusts the
/// configuration.
pub async fn start_tiny(tweak: impl FnOnce(&mut Config)) -> RunningServer {
    let mut c = Config::from_env();
    c.model = Some(tiny_model());
    c.grpc_addr = "127.0.0.1:0".parse().unwrap();
    c.http_addr = "127.0.0.1:0".parse().unwrap();
    c.intra_op_threads = 1;
    c.gdc_workers = 1;
    c.shutdown_grace_s = 10;
    tweak(&mut c);
    let s = plpp::service::start(&c).await.expect("server starts");
    // wait for readiness (warm-up of the tiny model takes milliseconds)
    for _ in 0..500 {
        if s.pipeline.batcher.is_ready() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    s
}

/// One KITTI frame's files, as bytes.
pub struct Frame {
    pub left: Vec<u8>,
    pub right: Vec<u8>,
    pub calib: String,
    pub velodyne: Vec<u8>,
}

pub fn frame(kitti: &std::path::Path, id: &str) -> Frame {
    let d = kitti.join("odometry");
    Frame {
        left: std::fs::read(d.join(format!("image_2/{id}.png"))).unwrap(),
        right: std::fs::read(d.join(format!("image_3/{id}.png"))).unwrap(),
        calib: std::fs::read_to_string(d.join(format!("calib/{id}.txt"))).unwrap(),
        velodyne: std::fs::read(d.join(format!("velodyne/{id}.bin"))).unwrap(),
    }
}

/// The value of one sample line (`name{labels}` exactly as rendered), or 0.
pub fn metric(text: &str, series: &str) -> f64 {
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .find_map(|l| {
            let (k, v) = l.rsplit_once(' ')?;
            (k == series).then(|| v.parse().ok())?
        })
        .unwrap_or(0.0)
}

pub async fn metrics(http: std::net::SocketAddr) -> String {
    reqwest::get(format!("http://{http}/metrics"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap()
}

/// Polls the metrics until `series` reaches `value` (or `timeout` passes).
pub async fn wait_metric(
    http: std::net::SocketAddr,
    series: &str,
    value: f64,
    timeout: Duration,
) -> f64 {
    let t0 = std::time::Instant::now();
    loop {
        let v = metric(&metrics(http).await, series);
        if v >= value || t0.elapsed() > timeout {
            return v;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

pub async fn grpc_client(
    addr: std::net::SocketAddr,
) -> plpp::api::proto::plpp_client::PlppClient<tonic::transport::Channel> {
    plpp::api::proto::plpp_client::PlppClient::connect(format!("http://{addr}"))
        .await
        .unwrap()
        .max_decoding_message_size(64 << 20)
        .max_encoding_message_size(64 << 20)
}

/// The Estimate request for a frame, optionally with its scan as LiDAR.
pub fn estimate_request(f: &Frame, with_lidar: bool) -> plpp::api::proto::EstimateRequest {
    use plpp::api::proto as pb;
    pb::EstimateRequest {
        request_id: String::new(),
        left: Some(pb::Image {
            kind: Some(pb::image::Kind::Encoded(f.left.clone())),
        }),
        right: Some(pb::Image {
            kind: Some(pb::image::Kind::Encoded(f.right.clone())),
        }),
        calib: Some(pb::Calibration {
            kind: Some(pb::calibration::Kind::KittiText(f.calib.clone())),
        }),
        lidar: with_lidar.then(|| pb::Lidar {
            kind: Some(pb::lidar::Kind::Points(f.velodyne.clone())),
        }),
        ground_truth_points: Vec::new(),
        options: None,
    }
}

/// A multipart form as `curl -F left=@... -F right=@... -F calib=@...` sends it.
pub fn form(f: &Frame, lidar: bool, options: Option<&str>) -> reqwest::multipart::Form {
    use reqwest::multipart::{Form, Part};
    let file = |b: &[u8], name: &str, mime: &str| {
        Part::bytes(b.to_vec())
            .file_name(name.to_string())
            .mime_str(mime)
            .unwrap()
    };
    let mut form = Form::new()
        .part("left", file(&f.left, "000000.png", "image/png"))
        .part("right", file(&f.right, "000000.png", "image/png"))
        .part(
            "calib",
            file(f.calib.as_bytes(), "000000.txt", "text/plain"),
        );
    if lidar {
        form = form.part(
            "lidar",
            file(&f.velodyne, "000000.bin", "application/octet-stream"),
        );
    }
    if let Some(o) = options {
        // curl -F 'options={...}' sends a plain text part without a file name
        form = form.text("options", o.to_string());
    }
    form
}
