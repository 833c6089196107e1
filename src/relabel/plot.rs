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
pub(crate) fn summary_svg(s: &Summary) -> Result<String> {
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
        .x_desc("LiDAR depth (m); n = evaluated pixels in the bin")
        .y_desc("median absolute error (m)")
        .x_labels(s.before.bins.len() + 1)
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 16))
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
            ("sans-serif", 14),
        )
    }))?;
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .label_font(("sans-serif", 16))
        .background_style(WHITE)
        .border_style(BLACK)
        .draw()?;
    root.present()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stats::StatsAccumulator;

    fn summary(pairs: &[(f32, f32, f32)]) -> Summary {
        let mut before = StatsAccumulator::with_default_edges();
        let mut after = StatsAccumulator::with_default_edges();
        for &(b, a, r) in pairs {
            before.add_pair(b, r);
            after.add_pair(a, r);
        }
        Summary {
            frames: 2,
            frames_with_stats: 2,
            frames_evaluated: 2,
            frames_missing: Vec::new(),
            before: before.finish(),
            after: after.finish(),
            rig: None,
            self_check: None,
        }
    }

    #[test]
    fn the_plot_has_axis_titles_with_units_a_legend_and_the_bin_counts() {
        let mut pairs = vec![(5.5, 5.1, 5.0); 5];
        pairs.extend([(37.0, 36.0, 35.0); 3]);
        let s = summary(&pairs);
        let svg = summary_svg(&s).unwrap();
        for text in [
            "LiDAR depth (m); n = evaluated pixels in the bin",
            "median absolute error (m)",
            "\nstereo\n",
            "\ncorrected (GDC)\n",
            "\nn=5\n",
            "\nn=3\n",
            "\nn=0\n",
            "2 frames (2 evaluated)",
        ] {
            assert!(svg.contains(text), "{text} missing");
        }
        // The same summary, the same bytes.
        assert_eq!(svg, summary_svg(&s).unwrap());
        // Nothing evaluated: said in words, no axes.
        let empty = summary_svg(&summary(&[])).unwrap();
        assert!(empty.contains("no evaluated pixels") && !empty.contains("LiDAR depth"));
    }
}
