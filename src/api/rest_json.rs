//! The REST JSON response body: the run's statistics, timings, warnings
//! and diagnostics, with byte payloads as standard base64.

use serde::{Serialize, Serializer};

use crate::cloud::Frame;
use crate::correction::rig::RigEstimate;
use crate::correction::self_check::SelfCheck;
use crate::gdc::Diagnostics;
use crate::service::decode::DepthFormat;
use crate::service::encode::{Encoded, EncodedCloud, EncodedDepth};
use crate::service::outcome::{Statistics, Timings};
use crate::service::Outcome;

fn base64<S: Serializer>(bytes: &[u8], s: S) -> std::result::Result<S::Ok, S::Error> {
    use base64::Engine;
    s.serialize_str(&base64::engine::general_purpose::STANDARD.encode(bytes))
}

fn base64_opt<S: Serializer>(bytes: &Option<&[u8]>, s: S) -> std::result::Result<S::Ok, S::Error> {
    match bytes {
        Some(b) => base64(b, s),
        None => s.serialize_none(),
    }
}

#[derive(Serialize)]
struct DepthJson<'a> {
    width: usize,
    height: usize,
    format: DepthFormat,
    #[serde(serialize_with = "base64")]
    data: &'a [u8],
}

#[derive(Serialize)]
struct CloudJson<'a> {
    frame: Frame,
    count: usize,
    #[serde(serialize_with = "base64")]
    xyz: &'a [u8],
    #[serde(serialize_with = "base64_opt", skip_serializing_if = "Option::is_none")]
    rgb: Option<&'a [u8]>,
}

/// `POST /v1/estimate` and `/v1/correct` answers.
#[derive(Serialize)]
pub(crate) struct ResponseJson<'a> {
    request_id: &'a str,
    #[serde(skip_serializing_if = "str::is_empty")]
    model_name: &'a str,
    #[serde(skip_serializing_if = "str::is_empty")]
    model_version: &'a str,
    #[serde(skip_serializing_if = "Option::is_none")]
    depth: Option<DepthJson<'a>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    corrected_depth: Option<DepthJson<'a>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    points: Option<CloudJson<'a>>,
    stats: &'a Statistics,
    timings: &'a Timings,
    warnings: &'a [String],
    #[serde(skip_serializing_if = "Option::is_none")]
    gdc_diagnostics: Option<&'a Diagnostics>,
    #[serde(skip_serializing_if = "Option::is_none")]
    rig: Option<&'a RigEstimate>,
    #[serde(skip_serializing_if = "Option::is_none")]
    self_check: Option<&'a SelfCheck>,
}

fn depth_json(d: &EncodedDepth) -> DepthJson<'_> {
    DepthJson {
        width: d.width,
        height: d.height,
        format: d.format,
        data: &d.data,
    }
}

fn cloud_json(c: &EncodedCloud) -> CloudJson<'_> {
    CloudJson {
        frame: c.frame,
        count: c.count,
        xyz: &c.xyz,
        rgb: c.rgb.as_deref(),
    }
}

impl<'a> ResponseJson<'a> {
    pub(crate) fn new(id: &'a str, o: &'a Outcome, e: &'a Encoded) -> Self {
        let (name, version) = o
            .model
            .as_ref()
            .map_or(("", ""), |m| (m.name.as_str(), m.version.as_str()));
        ResponseJson {
            request_id: id,
            model_name: name,
            model_version: version,
            depth: e.depth.as_ref().map(depth_json),
            corrected_depth: e.corrected_depth.as_ref().map(depth_json),
            points: e.points.as_ref().map(cloud_json),
            stats: &o.stats,
            timings: &o.timings,
            warnings: &o.warnings,
            gdc_diagnostics: o.diagnostics.as_ref(),
            rig: o.rig.as_ref(),
            self_check: o.self_check.as_ref(),
        }
    }
}
