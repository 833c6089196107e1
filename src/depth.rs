//! Depth maps: dense (stereo) or sparse (projected LiDAR), in metres, with
//! 0 meaning "no depth". Readers and writers for the KITTI 16-bit PNG depth
//! format (uint16 = depth * 256) and `.npy` float32.

use std::path::Path;

use crate::error::{Error, Result};

/// A row-major depth map in metres; 0 (or any non-positive or non-finite
/// value) means no depth.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthMap {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl DepthMap {
    /// An empty (all zero) map.
    pub fn zeros(width: usize, height: usize) -> Self {
        DepthMap {
            width,
            height,
            data: vec![0.0; width * height],
        }
    }

    /// Wraps data, checking its length.
    pub fn from_vec(width: usize, height: usize, data: Vec<f32>) -> Result<Self> {
        if data.len() != width * height {
            return Err(Error::invalid(
                "depth",
                format!("{} values do not fill a {width}x{height} map", data.len()),
            ));
        }
        Ok(DepthMap {
            width,
            height,
            data,
        })
    }

    #[inline]
    pub fn get(&self, u: usize, v: usize) -> f32 {
        self.data[v * self.width + u]
    }

    /// Whether a stored value is a usable depth.
    #[inline]
    pub fn valid(d: f32) -> bool {
        d.is_finite() && d > 0.0
    }

    /// An error naming `field` unless this map is `depth`'s size (`what`
    /// says what the map is, for the message).
    pub fn expect_size_of(&self, depth: &DepthMap, field: &str, what: &str) -> Result<()> {
        Error::check_size(
            field,
            (what, (self.width, self.height)),
            ("the depth map", (depth.width, depth.height)),
        )
    }

    /// Number of pixels with a usable depth.
    pub fn count_valid(&self) -> usize {
        self.data.iter().filter(|d| Self::valid(**d)).count()
    }

    /// Encodes as a KITTI 16-bit depth PNG (uint16 = round(depth * 256),
    /// 0 = none; depths beyond 255.99 m saturate).
    pub fn to_png16(&self) -> Result<Vec<u8>> {
        let pixels: Vec<u16> = self
            .data
            .iter()
            .map(|&d| {
                if Self::valid(d) {
                    (d as f64 * 256.0).round().clamp(1.0, 65535.0) as u16
                } else {
                    0
                }
            })
            .collect();
        let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(
            self.width as u32,
            self.height as u32,
            pixels,
        )
        .ok_or_else(|| Error::invalid("depth", "bad dimensions"))?;
        let mut out = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png)
            .map_err(|e| Error::invalid("depth", format!("PNG encoding failed: {e}")))?;
        Ok(out)
    }

    /// Decodes a KITTI 16-bit depth PNG.
    pub fn from_png16(field: &str, bytes: &[u8]) -> Result<Self> {
        let img = image::load_from_memory_with_format(bytes, image::ImageFormat::Png)
            .map_err(|e| Error::invalid(field, format!("not a PNG: {e}")))?;
        let img = match img {
            image::DynamicImage::ImageLuma16(i) => i,
            other => {
                return Err(Error::invalid(
                    field,
                    format!(
                        "expected a 16-bit grey PNG (KITTI depth format), got {:?}",
                        other.color()
                    ),
                ))
            }
        };
        let (w, h) = img.dimensions();
        let data = img
            .into_raw()
            .into_iter()
            .map(|p| p as f32 / 256.0)
            .collect();
        DepthMap::from_vec(w as usize, h as usize, data)
    }

    /// Encodes as `.npy` float32, shape (height, width).
    pub fn to_npy(&self) -> Vec<u8> {
        let header = format!(
            "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, {}), }}",
            self.height, self.width
        );
        // Header padded with spaces so magic + lengths + header + '\n' is a
        // multiple of 64, as the format asks.
        let unpadded = 10 + header.len() + 1;
        let pad = (64 - unpadded % 64) % 64;
        let mut out = Vec::with_capacity(unpadded + pad + self.data.len() * 4);
        out.extend_from_slice(b"\x93NUMPY\x01\x00");
        out.extend_from_slice(&((header.len() + pad + 1) as u16).to_le_bytes());
        out.extend_from_slice(header.as_bytes());
        out.extend(std::iter::repeat_n(b' ', pad));
        out.push(b'\n');
        for v in &self.data {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out
    }

    /// Decodes a 2-D `.npy` array of float32 or float64 (C or Fortran
    /// order). The header is checked against the bytes received before
    /// anything is allocated (see [`crate::npy`]).
    pub fn from_npy(field: &str, bytes: &[u8]) -> Result<Self> {
        let a = crate::npy::parse(field, bytes)?;
        let (h, w) = a.shape;
        DepthMap::from_vec(w, h, a.to_f32_row_major())
    }

    /// Reads `.npy` or 16-bit `.png` by extension.
    pub fn read(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let field = path.display().to_string();
        match extension(path).as_str() {
            "npy" => Self::from_npy(&field, &bytes),
            "png" => Self::from_png16(&field, &bytes),
            other => Err(Error::invalid(
                field,
                format!("unknown depth format {other:?}: use .npy or .png"),
            )),
        }
    }

    /// Writes `.npy` or 16-bit `.png` by extension.
    pub fn write(&self, path: &Path) -> Result<()> {
        let bytes = match extension(path).as_str() {
            "npy" => self.to_npy(),
            "png" => self.to_png16()?,
            other => {
                return Err(Error::invalid(
                    path.display().to_string(),
                    format!("unknown depth format {other:?}: use .npy or .png"),
                ))
            }
        };
        std::fs::write(path, bytes).map_err(|e| Error::io(path, e))
    }
}

pub(crate) fn extension(path: &Path) -> String {
    path.extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> DepthMap {
        DepthMap::from_vec(3, 2, vec![0.0, 1.5, 80.25, 12.3456, f32::NAN, 300.0]).unwrap()
    }

    #[test]
    fn png16_round_trip_quantises_to_1_256() {
        let d = sample();
        let back = DepthMap::from_png16("d", &d.to_png16().unwrap()).unwrap();
        assert_eq!((back.width, back.height), (3, 2));
        assert_eq!(back.data[0], 0.0);
        assert_eq!(back.data[1], 1.5);
        assert_eq!(back.data[2], 80.25);
        assert!((back.data[3] - 12.3456).abs() <= 0.5 / 256.0);
        assert_eq!(back.data[4], 0.0);
        assert_eq!(back.data[5], 65535.0 / 256.0);
    }

    #[test]
    fn npy_round_trip_is_exact() {
        let d = sample();
        let bytes = d.to_npy();
        assert_eq!((bytes.len() - 6 * 4) % 64, 0);
        let back = DepthMap::from_npy("d", &bytes).unwrap();
        assert_eq!(back.width, 3);
        for (a, b) in d.data.iter().zip(&back.data) {
            assert!(a == b || (a.is_nan() && b.is_nan()));
        }
    }

    #[test]
    fn bad_inputs_are_named_errors() {
        let e = DepthMap::from_npy("depth", b"garbage")
            .unwrap_err()
            .to_string();
        assert!(e.contains("depth") && e.contains(".npy"), "{e}");
        let e = DepthMap::from_png16("depth", b"garbage")
            .unwrap_err()
            .to_string();
        assert!(e.contains("depth") && e.contains("PNG"), "{e}");
        let e = DepthMap::from_vec(2, 2, vec![1.0]).unwrap_err().to_string();
        assert!(e.contains("2x2"), "{e}");
    }
}
