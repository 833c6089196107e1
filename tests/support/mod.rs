//! The one test-support module of the integration tests: where the data
//! is (KITTI frames and the reference maps, for the accuracy tests only),
//! synthetic frames for everything else, in-process servers on loopback
//! ports (the fake backend, or the tiny ONNX model), metrics parsing.
//!
//! Data rule: a test that needs `../shared` prints `SKIPPED <test>: ...`
//! and returns when it is absent, except in CI (`CI` set), where its
//! absence fails the test: CI always has the data, so a skip there would
//! hide a broken path.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Duration;

use plpp::server::{Config, RunningServer};
use plpp::stereo::fake::{FakeBackend, FakeSettings};

pub(crate) fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn in_ci() -> bool {
    std::env::var_os("CI").is_some_and(|v| !v.is_empty() && v != "false")
}

/// Says that a test skips, past the test harness's output capture (which
/// would hide the line of a test that returns green).
fn say_skipped(test: &str, why: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "SKIPPED {test}: {why}");
}

/// A missing data folder: a skip that says why, or in CI a failure.
fn absent(test: &str, what: &str, path: &Path, var: &str) {
    let msg = format!("{what} not found at {} (set {var})", path.display());
    if in_ci() {
        panic!("{test}: {msg}; CI must have ../shared");
    }
    say_skipped(test, &msg);
}

/// `$PLPP_KITTI` or `../shared/kitti` beside the checkout.
pub(crate) fn kitti(test: &str) -> Option<PathBuf> {
    let p = std::env::var_os("PLPP_KITTI")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("../shared/kitti"));
    if p.join("odometry/image_2/000000.png").is_file() {
        Some(p)
    } else {
        absent(test, "KITTI frames", &p, "PLPP_KITTI");
        None
    }
}

/// `$PLPP_REFERENCE` or `../shared/reference` beside the checkout.
pub(crate) fn reference(test: &str) -> Option<PathBuf> {
    let p = std::env::var_os("PLPP_REFERENCE")
        .map(PathBuf::from)
        .unwrap_or_else(|| root().join("../shared/reference"));
    if p.join("psmnet_depth/000000.npy").is_file() {
        Some(p)
    } else {
        absent(test, "reference depth maps", &p, "PLPP_REFERENCE");
        None
    }
}

/// Whether a runtime library was found. Outside CI a test without it skips
/// (saying so); in CI its absence is a failure, because the README's test
/// command runs the setup scripts first.
fn library(test: &str, found: plpp::Result<PathBuf>) -> bool {
    match found {
        Ok(_) => true,
        Err(e) if in_ci() => panic!("{test}: {e}"),
        Err(e) => {
            say_skipped(test, &e.to_string());
            false
        }
    }
}

/// Whether ONNX Runtime can be loaded (scripts/setup-ort.sh).
pub(crate) fn ort(test: &str) -> bool {
    library(test, plpp::stereo::runtime::dylib_path())
}

/// Whether the OpenVINO library is there (scripts/setup-openvino.sh).
pub(crate) fn openvino(test: &str) -> bool {
    library(test, plpp::stereo::openvino_backend::library_path())
}

/// The largest |got - want| / want over two depth maps of the same size.
pub(crate) fn max_relative_difference(got: &[f32], want: &[f32]) -> f32 {
    assert_eq!(got.len(), want.len());
    got.iter()
        .zip(want)
        .map(|(x, y)| ((x - y) / y).abs())
        .fold(0f32, f32::max)
}

/// An ONNX Runtime session config with one intra-op thread (tests run
/// side by side).
pub(crate) fn one_thread() -> plpp::stereo::SessionConfig {
    plpp::stereo::SessionConfig {
        intra_op_threads: 1,
        ..plpp::stereo::SessionConfig::default()
    }
}

/// A `w x h` image of pseudo-random pixels (different for each seed).
pub(crate) fn textured(w: usize, h: usize, seed: u32) -> plpp::rgb::RgbImage {
    let data = (0..w * h * 3)
        .map(|i| ((i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed) >> 24) as u8)
        .collect();
    plpp::rgb::RgbImage::from_raw("left", w, h, data).unwrap()
}

/// OpenVINO at `precision`, one thread, no model cache.
pub(crate) fn openvino_flags(precision: plpp::stereo::Precision) -> plpp::stereo::BackendFlags {
    plpp::stereo::BackendFlags {
        backend: plpp::stereo::BackendChoice::Openvino,
        precision: Some(precision),
        intra_op_threads: 1,
        model_cache: Some("none".into()),
        ..Default::default()
    }
}

pub(crate) fn tiny_model() -> PathBuf {
    root().join("models/tiny_random.onnx")
}

