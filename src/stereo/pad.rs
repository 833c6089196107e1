//! Pre-processing (pad a batch of stereo pairs to one size, NCHW uint8) and
//! post-processing (crop each depth map back), exactly as model/README.md
//! and model/plpp_models/kitti.py (`pad_top_right`, `crop_top_right`) do it:
//! the image sits in the bottom-left corner of the padded canvas, rows are
//! added at the top and columns on the right, filled with the model's pad
//! colour. The model masks that colour, so padding does not change depth.

use super::contract::ModelInfo;
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::rgb::{check_pair, RgbImage};

/// One request's input to the model.
#[derive(Clone, Copy, Debug)]
pub struct StereoPair<'a> {
    pub left: &'a RgbImage,
    pub right: &'a RgbImage,
    /// Focal length (px) x baseline (m) at the image resolution.
    pub fb: f32,
}

/// A batch ready for the model: `left`, `right` are `[n,3,height,width]`.
#[derive(Clone, Debug)]
pub struct PaddedBatch {
    pub n: usize,
    pub width: usize,
    pub height: usize,
    pub left: Vec<u8>,
    pub right: Vec<u8>,
    pub fb: Vec<f32>,
    /// Each pair's own `(width, height)`, to crop the outputs back.
    pub sizes: Vec<(usize, usize)>,
}

