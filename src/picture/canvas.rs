//! Drawing on an RGB image: rectangles, lines, text and title strips,
//! every call clipped to the image.

use super::font;

pub(super) type Canvas = image::RgbImage;

pub(super) const PAPER: [u8; 3] = [250, 250, 250];
pub(super) const INK: [u8; 3] = [30, 30, 30];
pub(super) const FAINT: [u8; 3] = [200, 200, 200];

/// Text scale of titles and of labels.
pub(super) const TITLE: usize = 2;
pub(super) const LABEL: usize = 2;
/// Height of a panel's title strip.
pub(super) const STRIP: usize = 26;

pub(super) fn blank(width: usize, height: usize) -> Canvas {
    Canvas::from_pixel(width as u32, height as u32, image::Rgb(PAPER))
}

/// Fills `[x, x + w) x [y, y + h)`.
pub(super) fn fill(img: &mut Canvas, x: usize, y: usize, w: usize, h: usize, rgb: [u8; 3]) {
    let (iw, ih) = (img.width() as usize, img.height() as usize);
    for yy in y.min(ih)..(y + h).min(ih) {
        for xx in x.min(iw)..(x + w).min(iw) {
            img.put_pixel(xx as u32, yy as u32, image::Rgb(rgb));
        }
    }
}

/// A box outline one pixel wide.
pub(super) fn frame(img: &mut Canvas, x: usize, y: usize, w: usize, h: usize, rgb: [u8; 3]) {
    fill(img, x, y, w, 1, rgb);
    fill(img, x, y + h.saturating_sub(1), w, 1, rgb);
    fill(img, x, y, 1, h, rgb);
    fill(img, x + w.saturating_sub(1), y, 1, h, rgb);
}

/// Text with its top-left corner at (x, y). Every text the picture draws
/// passes here, so a debug build (the tests) checks that the font has its
/// glyphs.
pub(super) fn text(img: &mut Canvas, x: usize, y: usize, s: &str, scale: usize, rgb: [u8; 3]) {
    debug_assert!(font::covers(s), "the font lacks a glyph of {s:?}");
    font::draw(img, x, y, s, scale, rgb);
}

/// Text centred on `cx`, top at `y`.
pub(super) fn text_centred(
    img: &mut Canvas,
    cx: usize,
    y: usize,
    s: &str,
    scale: usize,
    rgb: [u8; 3],
) {
    let w = font::width(s, scale).saturating_sub(scale);
    text(img, cx.saturating_sub(w / 2), y, s, scale, rgb);
}

/// A panel's title strip, `width` wide, `STRIP` high.
pub(super) fn title_strip(width: usize, title: &str) -> Canvas {
    let mut img = blank(width, STRIP);
    let y = (STRIP - font::height(TITLE)) / 2;
    text(&mut img, 4, y, title, TITLE, INK);
    img
}

/// Stacks `parts` top to bottom, `gap` pixels apart, left-aligned on a
/// page `width` wide.
pub(super) fn stack(width: usize, gap: usize, parts: &[Canvas]) -> Canvas {
    let height = parts
        .iter()
        .map(|p| p.height() as usize + gap)
        .sum::<usize>();
    let mut out = blank(width, height.saturating_sub(gap));
    let mut y = 0usize;
    for p in parts {
        image::imageops::replace(&mut out, p, 0, y as i64);
        y += p.height() as usize + gap;
    }
    out
}

/// Places `parts` left to right, `gap` pixels apart, top-aligned.
pub(super) fn row(gap: usize, parts: &[Canvas]) -> Canvas {
    let width = parts
        .iter()
        .map(|p| p.width() as usize + gap)
        .sum::<usize>();
    let height = parts.iter().map(|p| p.height() as usize).max().unwrap_or(0);
    let mut out = blank(width.saturating_sub(gap), height);
    let mut x = 0usize;
    for p in parts {
        image::imageops::replace(&mut out, p, x as i64, 0);
        x += p.width() as usize + gap;
    }
    out
}
