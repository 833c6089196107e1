//! The reference frames the correction benches time: the 40-frame KITTI
//! odometry set's 24 frames with PSMNet depth maps, 4 beams, and each
//! frame's neighbouring sweeps within `window`. Frames from `PLPP_KITTI` or
//! `../shared/kitti`, depth maps from `PLPP_REFERENCE` or
//! `../shared/reference`.

use std::path::PathBuf;

use plpp::lidar::BeamFilter;
use plpp::protocol::{load_frames, EvalFrame, Source, SweepSource};

/// The median of `v` (the upper one of an even count), NaN when empty.
pub(crate) fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// The frames with their sweeps; `None`, after printing `SKIPPED` and
/// why, when the data is not there.
pub(crate) fn load(window: usize) -> Option<Vec<EvalFrame>> {
    let root = std::env::var("PLPP_KITTI")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from("../shared/kitti"));
    let refs = std::env::var("PLPP_REFERENCE")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from("../shared/reference"));
    let (kitti, sequences) = (root.join("odometry"), root.join("sequences"));
    let depth_dir = refs.join("psmnet_depth");
    if !(kitti.is_dir() && sequences.is_dir() && depth_dir.is_dir()) {
        println!(
            "SKIPPED: {}, {} or {} not found (set PLPP_KITTI / PLPP_REFERENCE)",
            kitti.display(),
            sequences.display(),
            depth_dir.display()
        );
        return None;
    }
    let beams = BeamFilter::four_beam();
    let frames = load_frames(&Source {
        kitti: &kitti,
        depth_dir: &depth_dir,
        std_dir: None,
        beams: &beams,
        sweeps: Some(SweepSource {
            sequences: &sequences,
            window,
        }),
    })
    .expect("the reference frames load");
    Some(frames)
}
