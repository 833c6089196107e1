//! REST request bodies, `application/json` (bytes as base64) or
//! `multipart/form-data` (file parts as `curl -F` sends them), both read
//! into the same fields and from them into one engine [`Job`].

use axum::body::Bytes;
use axum::extract::{FromRequest, Multipart, Request};
use axum::http::{header, StatusCode};
use serde::Deserialize;

use super::call::Parsed;
use crate::error::{Error, Result};
use crate::service::decode::{CalibInput, DepthInput, ImageInput, LidarInput, SweepInput};
use crate::service::{Job, Options, StereoSource, GDC_OPTIONS_FIELD};

/// Which endpoint a body is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Endpoint {
    /// A stereo pair, run through the model.
    Estimate,
    /// The caller's depth map, corrected.
    Correct,
}

/// An image in a JSON body: base64 PNG/JPEG, or raw RGB8.
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(untagged)]
pub(crate) enum ImageJson {
    Encoded(String),
    Raw {
        width: usize,
        height: usize,
        rgb: String,
    },
}

/// Another sweep of the LiDAR in a JSON body.
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct SweepJson {
    /// base64 KITTI .bin points in the sweep's own LiDAR frame.
    pub points: String,
    /// Row-major 4x4 rigid transform from the sweep's LiDAR frame into the
    /// request's (16 numbers).
    pub transform: Vec<f64>,
    /// Request time minus sweep time (s): positive past, negative future.
    pub time_lag: f64,
}

/// A sweep's pose in the multipart part `sweep_poses` (a JSON array, one
/// per `sweep_points` part, in order).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepPose {
    transform: Vec<f64>,
    time_lag: f64,
}

/// `POST /v1/estimate` as JSON.
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct EstimateJson {
    #[serde(default)]
    pub request_id: String,
    pub left: ImageJson,
    pub right: ImageJson,
    /// KITTI calibration text, or `{fu, fv, cu, cv, bx, by, baseline, velo_to_rect}`.
    #[schema(value_type = Object)]
    pub calib: serde_json::Value,
    /// base64 KITTI .bin scan.
    pub lidar: Option<String>,
    /// base64 sparse depth map (PNG16 or .npy), instead of `lidar`.
    pub lidar_depth: Option<String>,
    /// base64 KITTI .bin full scan for evaluation.
    pub ground_truth: Option<String>,
    /// Other sweeps of the LiDAR, with `lidar`.
    #[serde(default)]
    pub sweeps: Vec<SweepJson>,
    #[serde(default)]
    #[schema(value_type = Object)]
    pub options: Options,
}

/// `POST /v1/correct` as JSON.
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct CorrectJson {
    #[serde(default)]
    pub request_id: String,
    /// base64 depth map: PNG16 or .npy.
    pub depth: String,
    #[schema(value_type = Object)]
    pub calib: serde_json::Value,
    pub lidar: Option<String>,
    pub lidar_depth: Option<String>,
    pub ground_truth: Option<String>,
    /// Optional left image, to colour the cloud.
    pub left: Option<ImageJson>,
    /// Optional base64 disparity spread map (px; .npy or PNG16) from the
    /// stereo network, for confidence-aware GDC.
    pub disparity_std: Option<String>,
    /// Other sweeps of the LiDAR.
    #[serde(default)]
    pub sweeps: Vec<SweepJson>,
    #[serde(default)]
    #[schema(value_type = Object)]
    pub options: Options,
}

/// The fields of either body, decoded from base64 or read from parts.
#[derive(Default)]
struct Fields {
    request_id: String,
    left: Option<ImageInput>,
    right: Option<ImageInput>,
    calib: Option<CalibInput>,
    lidar: Option<Vec<u8>>,
    lidar_depth: Option<Vec<u8>>,
    ground_truth: Option<Vec<u8>>,
    depth: Option<Vec<u8>>,
    disparity_std: Option<Vec<u8>>,
    sweeps: Vec<SweepInput>,
    /// Multipart: the `sweep_points` parts and the `sweep_poses` part,
    /// paired in `into_job`.
    sweep_points: Vec<Vec<u8>>,
    sweep_poses: Option<Vec<SweepPose>>,
    options: Options,
}

