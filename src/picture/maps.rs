//! The image-shaped panels: a depth map in colour, and the signed error of
//! a depth map at the evaluated LiDAR pixels over the dimmed left image.

use super::canvas::Canvas;
use super::scale::{depth_colour, error_colour};
use crate::depth::DepthMap;
use crate::rgb::RgbImage;

/// Depth as colour (see `scale`); no depth is black.
pub(super) fn depth_image(d: &DepthMap) -> Canvas {
    Canvas::from_fn(d.width as u32, d.height as u32, |u, v| {
        let z = d.get(u as usize, v as usize);
        image::Rgb(if DepthMap::valid(z) {
            depth_colour(z)
        } else {
            [0, 0, 0]
        })
    })
}

/// The left image in grey at a third of its brightness: a backdrop that
/// every colour of the error scale stands out on.
fn backdrop(left: &RgbImage) -> Canvas {
    Canvas::from_fn(left.width as u32, left.height as u32, |u, v| {
        let [r, g, b] = left.pixel(u as usize, v as usize);
        let grey = (0.299 * r as f32 + 0.587 * g as f32 + 0.114 * b as f32) / 3.0 + 15.0;
        image::Rgb([grey as u8; 3])
    })
}

/// `predicted - reference` at every pixel of `mask` (all of one size),
/// each drawn 1 px wide and 3 px tall: the scan's rows are a few pixels
/// apart, its columns about one.
pub(super) fn error_image(
    left: &RgbImage,
    predicted: &DepthMap,
    reference: &DepthMap,
    mask: &[bool],
) -> Canvas {
    let mut img = backdrop(left);
    let (w, h) = (predicted.width, predicted.height);
    for (i, _) in mask.iter().enumerate().filter(|(_, &m)| m) {
        let (u, v) = (i % w, i / w);
        let rgb = error_colour(predicted.data[i] - reference.data[i]);
        for y in v.saturating_sub(1)..(v + 2).min(h) {
            img.put_pixel(u as u32, y as u32, image::Rgb(rgb));
        }
    }
    img
}
