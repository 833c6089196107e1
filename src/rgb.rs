//! RGB8 images: decoding PNG/JPEG or raw bytes, and the stereo-pair check.

use crate::error::{Error, Result};

/// A row-major interleaved RGB8 image.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbImage {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u8>,
}

impl RgbImage {
    /// Decodes PNG or JPEG bytes (format sniffed from the content).
    pub fn decode(field: &str, bytes: &[u8]) -> Result<Self> {
        if bytes.is_empty() {
            return Err(Error::invalid(field, "empty image"));
        }
        let format = image::guess_format(bytes)
            .map_err(|_| Error::invalid(field, "not a PNG or JPEG image"))?;
        if !matches!(format, image::ImageFormat::Png | image::ImageFormat::Jpeg) {
            return Err(Error::invalid(
                field,
                format!("{format:?} images are not accepted: send PNG or JPEG"),
            ));
        }
        let img = image::load_from_memory_with_format(bytes, format)
            .map_err(|e| Error::invalid(field, format!("cannot decode image: {e}")))?
            .into_rgb8();
        let (w, h) = img.dimensions();
        Ok(RgbImage {
            width: w as usize,
            height: h as usize,
            data: img.into_raw(),
        })
    }

    /// Wraps raw interleaved RGB8 bytes.
    pub fn from_raw(field: &str, width: usize, height: usize, data: Vec<u8>) -> Result<Self> {
        if width == 0 || height == 0 {
            return Err(Error::invalid(field, "width and height must be > 0"));
        }
        if data.len() != width * height * 3 {
            return Err(Error::invalid(
                field,
                format!(
                    "{} bytes of raw RGB8 do not fill {width}x{height}x3 = {}",
                    data.len(),
                    width * height * 3
                ),
            ));
        }
        Ok(RgbImage {
            width,
            height,
            data,
        })
    }

    /// Reads a PNG/JPEG file.
    pub fn read(path: &std::path::Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Self::decode(&path.display().to_string(), &bytes)
    }

    /// Encodes as an 8-bit RGB PNG.
    pub fn to_png(&self) -> Result<Vec<u8>> {
        let img =
            image::RgbImage::from_raw(self.width as u32, self.height as u32, self.data.clone())
                .ok_or_else(|| Error::invalid("image", "data does not fill width x height x 3"))?;
        let mut out = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png)
            .map_err(|e| Error::invalid("image", format!("PNG encoding failed: {e}")))?;
        Ok(out)
    }

    /// The colour of pixel (u, v).
    #[inline]
    pub fn pixel(&self, u: usize, v: usize) -> [u8; 3] {
        let i = 3 * (v * self.width + u);
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }
}

/// Checks that left and right images have the same size.
pub fn check_pair(left: &RgbImage, right: &RgbImage) -> Result<()> {
    if (left.width, left.height) != (right.width, right.height) {
        return Err(Error::invalid(
            "right",
            format!(
                "right image is {}x{} but left is {}x{}: a rectified stereo pair must have one size",
                right.width, right.height, left.width, left.height
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png(w: u32, h: u32) -> Vec<u8> {
        let img = image::RgbImage::from_fn(w, h, |x, y| image::Rgb([x as u8, y as u8, 7]));
        let mut out = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut out), image::ImageFormat::Png)
            .unwrap();
        out
    }

    #[test]
    fn decodes_png_and_jpeg() {
        let a = RgbImage::decode("left", &png(5, 4)).unwrap();
        assert_eq!((a.width, a.height), (5, 4));
        assert_eq!(a.pixel(3, 2), [3, 2, 7]);
        let img = image::RgbImage::from_pixel(8, 8, image::Rgb([100, 150, 200]));
        let mut jpg = Vec::new();
        img.write_to(
            &mut std::io::Cursor::new(&mut jpg),
            image::ImageFormat::Jpeg,
        )
        .unwrap();
        let b = RgbImage::decode("left", &jpg).unwrap();
        assert_eq!((b.width, b.height), (8, 8));
        assert!((b.pixel(4, 4)[0] as i32 - 100).abs() <= 3);
    }

    #[test]
    fn rejects_corrupt_and_mismatched() {
        let e = RgbImage::decode("left", b"not an image")
            .unwrap_err()
            .to_string();
        assert!(e.contains("left"), "{e}");
        let mut p = png(5, 4);
        p.truncate(p.len() / 2);
        let e = RgbImage::decode("right", &p).unwrap_err().to_string();
        assert!(e.contains("right") && e.contains("decode"), "{e}");
        let a = RgbImage::decode("left", &png(5, 4)).unwrap();
        let b = RgbImage::decode("right", &png(6, 4)).unwrap();
        let e = check_pair(&a, &b).unwrap_err().to_string();
        assert!(e.contains("6x4") && e.contains("5x4"), "{e}");
        assert!(RgbImage::from_raw("left", 2, 2, vec![0; 11]).is_err());
    }
}