/// How a part of a multipart body travels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum PartKind {
    /// A file (binary).
    File,
    /// A file, repeated: one part each.
    Files,
    /// Text (UTF-8).
    Text,
}

/// The multipart form of both bodies, part by part, as [`read_parts`]
/// reads them: the name, how it travels, what it holds. Each field of a
/// JSON body (`EstimateJson`, `CorrectJson`) is the part of the same name,
/// except the JSON `sweeps` array, which travels as `sweep_points` files
/// with their `sweep_poses`; the OpenAPI forms are derived from the JSON
/// bodies with this table (`openapi::form_schema`).
pub(crate) const MULTIPART_PARTS: [(&str, PartKind, &str); 12] = [
    ("left", PartKind::File, "Left (camera 2) image, PNG or JPEG."),
    ("right", PartKind::File, "Right (camera 3) image, PNG or JPEG, the left one's size."),
    (
        "calib",
        PartKind::Text,
        "KITTI object-format calibration text, or the structured form as a JSON object.",
    ),
    ("lidar", PartKind::File, "LiDAR scan, float32 x, y, z, r per point (KITTI .bin)."),
    (
        "lidar_depth",
        PartKind::File,
        "Sparse LiDAR already projected: 16-bit PNG (depth x 256) or .npy.",
    ),
    ("ground_truth", PartKind::File, "A full scan (.bin) to measure against."),
    ("depth", PartKind::File, "The depth map to correct: .npy (float32 m) or 16-bit PNG."),
    (
        "disparity_std",
        PartKind::File,
        "The stereo network's disparity spread map (px; .npy or 16-bit PNG), the depth map's size, for confidence-aware GDC.",
    ),
    (
        "sweep_points",
        PartKind::Files,
        "Other sweeps of the LiDAR: one part per sweep, KITTI .bin in the sweep's own frame.",
    ),
    (
        "sweep_poses",
        PartKind::Text,
        "With `sweep_points`: a JSON array, one `{\"transform\": [16 numbers, row-major, sweep frame -> request frame], \"time_lag\": s}` per part, in order.",
    ),
    ("options", PartKind::Text, "Options as JSON (the `Options` schema)."),
    ("request_id", PartKind::Text, "The caller's id of the request, echoed in the answer and the logs."),
];

fn missing(field: &str) -> Error {
    Error::invalid(field, "missing")
}

impl Fields {
    fn into_job(mut self, endpoint: Endpoint) -> Result<Parsed> {
        self.pair_sweep_parts()?;
        let lidar = match (self.lidar, self.lidar_depth) {
            (Some(_), Some(_)) => {
                return Err(Error::invalid(
                    "lidar",
                    "give lidar or lidar_depth, not both",
                ))
            }
            (Some(b), None) => Some(LidarInput::Points(b)),
            (None, Some(d)) => Some(LidarInput::SparseDepth(DepthInput::sniffed(d))),
            (None, None) => None,
        };
        let mut disparity_std = None;
        let (stereo, colour) = match endpoint {
            Endpoint::Estimate => {
                if self.disparity_std.is_some() {
                    return Err(Error::invalid(
                        "disparity_std",
                        "not a field of /v1/estimate (the model gives its own; a given map goes to /v1/correct)",
                    ));
                }
                if self.depth.is_some() {
                    return Err(Error::invalid(
                        "depth",
                        "not a field of /v1/estimate (a given depth map goes to /v1/correct)",
                    ));
                }
                let stereo = StereoSource::Model {
                    left: self.left.ok_or_else(|| missing("left"))?,
                    right: self.right.ok_or_else(|| missing("right"))?,
                };
                (stereo, None)
            }
            Endpoint::Correct => {
                if self.right.is_some() {
                    return Err(Error::invalid(
                        "right",
                        "not a field of /v1/correct (a stereo pair goes to /v1/estimate)",
                    ));
                }
                let depth = self.depth.ok_or_else(|| missing("depth"))?;
                if let Some(std) = self.disparity_std {
                    disparity_std = Some(DepthInput::sniffed(std));
                }
                if lidar.is_none() {
                    return Err(missing("lidar"));
                }
                (StereoSource::Given(DepthInput::sniffed(depth)), self.left)
            }
        };
        Ok(Parsed {
            body_id: self.request_id,
            job: Job {
                stereo,
                colour,
                calib: self.calib.ok_or_else(|| missing("calib"))?,
                lidar,
                ground_truth: self.ground_truth,
                disparity_std,
                sweeps: self.sweeps,
                options: self.options.check(GDC_OPTIONS_FIELD)?,
                deadline: None,
            },
        })
    }
}

