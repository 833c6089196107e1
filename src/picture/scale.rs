//! The two colour scales of the picture and their keys: depth (log depth
//! from 3 to 80 m, near warm) and signed error (blue: nearer than the
//! LiDAR, red: farther, clamped at +-`ERROR_LIMIT`).

use super::canvas::{self, Canvas, INK};
use super::font;

/// The depth scale's ends (m): log depth between them fills the rainbow.
pub(super) const NEAR: f32 = 3.0;
pub(super) const FAR: f32 = 80.0;
/// The signed scale's end (m): larger errors take its end colour.
pub(super) const ERROR_LIMIT: f32 = 3.0;
/// Width of a key beside a panel.
pub(super) const KEY_WIDTH: usize = 120;

/// Linear interpolation through evenly spaced colour stops, `t` in [0, 1].
fn through(stops: &[[f32; 3]], t: f32) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    let x = t * (stops.len() - 1) as f32;
    let i = (x.floor() as usize).min(stops.len() - 2);
    let f = x - i as f32;
    let c = |k: usize| ((stops[i][k] * (1.0 - f) + stops[i + 1][k] * f) * 255.0).round() as u8;
    [c(0), c(1), c(2)]
}

/// A rainbow from dark blue (far) through green and yellow to red (near),
/// for `t` in [0, 1].
fn rainbow(t: f32) -> [u8; 3] {
    through(
        &[
            [0.19, 0.07, 0.23],
            [0.16, 0.55, 0.95],
            [0.30, 0.90, 0.40],
            [0.98, 0.75, 0.15],
            [0.80, 0.10, 0.05],
        ],
        t,
    )
}

/// Where depth `z` falls on the depth scale: 0 at `FAR`, 1 at `NEAR`.
fn depth_t(z: f32) -> f32 {
    (FAR.ln() - z.ln()) / (FAR.ln() - NEAR.ln())
}

/// The colour of depth `z` (m, positive).
pub(super) fn depth_colour(z: f32) -> [u8; 3] {
    rainbow(depth_t(z))
}

/// The colour of a signed error `e` (m): blue below zero, near-white at
/// zero, red above.
pub(super) fn error_colour(e: f32) -> [u8; 3] {
    through(
        &[
            [0.13, 0.40, 0.67],
            [0.40, 0.66, 0.81],
            [0.97, 0.97, 0.97],
            [0.94, 0.54, 0.38],
            [0.70, 0.09, 0.17],
        ],
        0.5 + 0.5 * e / ERROR_LIMIT,
    )
}

/// A vertical key `height` high: a colour bar (top: `t` = 0 of `colour_at`'s
/// parameter run from top to bottom) with ticks at `ticks` = (position in
/// [0, 1] from the top, label), a header line above.
fn key(
    height: usize,
    header: &str,
    colour_at: impl Fn(f32) -> [u8; 3],
    ticks: &[(f32, String)],
) -> Canvas {
    let mut img = canvas::blank(KEY_WIDTH, height);
    let (bar_x, bar_w) = (8usize, 22usize);
    let top = font::height(canvas::LABEL) + 10;
    let bottom = height.saturating_sub(8);
    let span = bottom.saturating_sub(top).max(1);
    canvas::text(&mut img, 4, 2, header, canvas::LABEL, INK);
    for y in top..bottom {
        let t = (y - top) as f32 / (span - 1).max(1) as f32;
        canvas::fill(&mut img, bar_x, y, bar_w, 1, colour_at(t));
    }
    canvas::frame(&mut img, bar_x - 1, top - 1, bar_w + 2, span + 2, INK);
    let half = font::height(canvas::LABEL) / 2;
    for (t, label) in ticks {
        let y = top + (t.clamp(0.0, 1.0) * (span - 1) as f32).round() as usize;
        canvas::fill(&mut img, bar_x + bar_w, y, 6, 1, INK);
        let lo = top.saturating_sub(half);
        let ty = y
            .saturating_sub(half)
            .clamp(lo, bottom.saturating_sub(2 * half).max(lo));
        canvas::text(&mut img, bar_x + bar_w + 9, ty, label, canvas::LABEL, INK);
    }
    img
}

