//! A picture of a run a person can look at: the left image, the depth
//! before and after GDC (colour by log depth from 3 to 80 m: near is warm),
//! and bars of the median absolute error (m) per 10 m range before (orange)
//! and after (blue), with their values.

mod font;

use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::rgb::RgbImage;
use crate::stats::RangeStats;

/// A rainbow from dark blue (far) through green and yellow to red (near),
/// for `t` in [0, 1].
fn colour(t: f32) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    let stops: [[f32; 3]; 5] = [
        [0.19, 0.07, 0.23],
        [0.16, 0.55, 0.95],
        [0.30, 0.90, 0.40],
        [0.98, 0.75, 0.15],
        [0.80, 0.10, 0.05],
    ];
    let x = t * (stops.len() - 1) as f32;
    let i = (x.floor() as usize).min(stops.len() - 2);
    let f = x - i as f32;
    let c = |k: usize| ((stops[i][k] * (1.0 - f) + stops[i + 1][k] * f) * 255.0) as u8;
    [c(0), c(1), c(2)]
}

/// Depth as colour: log depth between 3 m (warm) and 80 m; no depth black.
fn depth_image(d: &DepthMap) -> image::RgbImage {
    let (near, far) = (3.0f32.ln(), 80.0f32.ln());
    image::RgbImage::from_fn(d.width as u32, d.height as u32, |u, v| {
        let z = d.get(u as usize, v as usize);
        if DepthMap::valid(z) {
            image::Rgb(colour((far - z.ln()) / (far - near)))
        } else {
            image::Rgb([0, 0, 0])
        }
    })
}

const BEFORE: [u8; 3] = [230, 140, 40];
const AFTER: [u8; 3] = [40, 120, 220];
const INK: [u8; 3] = [30, 30, 30];

/// Bars of the per-range median error, before (orange) and after (blue).
fn chart(width: usize, before: &RangeStats, after: &RangeStats) -> image::RgbImage {
    let height = 320usize;
    let mut img = image::RgbImage::from_pixel(width as u32, height as u32, image::Rgb([250; 3]));
    let bins = before.bins.len().min(after.bins.len());
    let top = before
        .bins
        .iter()
        .chain(&after.bins)
        .filter_map(|b| b.median)
        .fold(0.0f64, f64::max)
        .max(1e-6);
    let (base, plot_h) = (height - 40, height - 90);
    let slot = width / bins.max(1);
    let bar = slot / 3;
    let mut fill = |x0: usize, w: usize, h: usize, rgb: [u8; 3]| {
        for x in x0..(x0 + w).min(width) {
            for y in base.saturating_sub(h)..base {
                img.put_pixel(x as u32, y as u32, image::Rgb(rgb));
            }
        }
    };
    let mut labels = Vec::new();
    for i in 0..bins {
        let x = i * slot + slot / 6;
        for (k, (stats, rgb)) in [(before, BEFORE), (after, AFTER)].into_iter().enumerate() {
            if let Some(m) = stats.bins[i].median {
                let h = (m / top * plot_h as f64) as usize;
                fill(x + k * bar, bar - 2, h, rgb);
                labels.push((x + k * bar, base - h - 14, format!("{m:.2}"), rgb));
            }
        }
        let b = &before.bins[i];
        labels.push((
            i * slot + slot / 3,
            base + 12,
            format!("{}-{}", b.lo, b.hi),
            INK,
        ));
    }
    for x in 0..width {
        img.put_pixel(x as u32, base as u32, image::Rgb(INK));
    }
    for (x, y, text, rgb) in labels {
        let w = font::width(&text, 2);
        font::draw(&mut img, x.saturating_sub(w / 4), y, &text, 2, rgb);
    }
    img
}

/// The picture: left image, depth before, depth after, error bars, stacked.
pub fn render(
    left: &RgbImage,
    before: &DepthMap,
    after: &DepthMap,
    stats_before: &RangeStats,
    stats_after: &RangeStats,
) -> Result<image::RgbImage> {
    let (w, h) = (left.width, left.height);
    if (before.width, before.height) != (w, h) || (after.width, after.height) != (w, h) {
        return Err(Error::invalid(
            "depth",
            format!("the depth maps must be the image's size, {w}x{h}"),
        ));
    }
    let left = image::RgbImage::from_raw(w as u32, h as u32, left.data.clone())
        .ok_or_else(|| Error::invalid("image", "data does not fill width x height x 3"))?;
    let bars = chart(w, stats_before, stats_after);
    let gap = 6usize;
    let total = 3 * (h + gap) + bars.height() as usize;
    let mut out = image::RgbImage::from_pixel(w as u32, total as u32, image::Rgb([250; 3]));
    for (i, part) in [left, depth_image(before), depth_image(after)]
        .iter()
        .enumerate()
    {
        image::imageops::replace(&mut out, part, 0, (i * (h + gap)) as i64);
    }
    image::imageops::replace(&mut out, &bars, 0, (3 * (h + gap)) as i64);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::{range_stats, DEFAULT_EDGES};

    #[test]
    fn stacks_image_depths_and_bars_and_refuses_other_sizes() {
        let left = RgbImage {
            width: 320,
            height: 100,
            data: vec![90; 320 * 100 * 3],
        };
        let truth = DepthMap::from_vec(320, 100, vec![25.0; 320 * 100]).unwrap();
        let before = DepthMap::from_vec(320, 100, vec![27.0; 320 * 100]).unwrap();
        let after = DepthMap::from_vec(320, 100, vec![25.5; 320 * 100]).unwrap();
        let sb = range_stats(&before, &truth, None, &DEFAULT_EDGES).unwrap();
        let sa = range_stats(&after, &truth, None, &DEFAULT_EDGES).unwrap();
        let img = render(&left, &before, &after, &sb, &sa).unwrap();
        assert_eq!((img.width(), img.height()), (320, 3 * 106 + 320));
        // The depth panels are coloured (25 m is neither black nor grey).
        let p = img.get_pixel(10, 106 + 10).0;
        assert!(p != [0, 0, 0] && !(p[0] == p[1] && p[1] == p[2]), "{p:?}");
        // Both bars of the 20-30 m bin are drawn, the "before" one taller.
        let column_height = |rgb: [u8; 3]| {
            (0..320u32)
                .map(|x| {
                    (0..img.height())
                        .filter(|&y| img.get_pixel(x, y).0 == rgb)
                        .count()
                })
                .max()
                .unwrap()
        };
        assert!(column_height(BEFORE) > column_height(AFTER) && column_height(AFTER) > 0);
        let small = DepthMap::zeros(10, 10);
        assert!(render(&left, &small, &after, &sb, &sa).is_err());
    }
}