impl Fields {
    /// Pairs the multipart `sweep_points` parts with the `sweep_poses`
    /// entries, in order.
    fn pair_sweep_parts(&mut self) -> Result<()> {
        let points = std::mem::take(&mut self.sweep_points);
        let poses = self.sweep_poses.take();
        match (points.is_empty(), poses) {
            (true, None) => Ok(()),
            (false, None) => Err(Error::invalid(
                "sweep_poses",
                format!(
                    "missing: {} sweep_points parts need a JSON array of {{transform, time_lag}}",
                    points.len()
                ),
            )),
            (_, Some(poses)) if poses.len() != points.len() => Err(Error::invalid(
                "sweep_poses",
                format!(
                    "{} poses for {} sweep_points parts",
                    poses.len(),
                    points.len()
                ),
            )),
            (_, Some(poses)) => {
                self.sweeps = points
                    .into_iter()
                    .zip(poses)
                    .map(|(points, p)| SweepInput {
                        points,
                        transform: p.transform,
                        time_lag: p.time_lag,
                    })
                    .collect();
                Ok(())
            }
        }
    }
}

fn sweeps_json(s: Vec<SweepJson>) -> Result<Vec<SweepInput>> {
    s.into_iter()
        .enumerate()
        .map(|(i, s)| {
            Ok(SweepInput {
                points: b64(&format!("sweeps[{i}].points"), &s.points)?,
                transform: s.transform,
                time_lag: s.time_lag,
            })
        })
        .collect()
}

fn b64(field: &str, s: &str) -> Result<Vec<u8>> {
    use base64::Engine;
    base64::engine::general_purpose::STANDARD
        .decode(s.trim())
        .map_err(|e| Error::invalid(field, format!("not base64: {e}")))
}

fn b64_opt(field: &str, s: Option<String>) -> Result<Option<Vec<u8>>> {
    s.map(|s| b64(field, &s)).transpose()
}

fn image_json(field: &str, i: ImageJson) -> Result<ImageInput> {
    Ok(match i {
        ImageJson::Encoded(s) => ImageInput::Encoded(b64(field, &s)?),
        ImageJson::Raw { width, height, rgb } => ImageInput::Raw {
            width,
            height,
            rgb: b64(&format!("{field}.rgb"), &rgb)?,
        },
    })
}

/// A JSON `calib`: a string is KITTI text, an object the structured form
/// (its own errors named, e.g. a missing field), anything else refused.
fn calib_json(v: serde_json::Value) -> Result<CalibInput> {
    match v {
        serde_json::Value::String(t) => Ok(CalibInput::KittiText(t)),
        serde_json::Value::Object(_) => structured(serde_json::from_value(v)),
        other => Err(Error::invalid(
            "calib",
            format!(
                "expected KITTI calibration text or an object {{fu, fv, cu, cv, bx, by, baseline, velo_to_rect}}, got {}",
                json_kind(&other)
            ),
        )),
    }
}

fn structured(
    r: std::result::Result<crate::camera::StructuredCalibration, serde_json::Error>,
) -> Result<CalibInput> {
    r.map(CalibInput::Structured)
        .map_err(|e| Error::invalid("calib", format!("structured calibration: {e}")))
}

