//! `summary.svg`: median absolute error per 10 m bin, the model's depth
//! against the corrected one, on a log axis (stereo error grows with depth
//! squared, so a linear axis would flatten the near bins), each bin
//! labelled with its pixel count. Deterministic: the same summary gives the
//! same bytes.

use plotters::prelude::*;

use super::summary::Summary;
use crate::error::{Error, Result};

const SIZE: (u32, u32) = (900, 520);

fn plot_error<E: std::error::Error + Send + Sync>(e: DrawingAreaErrorKind<E>) -> Error {
    Error::Internal(format!("summary plot: {e}"))
}

/// The plot as SVG text.
pub fn summary_svg(s: &Summary) -> Result<String> {
    let mut svg = String::new();
    draw(s, &mut svg).map_err(plot_error)?;
    Ok(svg)
}

type Drawn = std::result::Result<(), DrawingAreaErrorKind<std::io::Error>>;

fn draw(s: &Summary, svg: &mut String) -> Drawn {
    let root = SVGBackend::with_string(svg, SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let centre = |lo: f64, hi: f64| 0.5 * (lo + hi);
    let series = |after: bool| -> Vec<(f64, f64)> {
        s.before
            .bins
            .iter()
            .zip(&s.after.bins)
            .filter_map(|(b, a)| {
                let m = if after { a.median } else { b.median }?;
                (m > 0.0).then_some((centre(b.lo, b.hi), m))
            })
            .collect()
    };
    let (stereo, corrected) = (series(false), series(true));
    let lo_x = s.before.bins.first().map_or(0.0, |b| b.lo);
    let hi_x = s.before.bins.last().map_or(80.0, |b| b.hi);
    let values = stereo.iter().chain(&corrected).map(|p| p.1);
    let (min_y, max_y) = values.fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    let caption = format!(
        "median |error| per range bin, {} frames ({} evaluated)",
        s.frames_with_stats, s.frames_evaluated
    );
    if !(min_y.is_finite() && max_y > 0.0) {
        root.draw(&Text::new(
            format!("{caption}: no evaluated pixels"),
            (40, 40),
            ("sans-serif", 18),
        ))?;
        return root.present();
    }
    // Room below the lowest point for the pixel counts.
    let (y0, y1) = (min_y / 4.0, max_y * 2.0);
    let mut chart = ChartBuilder::on(&root)
        .caption(caption, ("sans-serif", 20))
        .margin(16)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(lo_x..hi_x, (y0..y1).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("LiDAR depth (m)")
        .y_desc("median absolute error (m)")
        .x_labels(s.before.bins.len() + 1)
        .draw()?;
    let blue = RGBColor(31, 119, 180);
    let orange = RGBColor(255, 127, 14);
    for (points, colour, label) in [
        (&stereo, blue, "stereo"),
        (&corrected, orange, "corrected (GDC)"),
    ] {
        chart
            .draw_series(LineSeries::new(
                points.iter().copied(),
                colour.stroke_width(2),
            ))?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
        chart.draw_series(points.iter().map(|&p| Circle::new(p, 4, colour.filled())))?;
    }
    chart.draw_series(s.before.bins.iter().map(|b| {
        Text::new(
            format!("n={}", b.count),
            (b.lo + 1.0, y0 * 1.3),
            ("sans-serif", 12),
        )
    }))?;
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE)
        .border_style(BLACK)
        .draw()?;
    root.present()
}
