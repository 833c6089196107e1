//! The self-check's scatter plot: per frame and range bin, the estimated
//! change of the median absolute error against the true one, one colour a
//! bin (20-30, 30-40, 40-50 m), one panel a hold-out. Deterministic: the
//! same report gives the same bytes.

use plotters::prelude::*;

use super::self_check::{SelfCheckReport, BINS};
use crate::error::{Error, Result};

const PANEL: (u32, u32) = (420, 420);
/// The strip under the panels that holds the key.
const KEY_HEIGHT: u32 = 24;

/// The bins drawn, with their colours.
const DRAWN: [(usize, RGBColor); 3] = [
    (2, RGBColor(31, 119, 180)),
    (3, RGBColor(255, 127, 14)),
    (4, RGBColor(44, 160, 44)),
];

/// The plot as SVG text.
pub fn self_check_svg(r: &SelfCheckReport) -> Result<String> {
    let mut svg = String::new();
    draw(r, &mut svg).map_err(|e| Error::Internal(format!("self-check plot: {e}")))?;
    Ok(svg)
}

type Drawn = std::result::Result<(), DrawingAreaErrorKind<std::io::Error>>;

fn draw(r: &SelfCheckReport, svg: &mut String) -> Drawn {
    let n = r.hold_outs.len().max(1) as u32;
    let root =
        SVGBackend::with_string(svg, (PANEL.0 * n, PANEL.1 + KEY_HEIGHT)).into_drawing_area();
    root.fill(&WHITE)?;
    let (panels, key_area) = root.split_vertically(PANEL.1);
    for (h, area) in r.hold_outs.iter().zip(panels.split_evenly((1, n as usize))) {
        // Changes in percent, clamped to the panel so that no point is lost.
        let clamp = |v: f64| (100.0 * v).clamp(-100.0, 100.0);
        let (rho, pairs) = h.rank_correlation_20_50;
        let rho = rho.map_or("-".to_string(), |v| format!("{v:+.2}"));
        let mut chart = ChartBuilder::on(&area)
            .caption(
                format!("{:?}: rank corr. 20-50 m {rho} (n={pairs})", h.hold_out),
                ("sans-serif", 15),
            )
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(48)
            .build_cartesian_2d(-100.0..100.0, -100.0..100.0)?;
        chart
            .configure_mesh()
            .x_desc("true change (%)")
            .y_desc("estimated change (%)")
            .label_style(("sans-serif", 12))
            .draw()?;
        chart.draw_series(LineSeries::new(
            [(-100.0, -100.0), (100.0, 100.0)],
            BLACK.mix(0.3),
        ))?;
        for (bin, colour) in DRAWN {
            chart.draw_series(
                h.pairs
                    .iter()
                    .filter(|p| p.0 == bin)
                    .map(|&(_, t, e)| Circle::new((clamp(t), clamp(e)), 3, colour.filled())),
            )?;
        }
    }
    // The key: one line under the panels.
    let key: String = DRAWN
        .iter()
        .map(|&(bin, _)| format!("{}-{} m", BINS[bin].0, BINS[bin].1))
        .collect::<Vec<_>>()
        .join(", ");
    key_area.draw(&Text::new(
        format!("blue, orange, green: {key}; grey: estimate = truth"),
        (12, 4),
        ("sans-serif", 12),
    ))?;
    root.present()
}

#[cfg(test)]
mod tests {
    use super::super::self_check::{HoldOut, HoldOutReport};
    use super::*;

    #[test]
    fn draws_one_point_per_pair_and_is_deterministic() {
        let report = SelfCheckReport {
            min_points: 20,
            frames: vec![],
            served: vec![],
            hold_outs: vec![HoldOutReport {
                hold_out: HoldOut::InnerBeam,
                rank_correlation: vec![(None, 0); BINS.len()],
                rank_correlation_20_50: (Some(0.5), 3),
                sequences: Vec::new(),
                pairs: vec![(2, -0.1, -0.2), (3, 0.05, 0.1), (4, -0.3, 2.0)],
                drive_pooled_20_50: (None, 0),
                with_band_share_20_50: (None, 0),
            }],
            band_support: vec![(None, 0); BINS.len()],
            band_support_20_50: (None, 0),
        };
        let a = self_check_svg(&report).unwrap();
        assert_eq!(a, self_check_svg(&report).unwrap());
        // three points
        assert_eq!(a.matches("<circle").count(), 3, "{a}");
        assert!(a.contains("20-30 m, 30-40 m, 40-50 m"));
        assert!(a.contains("rank corr. 20-50 m +0.50"));
    }
}
