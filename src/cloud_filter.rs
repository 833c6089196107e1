//! Cloud options a detector benefits from, each off by default: which
//! pixels of a depth map make no point. Three tests:
//!
//! * a **height cap**: points higher than `max_height` metres in the LiDAR
//!   frame (z up, the sensor at 0; on KITTI the Velodyne sits 1.73 m above
//!   the road, so 1.0 keeps what is lower than about 2.7 m above the road).
//!   Sky and tree-top artefacts go; nothing a detector looks for is there.
//! * the **model's range**: depths within 1 cm of the ends of the model's
//!   `[depth_min, depth_max]` (its description) are where the network's
//!   output was clamped, not measured (the near-origin artefacts).
//! * **tails**: points smeared between a foreground edge and the
//!   background. With the network's `disparity_std` (model contract 2) a
//!   pixel is a tail when its spread exceeds `max_disparity_std` pixels: a
//!   bimodal disparity distribution, the signature of an edge. Without it,
//!   a pixel is a tail when an 8-neighbour's disparity differs from its own
//!   by more than `tail_disparity_jump` pixels: a depth discontinuity. Both
//!   thresholds are in disparity pixels, the unit stereo noise is uniform
//!   in (a fixed depth jump would cut every far surface).
//!
//! The filter removes pixels from the depth map (sets them to 0) before the
//! cloud is made, so every output cloud (either frame, sparsified or not)
//! obeys it the same way.

use std::borrow::Cow;

use serde::{Deserialize, Serialize};

use crate::camera::Calibration;
use crate::cloud::{depth_to_cloud, Frame};
use crate::depth::DepthMap;
use crate::error::{Error, Result};

/// Slack at the ends of the model's range (m): a clamped depth read back
/// from a 16-bit PNG is within 1/512 m of the clamp.
const RANGE_SLACK: f32 = 0.01;

/// Which points to remove (field names are the options' names).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct CloudFilter {
    /// Remove points higher than this (m, LiDAR frame z).
    pub max_height: Option<f32>,
    /// Remove depths at the ends of the model's depth range.
    pub model_range: bool,
    /// Remove tails at depth discontinuities (by confidence when the
    /// network's disparity spread is there).
    pub tails: bool,
    /// Tails without a spread map: the disparity step (px) to an
    /// 8-neighbour that makes a discontinuity.
    pub tail_disparity_jump: f32,
    /// Tails with a spread map: the largest disparity spread (px) kept.
    pub max_disparity_std: f32,
}

impl Default for CloudFilter {
    fn default() -> Self {
        CloudFilter {
            max_height: None,
            model_range: false,
            tails: false,
            tail_disparity_jump: DEFAULT_TAIL_JUMP,
            max_disparity_std: DEFAULT_MAX_STD,
        }
    }
}

/// Default of `tail_disparity_jump` (px); docs/accuracy.md has its measure.
pub const DEFAULT_TAIL_JUMP: f32 = 2.0;
/// Default of `max_disparity_std` (px); docs/accuracy.md has its measure.
pub const DEFAULT_MAX_STD: f32 = 2.0;

/// What the filter knows of the depth map beyond its pixels.
#[derive(Clone, Copy, Debug, Default)]
pub struct Context<'a> {
    /// The model's `[depth_min, depth_max]`, when a model made the map.
    pub model_range: Option<(f32, f32)>,
    /// The network's disparity spread (px), the map's size.
    pub disparity_std: Option<&'a DepthMap>,
}

/// Pixels each test removed (a pixel two tests remove counts in both).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Removed {
    pub height: usize,
    pub model_range: usize,
    pub tails: usize,
}

impl CloudFilter {
    /// Whether any test is on.
    pub fn is_active(&self) -> bool {
        self.max_height.is_some() || self.model_range || self.tails
    }

