//! Rig self-calibration on real KITTI frames (the 24 reference PSMNet maps,
//! 4-beam landmarks): miscalibrations injected into the stereo disparity
//! (offsets of +-0.3 and +-1 px, focal-baseline scales of +-2%) are
//! recovered from the landmarks, each within 0.05 px and 0.3%.
//!
//! What is recovered is the change against the same frame's estimate
//! before the injection: on unmodified frames the estimate is not zero
//! but the network's own bias at the landmarks (docs/accuracy.md, "Rig
//! self-calibration"), which no injection test can tell from a rig error.

mod support;

use plpp::correction::rig::{estimate, RigSettings};
use plpp::depth::DepthMap;
use plpp::lidar::BeamFilter;
use plpp::protocol::{frame_files, EvalFrame};

/// The stereo depth of a rig whose disparity is `scale * d + offset`.
fn miscalibrated(stereo: &DepthMap, fb: f64, offset: f64, fb_error: f64) -> DepthMap {
    let mut out = stereo.clone();
    for z in &mut out.data {
        if DepthMap::valid(*z) {
            // A focal-baseline product (1 + e) times the one used reads
            // disparities 1 / (1 + e) as large.
            let d = fb / f64::from(*z) / (1.0 + fb_error) + offset;
            *z = if d > 0.0 { (fb / d) as f32 } else { 0.0 };
        }
    }
    out
}

#[test]
fn injected_offsets_and_scales_are_recovered_on_real_frames() {
    let test = "injected_offsets_and_scales_are_recovered_on_real_frames";
    let (Some(kitti), Some(reference)) = (support::kitti(test), support::reference(test)) else {
        return;
    };
    let dataset = plpp::kitti::Dataset::new(kitti.join("odometry"));
    let files = frame_files(&reference.join("psmnet_depth")).unwrap();
    assert!(files.len() >= 20, "{} reference maps", files.len());
    let settings = RigSettings::default();
    let mut worst = (0.0f64, 0.0f64);
    for path in &files {
        let f = EvalFrame::load(&dataset, path, None, &BeamFilter::four_beam(), None).unwrap();
        let fb = f.calib.fb();
        let base = estimate(&f.stereo, &f.sparse, fb, None, &settings)
            .unwrap_or_else(|| panic!("{}: no estimate", f.id));
        assert!(base.points > 500, "{}: {base:?}", f.id);
        // The unmodified frame's estimate, for the record (see the module
        // doc: the network's bias, not asserted).
        eprintln!(
            "{}: offset {:+.3} +- {:.3} px, fb scale {:.4} +- {:.4}, {} of {} landmarks",
            f.id,
            base.offset_px,
            base.offset_sigma_px,
            base.fb_scale,
            base.fb_scale_sigma,
            base.inliers,
            base.points
        );
        for (offset, fb_error) in [
            (0.3, 0.0),
            (-0.3, 0.0),
            (1.0, 0.0),
            (-1.0, 0.0),
            (0.0, 0.02),
            (0.0, -0.02),
            (0.3, 0.02),
            (-1.0, -0.02),
        ] {
            let bad = miscalibrated(&f.stereo, fb, offset, fb_error);
            let e = estimate(&bad, &f.sparse, fb, None, &settings).unwrap();
            // d' = d / (1 + e) + o: the line's offset becomes
            // o_base / (1 + e) + o and its scale k_base / (1 + e).
            let got_offset = e.offset_px - base.offset_px / (1.0 + fb_error);
            let got_scale = e.fb_scale / base.fb_scale - 1.0;
            worst.0 = worst.0.max((got_offset - offset).abs());
            worst.1 = worst.1.max((got_scale - fb_error).abs());
            assert!(
                (got_offset - offset).abs() <= 0.05,
                "{}: offset {offset} fb {fb_error}: recovered {got_offset:.4} px ({e:?}, base {base:?})",
                f.id
            );
            assert!(
                (got_scale - fb_error).abs() <= 0.003,
                "{}: offset {offset} fb {fb_error}: recovered scale {got_scale:+.5} ({e:?}, base {base:?})",
                f.id
            );
        }
    }
    eprintln!(
        "rig self-calibration over {} frames: worst offset error {:.5} px, worst scale error {:.5}",
        files.len(),
        worst.0,
        worst.1
    );
}