fn json_kind(v: &serde_json::Value) -> &'static str {
    match v {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "a boolean",
        serde_json::Value::Number(_) => "a number",
        serde_json::Value::String(_) => "a string",
        serde_json::Value::Array(_) => "an array",
        serde_json::Value::Object(_) => "an object",
    }
}

/// The error for a body over the message limit, naming the limit.
fn too_large() -> Error {
    Error::invalid(
        "body",
        "request larger than the message size limit (--max-message-mb, PLPP_MAX_MESSAGE_MB)",
    )
}

/// A multipart error; over the body limit it names the limit, not the part
/// that happened to cross it.
fn multipart_err(part: &str, e: axum::extract::multipart::MultipartError) -> Error {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        too_large()
    } else {
        Error::invalid(part, e.body_text())
    }
}

async fn read_parts(mut mp: Multipart) -> Result<Fields> {
    let mut p = Fields::default();
    loop {
        let field = mp
            .next_field()
            .await
            .map_err(|e| multipart_err("multipart", e))?;
        let Some(field) = field else { break };
        let name = field.name().unwrap_or("").to_string();
        let data: Bytes = field.bytes().await.map_err(|e| multipart_err(&name, e))?;
        let data = data.to_vec();
        match name.as_str() {
            "request_id" => p.request_id = String::from_utf8_lossy(&data).into_owned(),
            "left" => p.left = Some(ImageInput::Encoded(data)),
            "right" => p.right = Some(ImageInput::Encoded(data)),
            "calib" => {
                let text = String::from_utf8(data)
                    .map_err(|_| Error::invalid("calib", "not UTF-8 text"))?;
                p.calib = Some(calib_text(text)?);
            }
            "lidar" => p.lidar = Some(data),
            "lidar_depth" => p.lidar_depth = Some(data),
            "ground_truth" => p.ground_truth = Some(data),
            "depth" => p.depth = Some(data),
            "disparity_std" => p.disparity_std = Some(data),
            "sweep_points" => p.sweep_points.push(data),
            "sweep_poses" => {
                p.sweep_poses = Some(
                    serde_json::from_slice(&data)
                        .map_err(|e| Error::invalid("sweep_poses", e.to_string()))?,
                )
            }
            "options" => {
                p.options = serde_json::from_slice(&data)
                    .map_err(|e| Error::invalid("options", e.to_string()))?
            }
            other => {
                return Err(Error::invalid(
                    other,
                    format!(
                        "unknown part (known: {})",
                        MULTIPART_PARTS.map(|p| p.0).join(", ")
                    ),
                ))
            }
        }
    }
    Ok(p)
}

fn calib_text(text: String) -> Result<CalibInput> {
    // A part that is a JSON object is the structured form (and its errors
    // are its own); anything else is KITTI text.
    if text.trim_start().starts_with('{') {
        structured(serde_json::from_str(&text))
    } else {
        Ok(CalibInput::KittiText(text))
    }
}

fn is_multipart(req: &Request) -> bool {
    req.headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("multipart/form-data"))
}

async fn json_body<T: serde::de::DeserializeOwned>(req: Request) -> Result<T> {
    let bytes = Bytes::from_request(req, &()).await.map_err(|e| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            too_large()
        } else {
            Error::invalid("body", e.body_text())
        }
    })?;
    serde_json::from_slice(&bytes).map_err(|e| Error::invalid("body", e.to_string()))
}

