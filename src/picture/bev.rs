//! The bird's-eye view: a depth map's cloud seen from above, in the LiDAR
//! frame, forward to the right and left up, shaded by point density, with
//! the landmark points (the sparse LiDAR GDC corrects with) over it. Before
//! GDC the stereo cloud at range sits off the landmarks and is smeared
//! along the rays; after, it lies on them.

use super::canvas::{self, Canvas, FAINT, INK, LABEL};
use super::font;
use crate::camera::Calibration;
use crate::cloud::{depth_to_cloud, Frame};
use crate::depth::DepthMap;

/// Forward range shown (m).
pub(super) const RANGE: f32 = 80.0;
/// Half the lateral extent shown (m).
pub(super) const HALF_WIDTH: f32 = 16.0;
/// Points between these heights (m, LiDAR frame: the sensor at 0, the
/// KITTI road 1.73 m below) are drawn: from 0.3 m above that road up, so
/// the road's dense fan does not hide the cars and walls GDC moves.
pub(super) const HEIGHTS: (f32, f32) = (-1.43, 3.0);
pub(super) const LANDMARK: [u8; 3] = [215, 25, 30];
/// The other sweeps' landmarks.
pub(super) const SWEEP_LANDMARK: [u8; 3] = [30, 110, 200];
/// Left margin (lateral labels) and bottom margin (range labels).
const LEFT: usize = 48;
const BOTTOM: usize = 26;

/// The view's pixel of a LiDAR-frame point, if inside.
struct View {
    x0: usize,
    px_per_m: f32,
    rows: usize,
}

impl View {
    fn new(width: usize) -> Self {
        let px_per_m = (width - LEFT - 12) as f32 / RANGE;
        View {
            x0: LEFT,
            px_per_m,
            rows: (2.0 * HALF_WIDTH * px_per_m).round() as usize,
        }
    }

    fn pixel(&self, p: [f32; 3]) -> Option<(usize, usize)> {
        let (x, y) = (p[0], p[1]);
        if !(0.0..RANGE).contains(&x) || y.abs() >= HALF_WIDTH {
            return None;
        }
        let col = self.x0 + (x * self.px_per_m) as usize;
        let row = ((HALF_WIDTH - y) * self.px_per_m) as usize;
        (row < self.rows).then_some((col, row))
    }
}

/// A panel `width` wide: the cloud of `depth` and the clouds of
/// `landmarks` and `sweep_landmarks` (sparse depth maps of the same
/// image), grid lines every 10 m.
pub(super) fn view(
    width: usize,
    depth: &DepthMap,
    landmarks: &DepthMap,
    sweep_landmarks: Option<&DepthMap>,
    calib: &Calibration,
) -> Canvas {
    let v = View::new(width);
    let mut img = canvas::blank(width, v.rows + BOTTOM);
    let cloud = depth_to_cloud(depth, calib, Frame::Lidar, RANGE);
    let mut count = vec![0u32; width * v.rows];
    for p in cloud
        .xyz
        .iter()
        .filter(|p| (HEIGHTS.0..HEIGHTS.1).contains(&p[2]))
    {
        if let Some((c, r)) = v.pixel(*p) {
            count[r * width + c] += 1;
        }
    }
    for (i, &n) in count.iter().enumerate() {
        if n > 0 {
            // 1 point a light grey, 8 or more near black.
            let dark = 1.0 - (-(n as f32) / 3.0).exp();
            let g = (225.0 - 195.0 * dark) as u8;
            img.put_pixel((i % width) as u32, (i / width) as u32, image::Rgb([g; 3]));
        }
    }
    let label_h = font::height(LABEL);
    let at = |m: f32| (m * v.px_per_m).round() as usize;
    for k in 0..=(RANGE / 10.0) as usize {
        let x = v.x0 + at(10.0 * k as f32);
        for y in (0..v.rows).step_by(4) {
            canvas::fill(&mut img, x, y, 1, 2, FAINT);
        }
        let s = format!("{}", 10 * k);
        canvas::text_centred(&mut img, x, v.rows + 6, &s, LABEL, INK);
    }
    for y_m in [10.0f32, 0.0, -10.0] {
        let y = at(HALF_WIDTH - y_m);
        for x in (v.x0..width).step_by(4) {
            canvas::fill(&mut img, x, y, 2, 1, FAINT);
        }
        let s = format!("{y_m:+}");
        let s = if y_m == 0.0 { "0".to_string() } else { s };
        let sw = font::width(&s, LABEL);
        canvas::text(
            &mut img,
            LEFT.saturating_sub(sw + 6),
            y.saturating_sub(label_h / 2),
            &s,
            LABEL,
            INK,
        );
    }
    // The other sweeps' first, so that the frame's own lie on top.
    let marks = [
        (sweep_landmarks, SWEEP_LANDMARK),
        (Some(landmarks), LANDMARK),
    ];
    for (map, colour) in marks {
        let Some(map) = map else { continue };
        let lm = depth_to_cloud(map, calib, Frame::Lidar, RANGE);
        for p in &lm.xyz {
            if let Some((c, r)) = v.pixel(*p) {
                canvas::fill(
                    &mut img,
                    c.saturating_sub(1),
                    r.saturating_sub(1),
                    3,
                    3,
                    colour,
                );
            }
        }
    }
    // The sensor, at the origin.
    let oy = at(HALF_WIDTH);
    canvas::fill(&mut img, v.x0, oy.saturating_sub(4), 6, 9, INK);
    canvas::frame(&mut img, v.x0, 0, width - v.x0, v.rows, INK);
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_land_where_the_axes_say() {
        let v = View::new(1000);
        let per_m = (1000 - LEFT - 12) as f32 / RANGE;
        // 40 m ahead on the axis: 40 m right of the sensor, half-way down.
        let (c, r) = v.pixel([40.0, 0.0, 0.0]).unwrap();
        assert_eq!(c, LEFT + (40.0 * per_m) as usize);
        assert_eq!(r, (HALF_WIDTH * per_m) as usize);
        // 10 m to the left is up.
        assert!(v.pixel([40.0, 10.0, 0.0]).unwrap().1 < r);
        // Behind, beyond the range or too far aside: not drawn.
        for p in [[-1.0, 0.0, 0.0], [80.5, 0.0, 0.0], [10.0, 16.5, 0.0]] {
            assert!(v.pixel(p).is_none(), "{p:?}");
        }
    }
}
