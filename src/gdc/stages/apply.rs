//! The apply stage: every kept pixel gets its node's correction; a pixel
//! with a LiDAR depth that passes the gate gets that depth exactly; a
//! pixel whose corrected depth is not a positive finite number keeps its
//! stereo depth (and is counted). Pixels outside the kept set keep their
//! stereo depth.

use crate::depth::DepthMap;
use crate::gdc::select::{self, Nodes};
use crate::gdc::{Domain, GdcOptions};

/// The corrected map and the number of rejected outputs.
pub(super) fn apply(
    depth: &DepthMap,
    lidar: &DepthMap,
    nodes: &Nodes,
    correction: &[f64],
    domain: Domain,
    opts: &GdcOptions,
) -> (DepthMap, usize) {
    let mut result = depth.clone();
    let mut rejected = 0;
    for &(pixel, node) in &nodes.members {
        let p = pixel as usize;
        let z = depth.data[p] as f64;
        let c = correction[node as usize];
        let new = match domain {
            Domain::Depth => z + c,
            Domain::Inverse => 1.0 / (1.0 / z + c),
        };
        let g = lidar.data[p];
        if DepthMap::valid(g) && select::passes_gate(z, g as f64, opts) {
            result.data[p] = g;
        } else if new.is_finite() && new > 0.0 {
            result.data[p] = new as f32;
        } else {
            rejected += 1;
        }
    }
    (result, rejected)
}
