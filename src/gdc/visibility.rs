//! Landmarks the camera can see. The scanner sits above and behind the
//! left camera, so at the edge of a near object it sees a strip of the
//! background that the camera does not: those points project onto the
//! near object's pixels (or between them), and as landmarks they would
//! pull the near object back. A landmark is dropped when another landmark
//! within a small image window is nearer by more than a relative margin:
//! a near surface that close in the image covers it from the camera.
//! (The evaluation pixels do not change: they are the protocol's.)

use serde::{Deserialize, Serialize};

use crate::depth::DepthMap;

/// The occlusion test's window and margin.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Visibility {
    /// Half-height of the window (rows above and below).
    pub half_rows: usize,
    /// Half-width of the window (columns left and right).
    pub half_cols: usize,
    /// A neighbour occludes a landmark at depth `g` when it is nearer than
    /// `g * (1 - relative)`.
    pub relative: f64,
}

impl Visibility {
    pub fn check(&self) -> std::result::Result<(), String> {
        if self.half_rows > 16 || self.half_cols > 16 {
            return Err(format!(
                "window {}x{} half-sizes must be at most 16 px",
                self.half_rows, self.half_cols
            ));
        }
        if !(self.relative.is_finite() && (0.0..1.0).contains(&self.relative)) {
            return Err(format!("relative {} not in [0, 1)", self.relative));
        }
        Ok(())
    }

    /// `lidar` without the landmarks a nearer landmark occludes, and how
    /// many were dropped.
    pub fn visible(&self, lidar: &DepthMap) -> (DepthMap, usize) {
        let (w, h) = (lidar.width, lidar.height);
        let mut out = lidar.clone();
        let mut dropped = 0;
        for v in 0..h {
            let rows = v.saturating_sub(self.half_rows)..(v + self.half_rows + 1).min(h);
            for u in 0..w {
                let g = lidar.data[v * w + u];
                if !DepthMap::valid(g) {
                    continue;
                }
                let limit = f64::from(g) * (1.0 - self.relative);
                let cols = u.saturating_sub(self.half_cols)..(u + self.half_cols + 1).min(w);
                let occluded = rows.clone().any(|r| {
                    lidar.data[r * w + cols.start..r * w + cols.end]
                        .iter()
                        .any(|&q| DepthMap::valid(q) && f64::from(q) < limit)
                });
                if occluded {
                    out.data[v * w + u] = 0.0;
                    dropped += 1;
                }
            }
        }
        (out, dropped)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_far_point_beside_a_near_one_is_dropped_and_only_it() {
        let mut m = DepthMap::zeros(8, 3);
        // A near object (10 m) on columns 0-2, background (30 m) beyond.
        for u in 0..8 {
            m.data[8 + u] = if u < 3 { 10.0 } else { 30.0 };
        }
        m.data[2 * 8 + 7] = 31.0;
        let vis = Visibility {
            half_rows: 1,
            half_cols: 2,
            relative: 0.1,
        };
        let (out, dropped) = vis.visible(&m);
        // Columns 3 and 4 of the middle row see the near object within 2 px.
        assert_eq!(dropped, 2);
        assert_eq!(out.data[8 + 3], 0.0);
        assert_eq!(out.data[8 + 4], 0.0);
        for u in [0, 1, 2, 5, 6, 7] {
            assert_eq!(out.data[8 + u], m.data[8 + u], "column {u}");
        }
        assert_eq!(out.data[2 * 8 + 7], 31.0);
        // Nothing nearer: nothing dropped.
        let flat = DepthMap::from_vec(4, 1, vec![20.0, 21.0, 20.5, 0.0]).unwrap();
        assert_eq!(vis.visible(&flat).1, 0);
    }
}
