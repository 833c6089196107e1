use super::canvas::PAPER;
use super::*;
use crate::camera::tests::object_calib;
use crate::stats::{range_stats, DEFAULT_EDGES};

const W: usize = 400;
const H: usize = 120;

fn map(z: impl Fn(usize, usize) -> f32) -> DepthMap {
    let data = (0..W * H).map(|i| z(i % W, i / W)).collect();
    DepthMap::from_vec(W, H, data).unwrap()
}

/// Pixels of `part` (from column `x0` on) equal to `rgb`.
fn count(part: &Canvas, x0: u32, rgb: [u8; 3]) -> usize {
    part.enumerate_pixels()
        .filter(|(x, _, p)| *x >= x0 && p.0 == rgb)
        .count()
}

/// Distinct colours of `part` from column `x0` on, greys left out.
fn colours(part: &Canvas, x0: u32) -> usize {
    let set: std::collections::HashSet<[u8; 3]> = part
        .enumerate_pixels()
        .filter(|(x, _, p)| *x >= x0 && !(p.0[0] == p.0[1] && p.0[1] == p.0[2]))
        .map(|(_, _, p)| p.0)
        .collect();
    set.len()
}

/// A 25 m scene: the stereo reads 27 m before and 25.5 m after; a scan on
/// every 4th row, landmarks on every 20th.
struct Fixture {
    left: RgbImage,
    before: DepthMap,
    after: DepthMap,
    reference: DepthMap,
    landmarks: DepthMap,
    calib: crate::camera::Calibration,
    stats_before: crate::stats::RangeStats,
    stats_after: crate::stats::RangeStats,
}

impl Fixture {
    fn new() -> Fixture {
        let truth = map(|_, _| 25.0);
        let before = map(|_, _| 27.0);
        let after = map(|_, _| 25.5);
        Fixture {
            left: RgbImage {
                width: W,
                height: H,
                data: vec![90; W * H * 3],
            },
            stats_before: range_stats(&before, &truth, None, &DEFAULT_EDGES).unwrap(),
            stats_after: range_stats(&after, &truth, None, &DEFAULT_EDGES).unwrap(),
            before,
            after,
            reference: map(|_, v| if v % 4 == 0 { 25.0 } else { 0.0 }),
            landmarks: map(|_, v| if v % 20 == 0 { 25.0 } else { 0.0 }),
            calib: object_calib(),
        }
    }

    fn scene(&self) -> Scene<'_> {
        Scene {
            left: &self.left,
            before: &self.before,
            after: &self.after,
            stats_before: &self.stats_before,
            stats_after: &self.stats_after,
            lidar: Some(Lidar {
                calib: &self.calib,
                reference: &self.reference,
                landmarks: &self.landmarks,
                name: "4 LiDAR beams",
                sweep_landmarks: None,
            }),
        }
    }
}

fn part<'a>(all: &'a [Part], name: &str) -> &'a Canvas {
    &all.iter().find(|p| p.0 == name).unwrap().1
}

#[test]
fn every_part_is_there_titled_and_drawn() {
    let f = Fixture::new();
    let scene = f.scene();
    let all = parts(&scene).unwrap();
    let names: Vec<&str> = all.iter().map(|p| p.0).collect();
    assert_eq!(
        names,
        [
            "header",
            "left",
            "depth before",
            "depth after",
            "error before",
            "error after",
            "bars",
            "bev legend",
            "bev before",
            "bev after"
        ]
    );
    let width = (W + GAP + scale::KEY_WIDTH) as u32;
    for (name, p) in &all {
        assert_eq!(p.width(), width, "{name}");
        // Not blank: a title or a body drawn on the paper.
        let drawn = p.pixels().filter(|q| q.0 != PAPER).count();
        assert!(drawn > 500, "{name}: {drawn} pixels drawn");
    }
    let img = render(&scene).unwrap();
    let height: u32 =
        all.iter().map(|p| p.1.height()).sum::<u32>() + (GAP * (all.len() - 1)) as u32;
    assert_eq!((img.width(), img.height()), (width, height));
}

