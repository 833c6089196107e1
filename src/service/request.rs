//! What a request carries, independent of gRPC or REST, and its decoding
//! into library values. Every error names the request field at fault.

use serde::{Deserialize, Serialize};

use super::gdc_bridge::GdcOptions;
use crate::camera::{Calibration, StructuredCalibration};
use crate::cloud::Frame;
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::lidar::Scan;
use crate::rgb::RgbImage;

/// An image as sent.
#[derive(Clone, Debug)]
pub enum ImageInput {
    /// PNG or JPEG bytes.
    Encoded(Vec<u8>),
    /// Interleaved RGB8.
    Raw {
        width: usize,
        height: usize,
        rgb: Vec<u8>,
    },
}

impl ImageInput {
    pub fn decode(&self, field: &str) -> Result<RgbImage> {
        match self {
            ImageInput::Encoded(b) => RgbImage::decode(field, b),
            ImageInput::Raw { width, height, rgb } => {
                check_dims(field, *width, *height)?;
                RgbImage::from_raw(field, *width, *height, rgb.clone())
            }
        }
    }
}

/// Largest accepted image side: far above any camera, and small enough
/// that `width * height * 4` cannot overflow.
pub const MAX_SIDE: usize = 1 << 15;

fn check_dims(field: &str, width: usize, height: usize) -> Result<()> {
    if width > MAX_SIDE || height > MAX_SIDE {
        return Err(Error::invalid(
            field,
            format!("{width}x{height}: each side must be at most {MAX_SIDE}"),
        ));
    }
    Ok(())
}

/// A calibration as sent.
#[derive(Clone, Debug, Deserialize)]
#[serde(untagged)]
pub enum CalibInput {
    /// KITTI object-format calibration text.
    KittiText(String),
    Structured(StructuredCalibration),
}

impl CalibInput {
    pub fn decode(&self) -> Result<Calibration> {
        match self {
            CalibInput::KittiText(t) => crate::kitti::parse_object_calib("calib", t),
            CalibInput::Structured(s) => Calibration::from_structured(s).map_err(|e| match e {
                Error::Invalid { field, reason } => {
                    Error::invalid(format!("calib.{field}"), reason)
                }
                other => other,
            }),
        }
    }
}

/// How a depth map is encoded.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DepthFormat {
    /// KITTI 16-bit PNG (depth * 256).
    #[default]
    Png16,
    /// Little-endian float32, row-major (needs width and height).
    Float32,
    /// numpy `.npy` (input only).
    Npy,
}

/// A depth map as sent.
#[derive(Clone, Debug)]
pub struct DepthInput {
    /// `None`: sniffed from the bytes (PNG or `.npy`).
    pub format: Option<DepthFormat>,
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl DepthInput {
    pub fn decode(&self, field: &str) -> Result<DepthMap> {
        let format = self
            .format
            .unwrap_or(if self.data.starts_with(b"\x93NUMPY") {
                DepthFormat::Npy
            } else {
                DepthFormat::Png16
            });
        match format {
            DepthFormat::Png16 => DepthMap::from_png16(field, &self.data),
            DepthFormat::Npy => DepthMap::from_npy(field, &self.data),
            DepthFormat::Float32 => {
                check_dims(field, self.width, self.height)?;
                if self.data.len() != self.width * self.height * 4 || self.data.is_empty() {
                    return Err(Error::invalid(
                        field,
                        format!(
                            "{} bytes of float32 is not {}x{} (width x height x 4 bytes)",
                            self.data.len(),
                            self.width,
                            self.height
                        ),
                    ));
                }
                let data = self
                    .data
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect();
                DepthMap::from_vec(self.width, self.height, data)
            }
        }
    }
}

/// Sparse LiDAR as sent.
#[derive(Clone, Debug)]
pub enum LidarInput {
    /// KITTI `.bin` bytes (float32 x, y, z, reflectance), LiDAR frame.
    Points(Vec<u8>),
    /// Already projected into the left image.
    SparseDepth(DepthInput),
}

/// Which cloud and maps come back, and how.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct OutputOptions {
    /// Return the stereo depth map.
    pub depth: bool,
    /// Return the corrected depth map (when GDC ran).
    pub corrected_depth: bool,
    /// Return the point cloud (from the corrected depth when GDC ran).
    pub points: bool,
    /// `png16` or `float32`.
    #[schema(value_type = String)]
    pub depth_format: DepthFormat,
    /// `lidar` or `camera`.
    #[schema(value_type = String)]
    pub cloud_frame: Frame,
    /// Colour each point from the left image.
    pub cloud_colour: bool,
    /// Sparsify the cloud to 64 lines x this many columns (512 or 1024 usual).
    pub sparsify_width: Option<usize>,
    /// Keep at most this many points (evenly strided).
    pub max_points: Option<usize>,
    /// Cloud range in metres.
    pub max_depth: f32,
}

impl Default for OutputOptions {
    fn default() -> Self {
        OutputOptions {
            depth: true,
            corrected_depth: true,
            points: false,
            depth_format: DepthFormat::Png16,
            cloud_frame: Frame::Lidar,
            cloud_colour: false,
            sparsify_width: None,
            max_points: None,
            max_depth: 80.0,
        }
    }
}