    /// Checks values; errors name the field as `{prefix}{name}`.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        let field = |n: &str| format!("{prefix}{n}");
        if let Some(h) = self.max_height {
            if !h.is_finite() {
                return Err(Error::invalid(
                    field("max_height"),
                    format!("{h} must be a finite number of metres"),
                ));
            }
        }
        for (name, v) in [
            ("tail_disparity_jump", self.tail_disparity_jump),
            ("max_disparity_std", self.max_disparity_std),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(
                    field(name),
                    format!("{v} must be a positive number of disparity pixels"),
                ));
            }
        }
        Ok(())
    }

    /// Which pixels make a point (`true`: kept), and what each test
    /// removed. Pixels without a depth are not kept and count nowhere.
    pub fn keep(
        &self,
        depth: &DepthMap,
        calib: &Calibration,
        ctx: &Context<'_>,
    ) -> Result<(Vec<bool>, Removed)> {
        let mut keep: Vec<bool> = depth.data.iter().map(|&z| DepthMap::valid(z)).collect();
        let mut removed = Removed::default();
        if let Some(cap) = self.max_height {
            let cloud = depth_to_cloud(depth, calib, Frame::Lidar, f32::INFINITY);
            for (p, &i) in cloud.xyz.iter().zip(&cloud.pixel) {
                if p[2] > cap {
                    keep[i as usize] = false;
                    removed.height += 1;
                }
            }
        }
        if self.model_range {
            if let Some((lo, hi)) = ctx.model_range {
                for (k, &z) in keep.iter_mut().zip(&depth.data) {
                    if DepthMap::valid(z) && (z <= lo + RANGE_SLACK || z >= hi - RANGE_SLACK) {
                        *k = false;
                        removed.model_range += 1;
                    }
                }
            }
        }
        if self.tails {
            let tails = match ctx.disparity_std {
                Some(std) => self.unconfident(depth, std)?,
                None => discontinuities(depth, calib.fb() as f32, self.tail_disparity_jump),
            };
            for (k, t) in keep.iter_mut().zip(tails) {
                if t {
                    *k = false;
                    removed.tails += 1;
                }
            }
        }
        Ok((keep, removed))
    }

    /// `depth` itself while every test is off, else [`Self::apply`]'s map.
    pub fn filtered<'a>(
        &self,
        depth: &'a DepthMap,
        calib: &Calibration,
        ctx: &Context<'_>,
    ) -> Result<Cow<'a, DepthMap>> {
        if !self.is_active() {
            return Ok(Cow::Borrowed(depth));
        }
        Ok(Cow::Owned(self.apply(depth, calib, ctx)?.0))
    }

    /// `depth` with the removed pixels set to 0 (no depth).
    pub fn apply(
        &self,
        depth: &DepthMap,
        calib: &Calibration,
        ctx: &Context<'_>,
    ) -> Result<(DepthMap, Removed)> {
        let (keep, removed) = self.keep(depth, calib, ctx)?;
        let mut out = depth.clone();
        for (z, k) in out.data.iter_mut().zip(keep) {
            if !k {
                *z = 0.0;
            }
        }
        Ok((out, removed))
    }

    /// Pixels with a depth whose disparity spread is above the threshold
    /// (a spread that is not a number counts as above).
    fn unconfident(&self, depth: &DepthMap, std: &DepthMap) -> Result<Vec<bool>> {
        let size = |d: &DepthMap| (d.width, d.height);
        if size(std) != size(depth) {
            let ((w, h), (dw, dh)) = (size(std), size(depth));
            let why = format!("{w}x{h}: the spread map must be the depth map's size, {dw}x{dh}");
            return Err(Error::invalid("disparity_std", why));
        }
        Ok(depth
            .data
            .iter()
            .zip(&std.data)
            .map(|(&z, &s)| DepthMap::valid(z) && !(s <= self.max_disparity_std))
            .collect())
    }
}

