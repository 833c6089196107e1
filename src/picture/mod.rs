//! A picture of a run that a person can read without the docs: every panel
//! titled, the depth panels with a colour key in metres (log depth from 3
//! to 80 m: near is warm), and, given the LiDAR, the signed error of the
//! depth before and after GDC at the full scan's evaluated pixels (with its
//! key), the per-range median error bars (legend and pixel counts), and a
//! bird's-eye view of the cloud before and after GDC with the landmark
//! beams over it.

mod bars;
mod bev;
mod canvas;
mod font;
mod maps;
mod scale;

use canvas::{Canvas, INK};

use crate::camera::Calibration;
use crate::correction::evaluation::evaluation_mask;
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::rgb::RgbImage;
use crate::stats::RangeStats;

/// The LiDAR of a frame, for the error panels and the bird's-eye view.
#[derive(Clone, Copy, Debug)]
pub struct Lidar<'a> {
    pub calib: &'a Calibration,
    /// The full scan's depth in the image: what the errors are against.
    pub reference: &'a DepthMap,
    /// The landmarks GDC corrected with (sparse depth in the image).
    pub landmarks: &'a DepthMap,
    /// What the landmarks are, for the titles (e.g. "4 LiDAR beams").
    pub name: &'a str,
    /// The landmarks the frame's other sweeps added (sparse depth in the
    /// image), drawn in a colour of their own; `None` for a single sweep.
    pub sweep_landmarks: Option<&'a DepthMap>,
}

/// What the picture shows; every map the left image's size.
#[derive(Clone, Copy, Debug)]
pub struct Scene<'a> {
    pub left: &'a RgbImage,
    pub before: &'a DepthMap,
    pub after: &'a DepthMap,
    /// Per-range statistics before and after GDC (the bars).
    pub stats_before: &'a RangeStats,
    pub stats_after: &'a RangeStats,
    /// Without it, no error panels and no bird's-eye view.
    pub lidar: Option<Lidar<'a>>,
}

/// Pixels between a panel and its key, and between parts.
const GAP: usize = 6;

fn check_size(field: &str, d: &DepthMap, (w, h): (usize, usize)) -> Result<()> {
    if (d.width, d.height) != (w, h) {
        return Err(Error::invalid(
            field,
            format!(
                "{}x{}: the maps must be the image's size, {w}x{h}",
                d.width, d.height
            ),
        ));
    }
    Ok(())
}

/// A titled panel with a key (or blank room for one) at its right.
fn panel(width: usize, title: &str, body: Canvas, key: Option<Canvas>) -> Canvas {
    let key = key.unwrap_or_else(|| canvas::blank(scale::KEY_WIDTH, 1));
    canvas::stack(
        width,
        0,
        &[
            canvas::title_strip(width, title),
            canvas::row(GAP, &[body, key]),
        ],
    )
}

/// The legend of the bird's-eye views: one line, or a line an entry when
/// the two do not fit side by side.
fn bev_legend(width: usize, name: &str, sweeps: bool) -> Canvas {
    let mut entries = vec![
        (
            [90, 90, 90],
            "bird's-eye views: points above the road (darker: denser)".to_string(),
        ),
        (bev::LANDMARK, format!("the {name} GDC corrects with")),
    ];
    if sweeps {
        entries.push((
            bev::SWEEP_LANDMARK,
            "the other sweeps' landmarks (moved in with the poses)".to_string(),
        ));
    }
    let room = |label: &String| 22 + font::width(label, canvas::LABEL) + 30;
    let one_line = 4 + entries.iter().map(|(_, l)| room(l)).sum::<usize>() <= width;
    let lines = if one_line { 1 } else { entries.len() };
    let mut img = canvas::blank(width, lines * canvas::STRIP);
    let (mut x, mut y) = (4, (canvas::STRIP - font::height(canvas::LABEL)) / 2);
    for (rgb, label) in &entries {
        canvas::fill(&mut img, x, y, 16, font::height(canvas::LABEL), *rgb);
        canvas::text(&mut img, x + 22, y, label, canvas::LABEL, INK);
        if one_line {
            x += room(label);
        } else {
            y += canvas::STRIP;
        }
    }
    img
}