/// Request options (REST: the JSON `options` part).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct Options {
    /// Run GDC when LiDAR is given.
    pub gdc: bool,
    /// GDC settings (`plpp::gdc::GdcOptions`); defaults when absent.
    #[schema(value_type = Object)]
    pub gdc_options: GdcOptions,
    /// Reduce a full scan to the 2- or 4-beam signal before use.
    pub simulate_beams: Option<u32>,
    /// Fraction of LiDAR pixels held out of GDC to measure it, in [0, 0.9].
    pub holdout_fraction: f64,
    pub holdout_seed: u64,
    pub outputs: OutputOptions,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            gdc: true,
            gdc_options: GdcOptions::default(),
            simulate_beams: None,
            holdout_fraction: 0.0,
            holdout_seed: 0,
            outputs: OutputOptions::default(),
        }
    }
}

impl Options {
    /// Checks ranges; errors name the option as `options.<name>`.
    pub fn validate(&self) -> Result<()> {
        if let Some(b) = self.simulate_beams {
            crate::lidar::BeamFilter::preset(b)
                .map_err(|e| Error::invalid("options.simulate_beams", strip(&e)))?;
        }
        if !(0.0..=0.9).contains(&self.holdout_fraction) {
            return Err(Error::invalid(
                "options.holdout_fraction",
                format!("{} is outside [0, 0.9]", self.holdout_fraction),
            ));
        }
        let o = &self.outputs;
        if let Some(w) = o.sparsify_width {
            if w == 0 || w > 8192 {
                return Err(Error::invalid(
                    "options.outputs.sparsify_width",
                    format!("{w}: must be in 1..=8192 (512 or 1024 usual)"),
                ));
            }
        }
        if o.max_points == Some(0) {
            return Err(Error::invalid(
                "options.outputs.max_points",
                "must be at least 1",
            ));
        }
        if !(o.max_depth.is_finite() && o.max_depth > 0.0) {
            return Err(Error::invalid(
                "options.outputs.max_depth",
                format!("{} must be a positive number of metres", o.max_depth),
            ));
        }
        if o.depth_format == DepthFormat::Npy {
            return Err(Error::invalid(
                "options.outputs.depth_format",
                "npy is an input format: use png16 or float32",
            ));
        }
        Ok(())
    }
}

/// The reason of an `Invalid` error, without its field (re-labelled).
fn strip(e: &Error) -> String {
    match e {
        Error::Invalid { reason, .. } => reason.clone(),
        other => other.to_string(),
    }
}

/// `Estimate`: a stereo pair and what to do with it.
#[derive(Clone, Debug)]
pub struct EstimateRequest {
    pub request_id: String,
    pub left: ImageInput,
    pub right: ImageInput,
    pub calib: CalibInput,
    pub lidar: Option<LidarInput>,
    /// A full scan (KITTI `.bin`) to evaluate against.
    pub ground_truth: Option<Vec<u8>>,
    pub options: Options,
}

/// `Correct`: GDC on a depth map the caller brings.
#[derive(Clone, Debug)]
pub struct CorrectRequest {
    pub request_id: String,
    pub depth: DepthInput,
    pub calib: CalibInput,
    pub lidar: LidarInput,
    pub ground_truth: Option<Vec<u8>>,
    /// Optional left image, to colour the cloud.
    pub left: Option<ImageInput>,
    pub options: Options,
}

/// Decodes a scan field, refusing an empty one.
pub fn decode_scan(field: &str, bytes: &[u8]) -> Result<Scan> {
    if bytes.is_empty() {
        return Err(Error::invalid(field, "empty LiDAR scan"));
    }
    crate::kitti::decode_scan(field, bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_parse_with_defaults_and_refuse_unknown_and_out_of_range() {
        let o: Options = serde_json::from_str(r#"{"simulate_beams": 4}"#).unwrap();
        assert_eq!(o.simulate_beams, Some(4));
        assert!(o.gdc && o.outputs.depth);
        o.validate().unwrap();
        assert!(serde_json::from_str::<Options>(r#"{"simulate_beam": 4}"#).is_err());
        for (json, field) in [
            (r#"{"simulate_beams": 3}"#, "options.simulate_beams"),
            (r#"{"holdout_fraction": 1.5}"#, "options.holdout_fraction"),
            (
                r#"{"outputs": {"max_points": 0}}"#,
                "options.outputs.max_points",
            ),
            (
                r#"{"outputs": {"sparsify_width": 0}}"#,
                "options.outputs.sparsify_width",
            ),
            (
                r#"{"outputs": {"max_depth": -1}}"#,
                "options.outputs.max_depth",
            ),
        ] {
            let o: Options = serde_json::from_str(json).unwrap();
            match o.validate() {
                Err(Error::Invalid { field: f, .. }) => assert_eq!(f, field, "{json}"),
                other => panic!("{json}: {other:?}"),
            }
        }
    }

    #[test]
    fn float32_depth_must_match_its_size() {
        let d = DepthInput {
            format: Some(DepthFormat::Float32),
            width: 2,
            height: 1,
            data: [1.5f32, 2.0].iter().flat_map(|v| v.to_le_bytes()).collect(),
        };
        assert_eq!(d.decode("depth").unwrap().data, vec![1.5, 2.0]);
        let huge = DepthInput {
            width: usize::MAX / 2,
            height: usize::MAX / 2,
            ..d.clone()
        };
        assert!(huge
            .decode("depth")
            .unwrap_err()
            .to_string()
            .contains("at most"));
        let raw = ImageInput::Raw {
            width: u32::MAX as usize,
            height: u32::MAX as usize,
            rgb: vec![],
        };
        assert!(matches!(raw.decode("left"), Err(Error::Invalid { .. })));
        let bad = DepthInput { width: 3, ..d };
        let e = bad.decode("depth").unwrap_err().to_string();
        assert!(e.contains("depth") && e.contains("3x1"), "{e}");
    }
}
