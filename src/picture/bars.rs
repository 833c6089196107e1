//! Bars of the per-range median absolute error before (orange) and after
//! (blue) GDC, with their values, a y axis in metres, a legend, and under
//! each bin its range and pixel count.

use super::canvas::{self, Canvas, FAINT, INK, LABEL};
use super::font;
use crate::stats::RangeStats;

pub(super) const BEFORE: [u8; 3] = [230, 140, 40];
pub(super) const AFTER: [u8; 3] = [40, 120, 220];
const HEIGHT: usize = 360;
/// Room at the left for the y axis' labels.
const AXIS: usize = 70;

/// A tick step of about a quarter of `top`: 1, 2 or 5 times a power of 10.
fn tick_step(top: f64) -> f64 {
    let raw = top / 4.0;
    let p = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p)
        .find(|&s| s >= raw)
        .unwrap_or(10.0 * p)
}

/// The legend: a swatch and a name per series, from `x` right.
fn legend(img: &mut Canvas, x: usize, y: usize) {
    let mut x = x;
    for (rgb, name) in [(BEFORE, "before GDC (stereo)"), (AFTER, "after GDC")] {
        canvas::fill(img, x, y, 18, 14, rgb);
        canvas::text(img, x + 24, y, name, LABEL, INK);
        x += 24 + font::width(name, LABEL) + 24;
    }
}

/// The chart, `width` wide.
pub(super) fn chart(width: usize, before: &RangeStats, after: &RangeStats) -> Canvas {
    let mut img = canvas::blank(width, HEIGHT);
    let bins = before.bins.len().min(after.bins.len());
    let top = before.bins[..bins]
        .iter()
        .chain(&after.bins[..bins])
        .filter_map(|b| b.median)
        .fold(0.0f64, f64::max)
        .max(1e-3);
    let step = tick_step(top);
    let top = (top / step).ceil() * step;
    let label_h = font::height(LABEL);
    let (base, plot_top) = (HEIGHT - 3 * label_h - 30, 2 * label_h + 24);
    let plot_h = base - plot_top;
    let y_of = |m: f64| base - ((m / top) * plot_h as f64).round() as usize;
    legend(&mut img, AXIS, 4);
    canvas::text(&mut img, 4, plot_top - label_h - 6, "m", LABEL, INK);
    let mut t = 0.0;
    while t <= top + 1e-9 {
        let y = y_of(t);
        canvas::fill(&mut img, AXIS, y, width - AXIS, 1, FAINT);
        let s = format!("{t:.*}", if step >= 1.0 { 0 } else { 2 });
        let sw = font::width(&s, LABEL);
        canvas::text(
            &mut img,
            AXIS.saturating_sub(sw + 6),
            y - label_h / 2,
            &s,
            LABEL,
            INK,
        );
        t += step;
    }
    let slot = (width - AXIS) / bins.max(1);
    // Two bars fill 4/5 of a slot: wide enough that their values
    // ("0.04" at LABEL scale is 48 px) stand apart on a 1200 px picture.
    let bar = 2 * slot / 5;
    for i in 0..bins {
        let x = AXIS + i * slot + slot / 10;
        for (k, (stats, rgb)) in [(before, BEFORE), (after, AFTER)].into_iter().enumerate() {
            if let Some(m) = stats.bins[i].median {
                let y = y_of(m);
                canvas::fill(&mut img, x + k * bar, y, bar - 2, base - y, rgb);
                let s = format!("{m:.2}");
                canvas::text_centred(
                    &mut img,
                    x + k * bar + bar / 2,
                    y - label_h - 4,
                    &s,
                    LABEL,
                    rgb,
                );
            }
        }
        let b = &before.bins[i];
        let cx = AXIS + i * slot + slot / 2;
        canvas::text_centred(
            &mut img,
            cx,
            base + 6,
            &format!("{}-{}", b.lo, b.hi),
            LABEL,
            INK,
        );
        let n = format!("n={}", b.count);
        canvas::text_centred(&mut img, cx, base + 10 + label_h, &n, LABEL, INK);
    }
    canvas::fill(&mut img, AXIS, base, width - AXIS, 1, INK);
    canvas::fill(&mut img, AXIS, plot_top, 1, base - plot_top, INK);
    let x_label = "LiDAR depth (m); n = pixels in the bin";
    canvas::text_centred(
        &mut img,
        AXIS + (width - AXIS) / 2,
        HEIGHT - label_h - 6,
        x_label,
        LABEL,
        INK,
    );
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_top() {
        for (top, step) in [
            (0.37, 0.1),
            (1.0, 0.5),
            (2.3, 1.0),
            (7.9, 2.0),
            (40.0, 10.0),
        ] {
            assert!(
                (tick_step(top) - step).abs() < 1e-9,
                "{top}: {}",
                tick_step(top)
            );
        }
    }

    #[test]
    fn the_legend_sits_top_left_and_bars_stand_on_the_axis() {
        let mut before = crate::stats::StatsAccumulator::with_default_edges();
        let mut after = crate::stats::StatsAccumulator::with_default_edges();
        for _ in 0..10 {
            before.add_pair(14.0, 15.0); // 1 m off in bin 10-20
            after.add_pair(14.5, 15.0);
        }
        let (b, a) = (before.finish(), after.finish());
        let img = chart(1000, &b, &a);
        assert_eq!((img.width(), img.height()), (1000, HEIGHT as u32));
        // The two swatches of the legend.
        assert_eq!(img.get_pixel(AXIS as u32 + 2, 6).0, BEFORE);
        let second = AXIS + 24 + font::width("before GDC (stereo)", LABEL) + 24;
        assert_eq!(img.get_pixel(second as u32 + 2, 6).0, AFTER);
        // Bin 1's bars: "before" twice as tall as "after" (1 m, 0.5 m).
        let slot = (1000 - AXIS) / 8;
        // A bar's height: its colour's run up from the axis (the value
        // above it, drawn in the same colour, is not part of the run).
        let base = HEIGHT - 3 * font::height(LABEL) - 30;
        let tall = |x: usize, rgb: [u8; 3]| {
            (0..base)
                .rev()
                .take_while(|&y| img.get_pixel(x as u32, y as u32).0 == rgb)
                .count()
        };
        let x = AXIS + slot + slot / 10 + 2;
        let (hb, ha) = (tall(x, BEFORE), tall(x + 2 * slot / 5, AFTER));
        assert!(
            ha > 50 && (hb as f64 / ha as f64 - 2.0).abs() < 0.05,
            "{hb} {ha}"
        );
        // Bin 0 is empty: no bar.
        assert_eq!(tall(AXIS + slot / 10 + 2, BEFORE), 0);
    }
}