async fn json_fields(req: Request, endpoint: Endpoint) -> Result<Fields> {
    Ok(match endpoint {
        Endpoint::Estimate => {
            let j: EstimateJson = json_body(req).await?;
            Fields {
                request_id: j.request_id,
                left: Some(image_json("left", j.left)?),
                right: Some(image_json("right", j.right)?),
                calib: Some(calib_json(j.calib)?),
                lidar: b64_opt("lidar", j.lidar)?,
                lidar_depth: b64_opt("lidar_depth", j.lidar_depth)?,
                ground_truth: b64_opt("ground_truth", j.ground_truth)?,
                depth: None,
                disparity_std: None,
                sweeps: sweeps_json(j.sweeps)?,
                options: j.options,
                ..Fields::default()
            }
        }
        Endpoint::Correct => {
            let j: CorrectJson = json_body(req).await?;
            Fields {
                request_id: j.request_id,
                left: j.left.map(|l| image_json("left", l)).transpose()?,
                right: None,
                calib: Some(calib_json(j.calib)?),
                lidar: b64_opt("lidar", j.lidar)?,
                lidar_depth: b64_opt("lidar_depth", j.lidar_depth)?,
                ground_truth: b64_opt("ground_truth", j.ground_truth)?,
                depth: Some(b64("depth", &j.depth)?),
                disparity_std: b64_opt("disparity_std", j.disparity_std)?,
                sweeps: sweeps_json(j.sweeps)?,
                options: j.options,
                ..Fields::default()
            }
        }
    })
}

/// Reads a request body for `endpoint` into a job.
pub(crate) async fn parse(req: Request, endpoint: Endpoint) -> Result<Parsed> {
    let fields = if is_multipart(&req) {
        let mp = Multipart::from_request(req, &())
            .await
            .map_err(|e| Error::invalid("multipart", e.body_text()))?;
        read_parts(mp).await?
    } else {
        json_fields(req, endpoint).await?
    };
    fields.into_job(endpoint)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A multipart body with these parts, in order.
    fn multipart(parts: &[(&str, Vec<u8>)]) -> Request {
        let boundary = "plpp-test-boundary";
        let mut body = Vec::new();
        for (name, data) in parts {
            body.extend_from_slice(
                format!("--{boundary}\r\ncontent-disposition: form-data; name=\"{name}\"\r\n\r\n")
                    .as_bytes(),
            );
            body.extend_from_slice(data);
            body.extend_from_slice(b"\r\n");
        }
        body.extend_from_slice(format!("--{boundary}--\r\n").as_bytes());
        Request::builder()
            .header(
                header::CONTENT_TYPE,
                format!("multipart/form-data; boundary={boundary}"),
            )
            .body(axum::body::Body::from(body))
            .unwrap()
    }

    async fn read(req: Request) -> Result<Fields> {
        read_parts(Multipart::from_request(req, &()).await.unwrap()).await
    }

    /// `read_parts` reads every part of the table the OpenAPI forms are
    /// derived from, into its field, and names a part outside it.
    #[tokio::test]
    async fn every_part_of_the_table_is_read_and_an_unknown_one_is_named() {
        let calib = std::fs::read(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/data/kitti/calib/050004.txt"
        ))
        .unwrap();
        let parts: Vec<(&str, Vec<u8>)> = MULTIPART_PARTS
            .iter()
            .map(|&(name, _, _)| {
                let data = match name {
                    "calib" => calib.clone(),
                    "sweep_poses" => b"[]".to_vec(),
                    "options" => br#"{"simulate_beams": 4}"#.to_vec(),
                    _ => b"x".to_vec(),
                };
                (name, data)
            })
            .collect();
        let f = read(multipart(&parts)).await.unwrap();
        assert!(f.left.is_some() && f.right.is_some() && f.calib.is_some());
        assert!(f.lidar.is_some() && f.lidar_depth.is_some() && f.ground_truth.is_some());
        assert!(f.depth.is_some() && f.disparity_std.is_some());
        assert_eq!(f.sweep_points.len(), 1);
        assert!(f.sweep_poses.is_some());
        assert_eq!(f.options.simulate_beams, Some(4));
        assert_eq!(f.request_id, "x");
        match read(multipart(&[("lidar_points", b"x".to_vec())])).await {
            Err(Error::Invalid { field, reason }) => {
                assert_eq!(field, "lidar_points");
                for (name, _, _) in MULTIPART_PARTS {
                    assert!(reason.contains(name), "{reason}");
                }
            }
            Err(e) => panic!("{e}"),
            Ok(_) => panic!("an unknown part was read"),
        }
    }
}
