//! Entry points for fuzzers: one function per parser that sees request
//! bytes, each taking arbitrary bytes through the same code a request
//! takes (decoding, validation, the job's full decode) and returning what
//! it returned. None may panic, abort or allocate beyond the limits the
//! input is checked against; an `Err` is a correct answer to bad bytes.
//!
//! `fuzz/` drives them with AFL++ (coverage-guided); `tests/fuzz_corpus.rs`
//! replays the seed corpus and a fixed number of mutations of it in CI.

use std::sync::OnceLock;

use axum::body::Body;
use axum::extract::Request;
use prost::Message;

use crate::api::proto as pb;
use crate::api::rest_body::{self, Endpoint};
use crate::camera::Calibration;
use crate::error::Result;
use crate::service::decode::{
    decode_ground_truth, decode_lidar, CalibInput, DepthFormat, DepthInput, ImageInput, LidarInput,
};
use crate::service::{Job, Options};

/// The pixel limit the fuzzed decoders run under: small enough that a
/// valid header may not make a run slow, as `--max-pixels` does in the
/// server.
pub const MAX_PIXELS: usize = 1 << 20;

/// The multipart boundary [`multipart`] declares for its body.
pub const BOUNDARY: &str = "plppfuzzboundary";

/// A fuzz target: arbitrary bytes in, the parser's verdict out.
pub type Target = fn(&[u8]) -> Result<()>;

/// Every target, by the name the fuzz harness and the corpus use.
pub const TARGETS: &[(&str, Target)] = &[
    ("calib_text", calib_text),
    ("calib_json", calib_json),
    ("scan", scan),
    ("depth", depth),
    ("image", image),
    ("multipart", multipart),
    ("rest_json", rest_json),
    ("protobuf", protobuf),
];

/// The target called `name`.
pub fn target(name: &str) -> Option<Target> {
    TARGETS.iter().find(|(n, _)| *n == name).map(|(_, f)| *f)
}

fn small_calib() -> &'static Calibration {
    static C: OnceLock<Calibration> = OnceLock::new();
    C.get_or_init(|| {
        let f = crate::synthetic::render_frame(64, 64).expect("64x64 is a valid size");
        crate::kitti::parse_object_calib("calib", &f.calib).expect("synthetic calibration")
    })
}

/// KITTI object-format calibration text.
pub fn calib_text(data: &[u8]) -> Result<()> {
    let text = String::from_utf8_lossy(data).into_owned();
    CalibInput::KittiText(text).decode().map(drop)
}

/// Structured calibration JSON (or a JSON string holding KITTI text).
pub fn calib_json(data: &[u8]) -> Result<()> {
    match serde_json::from_slice::<CalibInput>(data) {
        Ok(c) => c.decode().map(drop),
        Err(_) => Ok(()),
    }
}

/// A KITTI `.bin` scan: decoded, beam-simulated (the first byte picks 2,
/// 4 or no beams) and projected into a small image, as `lidar` and
/// `ground_truth` are.
pub fn scan(data: &[u8]) -> Result<()> {
    let (first, rest) = data.split_first().unwrap_or((&0, &[]));
    let options = Options {
        simulate_beams: match first % 3 {
            0 => None,
            1 => Some(2),
            _ => Some(4),
        },
        ..Options::default()
    };
    let mut warnings = Vec::new();
    let lidar = LidarInput::Points(rest.to_vec());
    let calib = small_calib();
    decode_lidar(&lidar, calib, (64, 64), &options, &mut warnings)?;
    decode_ground_truth(rest, calib, (64, 64)).map(drop)
}

/// A depth map: sniffed (PNG16 or `.npy`) and, from the same bytes after
/// a 4-byte width and height, as float32.
pub fn depth(data: &[u8]) -> Result<()> {
    let sniffed = DepthInput::sniffed(data.to_vec()).decode("depth", MAX_PIXELS);
    if data.len() >= 4 {
        let w = u16::from_le_bytes([data[0], data[1]]) as usize;
        let h = u16::from_le_bytes([data[2], data[3]]) as usize;
        let raw = DepthInput {
            format: Some(DepthFormat::Float32),
            width: w,
            height: h,
            data: data[4..].to_vec(),
        };
        let _ = raw.decode("depth", MAX_PIXELS);
    }
    sniffed.map(drop)
}

/// An encoded (PNG, JPEG) image.
pub fn image(data: &[u8]) -> Result<()> {
    ImageInput::Encoded(data.to_vec())
        .decode("left", MAX_PIXELS)
        .map(drop)
}

fn runtime() -> &'static tokio::runtime::Runtime {
    static RT: OnceLock<tokio::runtime::Runtime> = OnceLock::new();
    RT.get_or_init(|| {
        tokio::runtime::Builder::new_current_thread()
            .build()
            .expect("a current-thread runtime")
    })
}

/// Every stage a job's inputs go through before any model or GDC work
/// (its options were checked when the request was parsed): the full
/// decode.
fn decoded(job: &Job) -> Result<()> {
    crate::service::engine::decode_inputs(job, MAX_PIXELS)
}

fn rest(content_type: &str, body: &[u8], endpoint: Endpoint) -> Result<()> {
    let req = Request::builder()
        .method("POST")
        .header("content-type", content_type)
        .body(Body::from(body.to_vec()))
        .expect("a valid request head");
    let parsed = runtime().block_on(rest_body::parse(req, endpoint))?;
    decoded(&parsed.job)
}

fn endpoint(first: u8) -> Endpoint {
    if first % 2 == 0 {
        Endpoint::Estimate
    } else {
        Endpoint::Correct
    }
}

/// A `multipart/form-data` body (after one byte that picks the endpoint).
pub fn multipart(data: &[u8]) -> Result<()> {
    let (first, body) = data.split_first().unwrap_or((&0, &[]));
    rest(
        &format!("multipart/form-data; boundary={BOUNDARY}"),
        body,
        endpoint(*first),
    )
}

/// A JSON body (after one byte that picks the endpoint).
pub fn rest_json(data: &[u8]) -> Result<()> {
    let (first, body) = data.split_first().unwrap_or((&0, &[]));
    rest("application/json", body, endpoint(*first))
}

/// A protobuf `EstimateRequest` or `CorrectRequest` (after one byte that
/// picks which), converted to a job and decoded.
pub fn protobuf(data: &[u8]) -> Result<()> {
    let (first, body) = data.split_first().unwrap_or((&0, &[]));
    let parsed = if first % 2 == 0 {
        match pb::EstimateRequest::decode(body) {
            Ok(r) => crate::api::grpc_convert::estimate_job(r)?,
            Err(_) => return Ok(()),
        }
    } else {
        match pb::CorrectRequest::decode(body) {
            Ok(r) => crate::api::grpc_convert::correct_job(r)?,
            Err(_) => return Ok(()),
        }
    };
    decoded(&parsed.job)
}