/// The depth key: far (80 m) at the top, as in the image.
pub(super) fn depth_key(height: usize) -> Canvas {
    let ticks: Vec<(f32, String)> = [80.0f32, 40.0, 20.0, 10.0, 5.0, 3.0]
        .iter()
        .map(|&z| (depth_t(z), format!("{z} m")))
        .collect();
    key(height, "depth", rainbow, &ticks)
}

/// The signed error key: +`ERROR_LIMIT` (too far) at the top.
pub(super) fn error_key(height: usize) -> Canvas {
    let l = ERROR_LIMIT;
    let ticks: Vec<(f32, String)> = [l, l / 2.0, 0.0, -l / 2.0, -l]
        .iter()
        .map(|&e| {
            let label = if e == 0.0 {
                "0 m".to_string()
            } else {
                format!("{e:+} m")
            };
            (0.5 - 0.5 * e / l, label)
        })
        .collect();
    key(
        height,
        "error",
        |t| error_colour(l * (1.0 - 2.0 * t)),
        &ticks,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scales_run_the_right_way_round() {
        // Near is red, far blue; the scale's ends clamp.
        let near = depth_colour(NEAR);
        let far = depth_colour(FAR);
        assert!(near[0] > near[2] && far[2] > far[0], "{near:?} {far:?}");
        assert_eq!(depth_colour(1.0), near);
        assert_eq!(depth_colour(500.0), far);
        let (neg, zero, pos) = (error_colour(-2.0), error_colour(0.0), error_colour(2.0));
        assert!(neg[2] > neg[0] && pos[0] > pos[2], "{neg:?} {pos:?}");
        assert!(zero.iter().all(|&c| c > 240), "{zero:?}");
        assert_eq!(error_colour(-99.0), error_colour(-ERROR_LIMIT));
    }

    #[test]
    fn known_values_take_known_colours() {
        // The stops x 255, to within rounding: far, the log-middle, near.
        let near = |got: [u8; 3], want: [f32; 3]| {
            let ok = (0..3).all(|k| (got[k] as f32 - want[k] * 255.0).abs() <= 0.51);
            assert!(ok, "{got:?} is not {want:?} x 255");
        };
        near(depth_colour(FAR), [0.19, 0.07, 0.23]);
        near(depth_colour((NEAR * FAR).sqrt()), [0.30, 0.90, 0.40]);
        near(depth_colour(NEAR), [0.80, 0.10, 0.05]);
        near(error_colour(0.0), [0.97, 0.97, 0.97]);
        near(error_colour(ERROR_LIMIT), [0.70, 0.09, 0.17]);
        near(error_colour(-ERROR_LIMIT), [0.13, 0.40, 0.67]);
        // Half-way to the limit: the second stop on each side.
        near(error_colour(ERROR_LIMIT / 2.0), [0.94, 0.54, 0.38]);
        near(error_colour(-ERROR_LIMIT / 2.0), [0.40, 0.66, 0.81]);
    }

    #[test]
    fn the_depth_key_runs_from_far_at_the_top_to_near_at_the_bottom() {
        let k = depth_key(300);
        assert_eq!(k.width() as usize, KEY_WIDTH);
        let top = font::height(canvas::LABEL) + 10;
        let bottom = 300 - 8;
        // The bar's column, first and last rows: the scale's ends.
        assert_eq!(k.get_pixel(10, top as u32).0, depth_colour(FAR));
        assert_eq!(k.get_pixel(10, (bottom - 1) as u32).0, depth_colour(NEAR));
        let e = error_key(300);
        assert_eq!(e.get_pixel(10, top as u32).0, error_colour(ERROR_LIMIT));
        assert_eq!(
            e.get_pixel(10, (bottom - 1) as u32).0,
            error_colour(-ERROR_LIMIT)
        );
    }
}