/// A copy of the tiny model in `dir`, named `name`, with `entries` added
/// to its metadata.
pub(crate) fn tiny_model_with(dir: &Path, name: &str, entries: &[(&str, &str)]) -> PathBuf {
    let bytes = std::fs::read(tiny_model()).unwrap();
    let path = dir.join(name);
    std::fs::write(
        &path,
        plpp::stereo::onnx_metadata::with_entries(&bytes, entries),
    )
    .unwrap();
    path
}

fn test_config(tweak: impl FnOnce(&mut Config)) -> Config {
    let mut c = Config::from_env();
    c.grpc_addr = "127.0.0.1:0".parse().unwrap();
    c.http_addr = "127.0.0.1:0".parse().unwrap();
    c.stereo.intra_op_threads = 1;
    c.gdc_workers = 1;
    c.shutdown_grace_s = 10;
    tweak(&mut c);
    c
}

async fn ready(s: RunningServer) -> RunningServer {
    let warm = tokio::time::timeout(Duration::from_secs(30), s.engine.warmed_up())
        .await
        .expect("ready within 30 s");
    assert!(warm, "model thread alive");
    s
}

/// A server on the fake backend (no model file, no runtime library), on
/// free loopback ports; the settings handle changes the fake's behaviour.
pub(crate) async fn start_fake(
    fake: FakeSettings,
    tweak: impl FnOnce(&mut Config),
) -> RunningServer {
    let c = test_config(tweak);
    let s = plpp::server::start_with(&c, Box::new(FakeBackend::new(fake)))
        .await
        .expect("server starts");
    ready(s).await
}

/// A server on a fake backend whose model runs take `delay`, with no
/// warm-up run.
pub(crate) async fn start_slow_fake(
    delay: Duration,
    tweak: impl FnOnce(&mut Config),
) -> RunningServer {
    let fake = FakeSettings {
        delay,
        ..Default::default()
    };
    start_fake(fake, |c| {
        c.no_warmup = true;
        tweak(c)
    })
    .await
}

/// A server with the tiny ONNX model on ONNX Runtime, on free loopback
/// ports (`tweak` may change the model and the backend).
pub(crate) async fn start_tiny(tweak: impl FnOnce(&mut Config)) -> RunningServer {
    let c = test_config(|c| {
        c.model = Some(tiny_model());
        c.stereo.backend = plpp::stereo::BackendChoice::Ort;
        tweak(c)
    });
    let s = plpp::server::start(&c).await.expect("server starts");
    ready(s).await
}

/// One frame's files, as bytes.
#[derive(Clone)]
pub(crate) struct Frame {
    pub left: Vec<u8>,
    pub right: Vec<u8>,
    pub calib: String,
    pub velodyne: Vec<u8>,
}

/// A KITTI frame of `../shared/kitti/odometry`.
pub(crate) fn kitti_frame(kitti: &Path, id: &str) -> Frame {
    let d = kitti.join("odometry");
    Frame {
        left: std::fs::read(d.join(format!("image_2/{id}.png"))).unwrap(),
        right: std::fs::read(d.join(format!("image_3/{id}.png"))).unwrap(),
        calib: std::fs::read_to_string(d.join(format!("calib/{id}.txt"))).unwrap(),
        velodyne: std::fs::read(d.join(format!("velodyne/{id}.bin"))).unwrap(),
    }
}

/// The synthetic scene (`plpp::synthetic`) at a KITTI-like size.
pub(crate) fn synthetic_frame_sized(width: usize, height: usize) -> Frame {
    let f = plpp::synthetic::render_frame(width, height).unwrap();
    Frame {
        left: f.left.to_png().unwrap(),
        right: f.right.to_png().unwrap(),
        calib: f.calib.clone(),
        velodyne: f.scan_bytes(),
    }
}

/// The synthetic scene at 1241x376 (KITTI odometry 00-02), made once.
pub(crate) fn synthetic_frame() -> Frame {
    static FRAME: OnceLock<Frame> = OnceLock::new();
    FRAME
        .get_or_init(|| synthetic_frame_sized(1241, 376))
        .clone()
}

/// The value of one sample line (`name{labels}` exactly as rendered), or 0.
pub(crate) fn metric(text: &str, series: &str) -> f64 {
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .find_map(|l| {
            let (k, v) = l.rsplit_once(' ')?;
            (k == series).then(|| v.parse().ok())?
        })
        .unwrap_or(0.0)
}