/// Pixels with a depth that have an 8-neighbour with a depth whose
/// disparity (`fb / z`) differs by more than `jump` px.
fn discontinuities(depth: &DepthMap, fb: f32, jump: f32) -> Vec<bool> {
    let (w, h) = (depth.width, depth.height);
    let disp: Vec<f32> = depth
        .data
        .iter()
        .map(|&z| if DepthMap::valid(z) { fb / z } else { f32::NAN })
        .collect();
    let mut out = vec![false; w * h];
    for v in 0..h {
        for u in 0..w {
            let d = disp[v * w + u];
            if d.is_nan() {
                continue;
            }
            'window: for y in v.saturating_sub(1)..(v + 2).min(h) {
                for x in u.saturating_sub(1)..(u + 2).min(w) {
                    // NaN (no depth) compares false: no discontinuity.
                    if (disp[y * w + x] - d).abs() > jump {
                        out[v * w + u] = true;
                        break 'window;
                    }
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::tests::object_calib;

    const W: usize = 200;
    /// The object calibration's height: the bottom rows look below the horizon.
    const H: usize = 375;

    /// A wall at 30 m with a box at 10 m in front of it (columns 80..120,
    /// rows 40..80) and a three-pixel tail at the box's right edge, depths
    /// between the two.
    fn scene() -> DepthMap {
        let mut d = DepthMap::zeros(W, H);
        d.data.fill(30.0);
        for v in 40..80 {
            for u in 80..120 {
                d.data[v * W + u] = 10.0;
            }
            for (k, z) in [15.0, 20.0, 25.0].into_iter().enumerate() {
                d.data[v * W + 120 + k] = z;
            }
        }
        d
    }

    fn removed_pixels(f: &CloudFilter, d: &DepthMap, ctx: &Context<'_>) -> Vec<usize> {
        let (keep, _) = f.keep(d, &object_calib(), ctx).unwrap();
        (0..keep.len())
            .filter(|&i| DepthMap::valid(d.data[i]) && !keep[i])
            .collect()
    }

    #[test]
    fn off_by_default_keeps_every_depth() {
        let f = CloudFilter::default();
        assert!(!f.is_active());
        let mut d = scene();
        d.data[5] = 0.0;
        let (keep, removed) = f.keep(&d, &object_calib(), &Context::default()).unwrap();
        assert_eq!(removed, Removed::default());
        assert_eq!(keep.iter().filter(|k| **k).count(), W * H - 1);
        assert!(!keep[5]);
    }

    #[test]
    fn the_height_cap_removes_exactly_the_points_above_it() {
        let c = object_calib();
        let d = scene();
        let f = CloudFilter {
            max_height: Some(0.5),
            ..CloudFilter::default()
        };
        let (keep, removed) = f.keep(&d, &c, &Context::default()).unwrap();
        let cloud = depth_to_cloud(&d, &c, Frame::Lidar, f32::INFINITY);
        let above: Vec<u32> = cloud
            .xyz
            .iter()
            .zip(&cloud.pixel)
            .filter(|(p, _)| p[2] > 0.5)
            .map(|(_, &i)| i)
            .collect();
        assert!(!above.is_empty() && above.len() < cloud.len());
        assert_eq!(removed.height, above.len());
        assert!(above.iter().all(|&i| !keep[i as usize]));
        // The top rows of the image look up: above the cap; the bottom
        // rows look down at 30 m: below it.
        assert!(!keep[0] && keep[(H - 1) * W]);
    }

    #[test]
    fn the_model_range_removes_the_clamped_ends_only() {
        let mut d = scene();
        d.data[0] = 1.0; // clamped near
        d.data[1] = 1.004; // clamped near, through a 16-bit PNG
        d.data[2] = 400.0; // clamped far
        d.data[3] = 1.5; // measured
        let f = CloudFilter {
            model_range: true,
            ..CloudFilter::default()
        };
        let ctx = Context {
            model_range: Some((1.0, 400.0)),
            ..Context::default()
        };
        assert_eq!(removed_pixels(&f, &d, &ctx), vec![0, 1, 2]);
        // Without a model (a caller's own map) there is no range to apply.
        assert!(removed_pixels(&f, &d, &Context::default()).is_empty());
    }

    #[test]
    fn tails_at_a_discontinuity_go_and_flat_surfaces_stay() {
        let d = scene();
        let f = CloudFilter {
            tails: true,
            ..CloudFilter::default()
        };
        let gone = removed_pixels(&f, &d, &Context::default());
        let at = |u: usize, v: usize| gone.contains(&(v * W + u));
        for v in 40..80 {
            for u in 120..123 {
                assert!(at(u, v), "tail pixel ({u}, {v}) kept");
            }
        }
        // Inside the box and on the wall, away from the edges: kept.
        assert!(!at(100, 60) && !at(20, 20) && !at(160, 300));
        // Only the box's border and the tail go: at most a frame of
        // three pixels around the box region (rows 39..81, cols 79..124).
        assert!(gone.iter().all(|&i| {
            let (u, v) = (i % W, i / W);
            (39..81).contains(&v) && (79..124).contains(&u)
        }));
    }

    #[test]
    fn with_a_spread_map_tails_go_by_confidence() {
        let d = scene();
        let mut std = DepthMap::zeros(W, H);
        std.data.fill(0.5);
        std.data[7] = 3.0;
        std.data[8] = f32::NAN;
        let f = CloudFilter {
            tails: true,
            ..CloudFilter::default()
        };
        let ctx = Context {
            disparity_std: Some(&std),
            ..Context::default()
        };
        // The spread, not the depth jump, decides.
        assert_eq!(removed_pixels(&f, &d, &ctx), vec![7, 8]);
        let small = DepthMap::zeros(W - 1, H);
        let ctx = Context {
            disparity_std: Some(&small),
            ..Context::default()
        };
        assert!(f.keep(&d, &object_calib(), &ctx).is_err());
    }

    #[test]
    fn bad_values_name_their_field() {
        let refused = |edit: fn(&mut CloudFilter), want: &str| {
            let mut f = CloudFilter::default();
            edit(&mut f);
            match f.validate("x.") {
                Err(Error::Invalid { field, .. }) => assert_eq!(field, want),
                other => panic!("{want}: {other:?}"),
            }
        };
        refused(|f| f.max_height = Some(f32::NAN), "x.max_height");
        refused(|f| f.tail_disparity_jump = 0.0, "x.tail_disparity_jump");
        refused(|f| f.max_disparity_std = -1.0, "x.max_disparity_std");
        CloudFilter::default().validate("x.").unwrap();
    }
}
