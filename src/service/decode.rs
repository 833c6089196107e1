//! Inputs as callers send them (encoded bytes, text, raw pixels), wire-free,
//! and their decoding into library values. Every error names the request
//! field at fault.

use serde::{Deserialize, Serialize};

use super::options::Options;
use crate::camera::{row_major_4x4, Calibration, StructuredCalibration};
use crate::correction::landmarks;
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::lidar::{BeamFilter, Scan};
use crate::rgb::RgbImage;
use crate::sweep::{Sweep, MAX_SWEEPS};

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
    /// Decodes, refusing more than `max_pixels` pixels before anything
    /// the size of the image is allocated.
    pub fn decode(&self, field: &str, max_pixels: usize) -> Result<RgbImage> {
        match self {
            ImageInput::Encoded(b) => {
                check_encoded(field, b, max_pixels)?;
                RgbImage::decode(field, b)
            }
            ImageInput::Raw { width, height, rgb } => {
                check_pixels(field, *width, *height, max_pixels)?;
                RgbImage::from_raw(field, *width, *height, rgb.clone())
            }
        }
    }
}

/// The default of the server's `--max-pixels`: a 4 MP camera (2048 x
/// 2048), twice the 1920 x 1208 of today's automotive cameras and nine
/// times KITTI's 1242 x 375.
pub(crate) const DEFAULT_MAX_PIXELS: usize = 1 << 22;

/// Refuses a `width x height` image of more than `max_pixels` pixels.
pub(crate) fn check_pixels(
    field: &str,
    width: usize,
    height: usize,
    max_pixels: usize,
) -> Result<()> {
    check_dims(field, width, height)?;
    if width * height > max_pixels {
        return Err(Error::invalid(
            field,
            format!(
                "{width}x{height} is {} pixels, over the server's limit of {max_pixels} (--max-pixels)",
                width * height
            ),
        ));
    }
    Ok(())
}

/// Reads only the header of an encoded (PNG, JPEG) image and refuses it
/// when too large. A header that cannot be read is left to the decoder,
/// which names the problem.
fn check_encoded(field: &str, bytes: &[u8], max_pixels: usize) -> Result<()> {
    let reader = image::ImageReader::new(std::io::Cursor::new(bytes)).with_guessed_format();
    if let Ok((w, h)) = reader
        .map_err(|_| ())
        .and_then(|r| r.into_dimensions().map_err(|_| ()))
    {
        check_pixels(field, w as usize, h as usize, max_pixels)?;
    }
    Ok(())
}