/// A part of the picture: what it shows, and its pixels.
pub(super) type Part = (&'static str, Canvas);

/// The picture's parts, top to bottom: a header, the left image, the depth
/// before and after GDC, (with the LiDAR) the error before and after, the
/// error bars, (with the LiDAR) the bird's-eye views and their legend.
fn parts(s: &Scene<'_>) -> Result<Vec<Part>> {
    let size = (s.left.width, s.left.height);
    check_size("depth", s.before, size)?;
    check_size("corrected", s.after, size)?;
    if let Some(l) = &s.lidar {
        check_size("lidar", l.reference, size)?;
        check_size("landmarks", l.landmarks, size)?;
        if let Some(m) = l.sweep_landmarks {
            check_size("sweep_landmarks", m, size)?;
        }
    }
    let left = Canvas::from_raw(size.0 as u32, size.1 as u32, s.left.data.clone())
        .ok_or_else(|| Error::invalid("image", "data does not fill width x height x 3"))?;
    let width = size.0 + GAP + scale::KEY_WIDTH;
    let h = size.1;
    let landmarks = landmarks_title(s.lidar.as_ref());
    let mut parts = vec![
        ("header", header(width, &landmarks)),
        ("left", panel(width, "left camera image", left, None)),
        (
            "depth before",
            panel(
                width,
                "depth before GDC (the stereo model's), m; black: no depth",
                maps::depth_image(s.before),
                Some(scale::depth_key(h)),
            ),
        ),
        (
            "depth after",
            panel(
                width,
                &format!("depth after GDC (corrected with the {landmarks}), m"),
                maps::depth_image(s.after),
                Some(scale::depth_key(h)),
            ),
        ),
    ];
    if let Some(l) = &s.lidar {
        let mask = evaluation_mask(s.before, Some(l.landmarks), l.reference);
        for (name, when, d) in [
            ("error before", "before", s.before),
            ("error after", "after", s.after),
        ] {
            let title = format!(
                "error {when} GDC, depth - LiDAR at the scan's other pixels: blue nearer, red farther"
            );
            let body = maps::error_image(s.left, d, l.reference, &mask);
            parts.push((name, panel(width, &title, body, Some(scale::error_key(h)))));
        }
    }
    let bars_title = "median absolute depth error per range bin, before and after GDC";
    parts.push((
        "bars",
        canvas::stack(
            width,
            0,
            &[
                canvas::title_strip(width, bars_title),
                bars::chart(width, s.stats_before, s.stats_after),
            ],
        ),
    ));
    if let Some(l) = &s.lidar {
        parts.push((
            "bev legend",
            bev_legend(width, l.name, l.sweep_landmarks.is_some()),
        ));
        for (name, when, d) in [
            ("bev before", "before", s.before),
            ("bev after", "after", s.after),
        ] {
            let title = format!(
                "bird's-eye view {when} GDC, LiDAR frame (m): forward to the right, left up"
            );
            let body = bev::view(width, d, l.landmarks, l.sweep_landmarks, l.calib);
            parts.push((
                name,
                canvas::stack(width, 0, &[canvas::title_strip(width, &title), body]),
            ));
        }
    }
    Ok(parts)
}

/// The picture: [`parts`] stacked.
pub fn render(s: &Scene<'_>) -> Result<image::RgbImage> {
    let parts: Vec<Canvas> = parts(s)?.into_iter().map(|(_, c)| c).collect();
    let width = parts.first().map_or(0, |p| p.width() as usize);
    Ok(canvas::stack(width, GAP, &parts))
}

/// The picture's first line.
/// What the header says GDC corrected with: the landmarks' name, and the
/// other sweeps when they added landmarks.
fn landmarks_title(lidar: Option<&Lidar<'_>>) -> String {
    match lidar {
        None => "LiDAR".to_string(),
        Some(l) if l.sweep_landmarks.is_some() => format!("{} and other sweeps", l.name),
        Some(l) => l.name.to_string(),
    }
}

fn header(width: usize, landmarks: &str) -> Canvas {
    let mut img = canvas::blank(width, 40);
    canvas::fill(&mut img, 0, 38, width, 2, INK);
    let t = format!("plpp: stereo depth, corrected by GDC with the {landmarks}");
    canvas::text(&mut img, 4, 8, &t, 3, INK);
    img
}

#[cfg(test)]
mod tests;
