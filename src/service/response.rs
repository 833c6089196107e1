//! What a response carries, independent of gRPC or REST. Serialised as the
//! REST JSON body (byte payloads as base64).

use serde::{Serialize, Serializer};

use super::request::DepthFormat;
use crate::cloud::Frame;
use crate::stats::RangeStats;

/// Bytes as standard base64 in JSON.
pub fn base64<S: Serializer>(bytes: &[u8], s: S) -> std::result::Result<S::Ok, S::Error> {
    use base64::Engine;
    s.serialize_str(&base64::engine::general_purpose::STANDARD.encode(bytes))
}

fn base64_opt<S: Serializer>(
    bytes: &Option<Vec<u8>>,
    s: S,
) -> std::result::Result<S::Ok, S::Error> {
    match bytes {
        Some(b) => base64(b, s),
        None => s.serialize_none(),
    }
}

/// An encoded depth map.
#[derive(Clone, Debug, Serialize)]
pub struct EncodedDepth {
    pub width: usize,
    pub height: usize,
    pub format: DepthFormat,
    #[serde(serialize_with = "base64")]
    pub data: Vec<u8>,
}

/// An encoded point cloud: float32 x, y, z per point, optional RGB8.
#[derive(Clone, Debug, Serialize)]
pub struct EncodedCloud {
    pub frame: Frame,
    pub count: usize,
    #[serde(serialize_with = "base64")]
    pub xyz: Vec<u8>,
    #[serde(serialize_with = "base64_opt", skip_serializing_if = "Option::is_none")]
    pub rgb: Option<Vec<u8>>,
}

/// Per-range statistics of the request (see `plpp::stats`).
#[derive(Clone, Debug, Default, Serialize)]
pub struct Statistics {
    /// Stereo depth vs every supplied LiDAR pixel.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stereo_vs_lidar: Option<RangeStats>,
    /// On the held-out LiDAR pixels (when a hold-out was asked).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stereo_vs_holdout: Option<RangeStats>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub corrected_vs_holdout: Option<RangeStats>,
    /// Against the ground-truth scan (when given).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stereo_vs_ground_truth: Option<RangeStats>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub corrected_vs_ground_truth: Option<RangeStats>,
}

/// Milliseconds per stage.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Timings {
    pub decode_ms: f64,
    pub queue_ms: f64,
    pub model_ms: f64,
    pub gdc_ms: f64,
    pub encode_ms: f64,
    pub total_ms: f64,
    /// Size of the model batch this request ran in (0: no model run).
    pub batch_size: usize,
}

/// The result of `Estimate` or `Correct`.
#[derive(Clone, Debug, Default, Serialize)]
pub struct PipelineResult {
    pub request_id: String,
    #[serde(skip_serializing_if = "String::is_empty")]
    pub model_name: String,
    #[serde(skip_serializing_if = "String::is_empty")]
    pub model_version: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub depth: Option<EncodedDepth>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub corrected_depth: Option<EncodedDepth>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub points: Option<EncodedCloud>,
    pub stats: Statistics,
    pub timings: Timings,
    pub warnings: Vec<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gdc_diagnostics: Option<serde_json::Value>,
    /// A single binary artefact, when the caller asked for one instead of JSON.
    #[serde(skip)]
    pub artefact: Option<Artefact>,
}

/// One binary output (REST `?output=`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ArtefactKind {
    DepthPng,
    PointsBin,
    PointsPly,
}

impl ArtefactKind {
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "depth_png" => Some(ArtefactKind::DepthPng),
            "points_bin" => Some(ArtefactKind::PointsBin),
            "points_ply" => Some(ArtefactKind::PointsPly),
            _ => None,
        }
    }

    pub fn content_type(self) -> &'static str {
        match self {
            ArtefactKind::DepthPng => "image/png",
            ArtefactKind::PointsBin | ArtefactKind::PointsPly => "application/octet-stream",
        }
    }

    pub fn file_name(self) -> &'static str {
        match self {
            ArtefactKind::DepthPng => "depth.png",
            ArtefactKind::PointsBin => "points.bin",
            ArtefactKind::PointsPly => "points.ply",
        }
    }
}

#[derive(Clone, Debug)]
pub struct Artefact {
    pub kind: ArtefactKind,
    pub bytes: Vec<u8>,
}