#[test]
fn every_panel_shows_its_key_and_its_values() {
    let f = Fixture::new();
    let all = parts(&f.scene()).unwrap();
    let key_x = (W + GAP) as u32;
    // The depth keys: a rainbow beside each depth panel.
    for name in ["depth before", "depth after"] {
        assert!(colours(part(&all, name), key_x) > 50, "{name}");
    }
    // The error panels: +2 m before, +0.5 m after, at the scan's pixels
    // (not its landmark rows), and the signed key beside them.
    let e = |x: f32| scale::error_colour(x);
    let eb = part(&all, "error before");
    let ea = part(&all, "error after");
    assert!(count(eb, 0, e(2.0)) > W && count(ea, 0, e(0.5)) > W);
    assert_eq!(count(eb, 0, e(0.5)), 0);
    for p in [eb, ea] {
        assert!(count(p, key_x, e(-scale::ERROR_LIMIT)) > 0);
        assert!(count(p, key_x, e(scale::ERROR_LIMIT)) > 0);
    }
    // The bars: the 20-30 m bin's "before" bar the taller.
    let column = |rgb: [u8; 3]| {
        let b = part(&all, "bars");
        (0..b.width())
            .map(|x| {
                (0..b.height())
                    .filter(|&y| b.get_pixel(x, y).0 == rgb)
                    .count()
            })
            .max()
            .unwrap()
    };
    assert!(column(bars::BEFORE) > column(bars::AFTER) && column(bars::AFTER) > 0);
    // The bird's-eye views: cloud points and landmarks both drawn.
    for name in ["bev before", "bev after"] {
        let p = part(&all, name);
        assert!(count(p, 0, bev::LANDMARK) > 20, "{name}");
        let grey = p
            .pixels()
            .filter(|q| q.0[0] == q.0[1] && q.0[1] == q.0[2] && q.0[0] < 225 && q.0[0] > 40)
            .count();
        assert!(grey > 100, "{name}: {grey}");
    }
    // The legend: both swatches, on a line each at this width.
    let legend = part(&all, "bev legend");
    assert_eq!(legend.height() as usize, 2 * canvas::STRIP);
    let swatch = 16 * font::height(canvas::LABEL);
    assert_eq!(count(legend, 0, bev::LANDMARK), swatch);
    assert_eq!(
        legend.get_pixel(6, canvas::STRIP as u32 + 10).0,
        bev::LANDMARK
    );
}

#[test]
fn other_sweeps_landmarks_have_their_own_colour_and_legend_entry() {
    let f = Fixture::new();
    let all = parts(&f.scene()).unwrap();
    assert_eq!(count(part(&all, "bev after"), 0, bev::SWEEP_LANDMARK), 0);
    let swept = map(|_, v| if v % 20 == 10 { 35.0 } else { 0.0 });
    let mut scene = f.scene();
    if let Some(lidar) = scene.lidar.as_mut() {
        lidar.sweep_landmarks = Some(&swept);
    }
    let all = parts(&scene).unwrap();
    let swatch = 16 * font::height(canvas::LABEL);
    assert!(count(part(&all, "bev after"), 0, bev::SWEEP_LANDMARK) > 20);
    assert!(count(part(&all, "bev after"), 0, bev::LANDMARK) > 20);
    assert_eq!(
        count(part(&all, "bev legend"), 0, bev::SWEEP_LANDMARK),
        swatch
    );
    // and the header names them
    assert_eq!(
        landmarks_title(scene.lidar.as_ref()),
        "4 LiDAR beams and other sweeps"
    );
    assert_eq!(landmarks_title(f.scene().lidar.as_ref()), "4 LiDAR beams");
    assert_eq!(landmarks_title(None), "LiDAR");
}

#[test]
fn without_lidar_no_error_panels_and_a_wrong_size_is_named() {
    let f = Fixture::new();
    let bare = Scene {
        lidar: None,
        ..f.scene()
    };
    let names: Vec<&str> = parts(&bare).unwrap().iter().map(|p| p.0).collect();
    assert_eq!(
        names,
        ["header", "left", "depth before", "depth after", "bars"]
    );
    // Maps of another size are refused, naming the map.
    let small = DepthMap::zeros(10, 10);
    let wrong = Scene {
        after: &small,
        ..bare
    };
    match render(&wrong) {
        Err(Error::Invalid { field, .. }) => assert_eq!(field, "corrected"),
        other => panic!("{other:?}"),
    }
}