pub(crate) async fn metrics(http: std::net::SocketAddr) -> String {
    reqwest::get(format!("http://{http}/metrics"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap()
}

/// `/metrics` under `base` (`http://addr`) of a server with tokens on.
pub(crate) async fn metrics_with_token(http: &reqwest::Client, base: &str, token: &str) -> String {
    http.get(format!("{base}/metrics"))
        .bearer_auth(token)
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap()
}

/// Polls the metrics until `series` reaches `value` (or `timeout` passes).
pub(crate) async fn wait_metric(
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

/// A gRPC channel to `addr` over a new plain-text connection.
pub(crate) async fn grpc_channel(addr: std::net::SocketAddr) -> tonic::transport::Channel {
    plpp::api::client::Connector::plain()
        .channel(&addr.to_string())
        .await
        .unwrap()
}

/// The gRPC health status of `service` ("" for the whole server), asked
/// over a new connection.
pub(crate) async fn grpc_health(addr: std::net::SocketAddr, service: &str) -> i32 {
    tonic_health::pb::health_client::HealthClient::new(grpc_channel(addr).await)
        .check(tonic_health::pb::HealthCheckRequest {
            service: service.into(),
        })
        .await
        .unwrap()
        .into_inner()
        .status
}

/// Checks an error envelope's code and that its message mentions `text`.
pub(crate) fn assert_error(body: &serde_json::Value, code: &str, text: &str) {
    assert_eq!(body["error"]["code"], code, "{body}");
    let message = body["error"]["message"].as_str().unwrap_or_default();
    assert!(message.contains(text), "{body}");
}

/// A Plpp client on a new plain-text connection, without a token, with
/// the default message limits.
pub(crate) async fn grpc_client(addr: std::net::SocketAddr) -> plpp::api::client::Client {
    plpp::api::client::Connector::plain()
        .connect(&addr.to_string())
        .await
        .unwrap()
}

/// The Estimate request for a frame, optionally with its scan as LiDAR.
pub(crate) fn estimate_request(f: &Frame, with_lidar: bool) -> plpp::api::proto::EstimateRequest {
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
        sweeps: Vec::new(),
        pose: None,
    }
}

/// POSTs a multipart form to `url`; the response, whatever its status.
pub(crate) async fn post_form(
    http: &reqwest::Client,
    url: &str,
    form: reqwest::multipart::Form,
) -> reqwest::Response {
    http.post(url).multipart(form).send().await.unwrap()
}

/// A multipart form as `curl -F left=@... -F right=@... -F calib=@...` sends it.
pub(crate) fn form(f: &Frame, lidar: bool, options: Option<&str>) -> reqwest::multipart::Form {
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

/// The Correct request for a depth map (`.npy` or PNG16 bytes) with a
/// frame's calibration and scan.
pub(crate) fn correct_request(f: &Frame, depth: Vec<u8>) -> plpp::api::proto::CorrectRequest {
    use plpp::api::proto as pb;
    pb::CorrectRequest {
        depth: Some(pb::DepthMap {
            data: depth,
            ..Default::default()
        }),
        calib: Some(pb::Calibration {
            kind: Some(pb::calibration::Kind::KittiText(f.calib.clone())),
        }),
        lidar: Some(pb::Lidar {
            kind: Some(pb::lidar::Kind::Points(f.velodyne.clone())),
        }),
        ..Default::default()
    }
}

/// The `/v1/correct` multipart form for a depth map with a frame's
/// calibration and scan.
pub(crate) fn correct_form(f: &Frame, depth: &[u8]) -> reqwest::multipart::Form {
    use reqwest::multipart::{Form, Part};
    Form::new()
        .part("depth", Part::bytes(depth.to_vec()).file_name("d.npy"))
        .part("calib", Part::text(f.calib.clone()).file_name("c.txt"))
        .part("lidar", Part::bytes(f.velodyne.clone()).file_name("s.bin"))
}

/// POSTs a `body_len`-byte body to `path` from a plain TCP socket the way a
/// slow uploader does: the headers and a first chunk, a pause in which the
/// server has answered (or not), then the rest; only then reads the
/// answer. The status line's code, or what broke (a server that closes
/// the connection under an unread upload makes the kernel reset it, and
/// the answer is lost).
pub(crate) fn slow_upload_status(
    addr: std::net::SocketAddr,
    path: &str,
    extra_headers: &str,
    body_len: usize,
) -> Result<u16, String> {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr).map_err(|e| e.to_string())?;
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    let head = format!(
        "POST {path} HTTP/1.1\r\nhost: test\r\ncontent-type: multipart/form-data; boundary=b\r\ncontent-length: {body_len}\r\n{extra_headers}\r\n"
    );
    s.write_all(head.as_bytes())
        .map_err(|e| format!("headers: {e}"))?;
    let chunk = vec![b'x'; 256 << 10];
    let mut sent = 0;
    let mut first = true;
    while sent < body_len {
        let n = chunk.len().min(body_len - sent);
        s.write_all(&chunk[..n])
            .map_err(|e| format!("body at {sent} bytes: {e}"))?;
        sent += n;
        if first {
            std::thread::sleep(Duration::from_millis(300));
            first = false;
        }
    }
    let mut buf = [0u8; 64];
    let n = s
        .read(&mut buf)
        .map_err(|e| format!("reading the answer: {e}"))?;
    let line = String::from_utf8_lossy(&buf[..n]).to_string();
    line.split(' ')
        .nth(1)
        .and_then(|c| c.parse().ok())
        .ok_or_else(|| format!("no status line: {line:?}"))
}