/// Largest accepted image side: far above any camera, and small enough
/// that `width * height * 4` cannot overflow.
pub(crate) const MAX_SIDE: usize = 1 << 15;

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
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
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
    /// A map whose format is sniffed from its bytes (PNG16 or `.npy`).
    pub fn sniffed(data: Vec<u8>) -> Self {
        DepthInput {
            format: None,
            width: 0,
            height: 0,
            data,
        }
    }

    /// Decodes, refusing more than `max_pixels` pixels (a PNG before it
    /// is decompressed; `.npy` and float32 data are bounded by the bytes
    /// received).
    pub fn decode(&self, field: &str, max_pixels: usize) -> Result<DepthMap> {
        let map = self.decode_unbounded(field, max_pixels)?;
        check_pixels(field, map.width, map.height, max_pixels)?;
        Ok(map)
    }

    fn decode_unbounded(&self, field: &str, max_pixels: usize) -> Result<DepthMap> {
        let format = self
            .format
            .unwrap_or(if self.data.starts_with(b"\x93NUMPY") {
                DepthFormat::Npy
            } else {
                DepthFormat::Png16
            });
        match format {
            DepthFormat::Png16 => {
                check_encoded(field, &self.data, max_pixels)?;
                DepthMap::from_png16(field, &self.data)
            }
            DepthFormat::Npy => DepthMap::from_npy(field, &self.data),
            DepthFormat::Float32 => {
                check_pixels(field, self.width, self.height, max_pixels)?;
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

/// Another sweep as sent: KITTI `.bin` bytes in the sweep's own LiDAR
/// frame, a row-major 4x4 transform into the request's LiDAR frame, and
/// the time lag (s, positive in the past).
#[derive(Clone, Debug, PartialEq)]
pub struct SweepInput {
    pub points: Vec<u8>,
    pub transform: Vec<f64>,
    pub time_lag: f64,
}

/// The sweeps as library values, beams simulated as for the request's own
/// scan; every error names `sweeps[i]`.
pub(crate) fn decode_sweeps(sweeps: &[SweepInput], options: &Options) -> Result<Vec<Sweep>> {
    if sweeps.len() > MAX_SWEEPS {
        return Err(Error::invalid(
            "sweeps",
            format!("{} sweeps, at most {MAX_SWEEPS}", sweeps.len()),
        ));
    }
    let beams = options.simulate_beams.map(BeamFilter::preset).transpose()?;
    sweeps
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let to_frame = row_major_4x4(&format!("sweeps[{i}].transform"), &s.transform)?;
            let scan = decode_scan(&format!("sweeps[{i}].points"), &s.points)?;
            let scan = match &beams {
                Some(b) => b.apply(&scan),
                None => scan,
            };
            let sweep = Sweep {
                points: scan.points,
                to_frame,
                lag: s.time_lag,
            };
            sweep.validate(i)?;
            Ok(sweep)
        })
        .collect()
}

/// Decodes a scan field, refusing an empty one.
pub(crate) fn decode_scan(field: &str, bytes: &[u8]) -> Result<Scan> {
    if bytes.is_empty() {
        return Err(Error::invalid(field, "empty LiDAR scan"));
    }
    crate::kitti::decode_scan(field, bytes)
}

/// Sparse LiDAR as a depth map of the `w x h` image (after beam
/// simulation, when asked).
pub(crate) fn decode_lidar(
    lidar: &LidarInput,
    calib: &Calibration,
    (w, h): (usize, usize),
    options: &Options,
    warnings: &mut Vec<String>,
) -> Result<DepthMap> {
    match lidar {
        LidarInput::Points(bytes) => {
            let scan = decode_scan("lidar", bytes)?;
            if scan.dropped_non_finite > 0 {
                warnings.push(format!(
                    "lidar: {} points with non-finite coordinates dropped",
                    scan.dropped_non_finite
                ));
            }
            let beams = options.simulate_beams.map(BeamFilter::preset).transpose()?;
            Ok(landmarks::landmarks(&scan, beams.as_ref(), calib, (w, h)))
        }
        LidarInput::SparseDepth(d) => {
            if options.simulate_beams.is_some() {
                return Err(Error::invalid(
                    "options.simulate_beams",
                    "beam simulation needs LiDAR points, not a sparse depth map",
                ));
            }
            let map = d.decode("lidar", w * h)?;
            let sparse = ("sparse depth map", (map.width, map.height));
            Error::check_size("lidar", sparse, ("the image", (w, h)))?;
            Ok(map)
        }
    }
}

/// The stereo network's disparity spread (px) that comes with a given
/// depth map: its size, every value finite and non-negative (0: unknown).
pub(crate) fn decode_disparity_std(
    input: &DepthInput,
    (w, h): (usize, usize),
    max_pixels: usize,
) -> Result<DepthMap> {
    let field = "disparity_std";
    let map = input.decode(field, max_pixels)?;
    let spread = ("spread map", (map.width, map.height));
    Error::check_size(field, spread, ("the depth map", (w, h)))?;
    if let Some(i) = map.data.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
        return Err(Error::invalid(
            field,
            format!(
                "pixel ({}, {}) is {}: spreads are finite and >= 0 px",
                i % w,
                i / w,
                map.data[i]
            ),
        ));
    }
    Ok(map)
}

/// A full ground-truth scan as a depth map of the `w x h` image.
pub(crate) fn decode_ground_truth(
    bytes: &[u8],
    calib: &Calibration,
    (w, h): (usize, usize),
) -> Result<DepthMap> {
    let scan = decode_scan("ground_truth", bytes)?;
    Ok(landmarks::project(&scan, calib, (w, h)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn float32_depth_must_match_its_size() {
        let d = DepthInput {
            format: Some(DepthFormat::Float32),
            width: 2,
            height: 1,
            data: [1.5f32, 2.0].iter().flat_map(|v| v.to_le_bytes()).collect(),
        };
        assert_eq!(
            d.decode("depth", DEFAULT_MAX_PIXELS).unwrap().data,
            vec![1.5, 2.0]
        );
        let huge = DepthInput {
            width: usize::MAX / 2,
            height: usize::MAX / 2,
            ..d.clone()
        };
        assert!(huge
            .decode("depth", DEFAULT_MAX_PIXELS)
            .unwrap_err()
            .to_string()
            .contains("at most"));
        let raw = ImageInput::Raw {
            width: u32::MAX as usize,
            height: u32::MAX as usize,
            rgb: vec![],
        };
        assert!(matches!(
            raw.decode("left", DEFAULT_MAX_PIXELS),
            Err(Error::Invalid { .. })
        ));
        let bad = DepthInput { width: 3, ..d };
        let e = bad
            .decode("depth", DEFAULT_MAX_PIXELS)
            .unwrap_err()
            .to_string();
        assert!(e.contains("depth") && e.contains("3x1"), "{e}");
    }

    #[test]
    fn a_tiny_npy_claiming_a_huge_shape_is_refused_by_the_depth_decoder() {
        let header = "{'descr': '<f4', 'fortran_order': False, 'shape': (200000, 200000), }";
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        b.extend_from_slice(&(header.len() as u16).to_le_bytes());
        b.extend_from_slice(header.as_bytes());
        b.extend_from_slice(&[0; 100]);
        let e = DepthInput::sniffed(b)
            .decode("depth", DEFAULT_MAX_PIXELS)
            .unwrap_err();
        assert!(
            matches!(&e, Error::Invalid { field, .. } if field == "depth"),
            "{e}"
        );
    }
}