/// Pads every pair to the batch's common size (see [`ModelInfo::padded_size`]).
pub fn pad_batch(pairs: &[StereoPair<'_>], info: &ModelInfo) -> Result<PaddedBatch> {
    if pairs.is_empty() {
        return Err(Error::invalid("batch", "no stereo pair"));
    }
    for p in pairs {
        check_pair(p.left, p.right)?;
        if !(p.fb.is_finite() && p.fb > 0.0) {
            return Err(Error::invalid(
                "calib",
                format!("focal length x baseline {} must be positive", p.fb),
            ));
        }
    }
    let sizes: Vec<(usize, usize)> = pairs
        .iter()
        .map(|p| (p.left.width, p.left.height))
        .collect();
    let (width, height) = info.padded_size(&sizes)?;
    let plane = width * height;
    let n = pairs.len();
    let mut left = vec![0u8; n * 3 * plane];
    let mut right = vec![0u8; n * 3 * plane];
    for (i, p) in pairs.iter().enumerate() {
        let range = i * 3 * plane..(i + 1) * 3 * plane;
        fill_planes(
            &mut left[range.clone()],
            p.left,
            width,
            height,
            info.padding.value,
        );
        fill_planes(
            &mut right[range],
            p.right,
            width,
            height,
            info.padding.value,
        );
    }
    Ok(PaddedBatch {
        n,
        width,
        height,
        left,
        right,
        fb: pairs.iter().map(|p| p.fb).collect(),
        sizes,
    })
}

/// Writes one image as 3 planes of `width x height`, bottom-left aligned.
fn fill_planes(out: &mut [u8], img: &RgbImage, width: usize, height: usize, pad: [u8; 3]) {
    let plane = width * height;
    let top = height - img.height;
    for c in 0..3 {
        let dst = &mut out[c * plane..(c + 1) * plane];
        dst.fill(pad[c]);
        for v in 0..img.height {
            let row = &mut dst[(top + v) * width..(top + v) * width + img.width];
            let src = &img.data[v * img.width * 3..(v + 1) * img.width * 3];
            for (d, px) in row.iter_mut().zip(src.chunks_exact(3)) {
                *d = px[c];
            }
        }
    }
}

/// Crops the model output `[n,height,width]` back to each pair's own size.
pub fn crop_batch(
    output: &[f32],
    width: usize,
    height: usize,
    sizes: &[(usize, usize)],
) -> Result<Vec<DepthMap>> {
    let plane = width * height;
    if output.len() != sizes.len() * plane {
        return Err(Error::Model(format!(
            "model output has {} values, expected {} x {height} x {width}",
            output.len(),
            sizes.len()
        )));
    }
    sizes
        .iter()
        .enumerate()
        .map(|(i, &(w, h))| {
            let src = &output[i * plane..(i + 1) * plane];
            let top = height - h;
            let mut data = Vec::with_capacity(w * h);
            for v in 0..h {
                data.extend_from_slice(&src[(top + v) * width..(top + v) * width + w]);
            }
            DepthMap::from_vec(w, h, data)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stereo::contract::tests::psmnet_metadata;

    fn info() -> ModelInfo {
        let md = psmnet_metadata();
        ModelInfo::from_metadata("m", |k| md.get(k).cloned()).unwrap()
    }

    fn image(w: usize, h: usize, seed: u8) -> RgbImage {
        let data = (0..w * h * 3)
            .map(|i| (i as u8).wrapping_mul(31).wrapping_add(seed))
            .collect();
        RgbImage::from_raw("left", w, h, data).unwrap()
    }

    #[test]
    fn pads_top_and_right_with_the_pad_colour() {
        let (l, r) = (image(1241, 376, 1), image(1241, 376, 2));
        let b = pad_batch(
            &[StereoPair {
                left: &l,
                right: &r,
                fb: 380.0,
            }],
            &info(),
        )
        .unwrap();
        assert_eq!((b.n, b.width, b.height), (1, 1248, 384));
        let plane = 1248 * 384;
        let at = |buf: &[u8], c: usize, v: usize, u: usize| buf[c * plane + v * 1248 + u];
        // image pixel (u, v) lands at row v + 8 (384 - 376 rows on top), same column
        for &(u, v) in &[(0, 0), (1240, 375), (17, 200)] {
            for c in 0..3 {
                assert_eq!(at(&b.left, c, v + 8, u), l.pixel(u, v)[c]);
                assert_eq!(at(&b.right, c, v + 8, u), r.pixel(u, v)[c]);
            }
        }
        // top rows and right columns are the pad colour
        for c in 0..3 {
            let want = [124, 116, 104][c];
            assert_eq!(at(&b.left, c, 7, 0), want);
            assert_eq!(at(&b.left, c, 0, 1247), want);
            assert_eq!(at(&b.left, c, 383, 1241), want);
        }
    }

    #[test]
    fn batches_different_sizes_and_crops_each_back() {
        let (a, b) = (image(1241, 376, 3), image(1226, 370, 4));
        let pairs = [
            StereoPair {
                left: &a,
                right: &a,
                fb: 380.0,
            },
            StereoPair {
                left: &b,
                right: &b,
                fb: 390.0,
            },
        ];
        let batch = pad_batch(&pairs, &info()).unwrap();
        assert_eq!((batch.n, batch.width, batch.height), (2, 1248, 384));
        assert_eq!(batch.fb, vec![380.0, 390.0]);
        // A fake model output whose value encodes (n, row, col): cropping must
        // return exactly the bottom-left window of each.
        let (w, h) = (batch.width, batch.height);
        let out: Vec<f32> = (0..2 * w * h)
            .map(|i| {
                let (n, rem) = (i / (w * h), i % (w * h));
                (n * 1_000_000 + (rem / w) * 2000 + rem % w) as f32
            })
            .collect();
        let maps = crop_batch(&out, w, h, &batch.sizes).unwrap();
        assert_eq!((maps[1].width, maps[1].height), (1226, 370));
        assert_eq!(maps[0].get(0, 0), (8 * 2000) as f32);
        assert_eq!(
            maps[1].get(1225, 369),
            (1_000_000 + 383 * 2000 + 1225) as f32
        );
        assert!(crop_batch(&out[1..], w, h, &batch.sizes).is_err());
    }

    #[test]
    fn refuses_mismatched_pairs_and_bad_fb() {
        let (a, b) = (image(64, 32, 0), image(60, 32, 0));
        let e = pad_batch(
            &[StereoPair {
                left: &a,
                right: &b,
                fb: 1.0,
            }],
            &info(),
        )
        .unwrap_err();
        assert!(matches!(e, Error::Invalid { .. }), "{e}");
        let e = pad_batch(
            &[StereoPair {
                left: &a,
                right: &a,
                fb: 0.0,
            }],
            &info(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("calib"), "{e}");
    }
}
