//! GDC on one frame, with the frame-level decisions every caller shares:
//! when GDC runs, what it warns of, and what a failure does.

use std::time::{Duration, Instant};

use super::maps::FrameMaps;
use super::rig::{self, RigEstimate, RigSettings};
use super::sweeps::{self, SweepLandmarks};
use super::Warning;
use super::{column_carry, envelope};
use crate::depth::DepthMap;
use crate::error::{Error, Result};
use crate::gdc::{self, Diagnostics, GdcOptions};

/// What a GDC failure that is not the caller's fault does (bad input and
/// a passed deadline are always errors).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OnGdcError {
    /// The frame fails: a relabelled dataset or an evaluation must not mix
    /// corrected and uncorrected frames silently.
    Fail,
    /// The stereo depth is returned uncorrected, with a warning (a
    /// service response still carries the depth).
    KeepStereo,
}

/// A frame after its correction.
#[derive(Clone, Debug, Default)]
pub struct FrameCorrection {
    /// GDC's output, when it ran.
    pub corrected: Option<DepthMap>,
    pub diagnostics: Option<Diagnostics>,
    /// The rig's offset and scale from the frame's landmarks, when enough
    /// of them qualify (reported whether or not it was applied).
    pub rig: Option<RigEstimate>,
    /// What the other sweeps added, when the frame came with some and the
    /// options use them.
    pub sweeps: Option<SweepLandmarks>,
    pub warnings: Vec<Warning>,
    /// Time spent correcting the frame: the rig estimate, the other
    /// sweeps' landmarks, GDC, the elevation bound and the column carry.
    pub elapsed: Duration,
}

impl FrameCorrection {
    /// The depth a frame's outputs are made from: corrected when GDC ran.
    pub fn best<'a>(&'a self, stereo: &'a DepthMap) -> &'a DepthMap {
        self.corrected.as_ref().unwrap_or(stereo)
    }
}

/// Corrects the frame's stereo depth with its landmarks (and, with
/// `opts.sweeps`, its other sweeps'). Without landmarks GDC does not run;
/// with a map that holds none it does not run either, with a warning.
/// `stop()` ends GDC early with `DeadlineExceeded`.
pub fn correct_frame(
    maps: FrameMaps<'_>,
    opts: &GdcOptions,
    on_error: OnGdcError,
    stop: &(dyn Fn() -> bool + Sync),
) -> Result<FrameCorrection> {
    let FrameMaps {
        stereo,
        calib,
        landmarks,
        disparity_std,
        sweeps,
    } = maps;
    let mut out = FrameCorrection::default();
    let Some(landmarks) = landmarks else {
        return Ok(out);
    };
    if landmarks.count_valid() == 0 {
        out.warnings.push(Warning::NoLandmarkInImage);
        return Ok(out);
    }
    let t0 = Instant::now();
    // Before the rig estimate, which reads the maps pixel by pixel.
    gdc::Input {
        stereo,
        calib,
        landmarks,
        disparity_std,
    }
    .check_sizes()?;
    crate::sweep::validate_all(sweeps)?;
    out.rig = rig::estimate(
        stereo,
        landmarks,
        calib.fb(),
        disparity_std,
        &RigSettings::default(),
    );
    let recalibrated = match (&out.rig, opts.self_calibrate) {
        (Some(r), true) => Some(r.apply(stereo, calib.fb())),
        _ => None,
    };
    let stereo = recalibrated.as_ref().unwrap_or(stereo);
    let merged = match &opts.sweeps {
        Some(settings) if !sweeps.is_empty() => {
            let (map, added) = sweeps::merge(landmarks, stereo, calib, sweeps, settings);
            out.sweeps = Some(added);
            Some(map)
        }
        _ => None,
    };
    let bound = opts.extrapolation.or_else(|| {
        merged.as_ref()?;
        opts.sweeps.and_then(|s| s.extrapolation)
    });
    let landmarks = merged.as_ref().unwrap_or(landmarks);
    let input = gdc::Input {
        stereo,
        calib,
        landmarks,
        disparity_std,
    };
    match gdc::correct_input(input, opts, stop) {
        Ok(mut c) => {
            if c.diagnostics.landmarks_used == 0 {
                out.warnings.push(Warning::NoLandmarkInRange);
            }
            if let Some(b) = &bound {
                c.diagnostics.damped_pixels =
                    envelope::bound(stereo, &mut c.depth, landmarks, calib, b);
            }
            if let Some(carry) = &opts.column_carry {
                c.diagnostics.carried_pixels =
                    column_carry::carry(stereo, &mut c.depth, landmarks, calib, carry);
            }
            c.diagnostics.sweep_landmarks = out.sweeps.as_ref().map_or(0, |s| s.added);
            out.diagnostics = Some(c.diagnostics);
            out.corrected = Some(c.depth);
        }
        Err(e @ (Error::Invalid { .. } | Error::DeadlineExceeded(_))) => return Err(e),
        Err(e) if on_error == OnGdcError::Fail => return Err(e),
        Err(e) => {
            tracing::warn!(error = %e, "GDC failed; returning the stereo depth");
            out.warnings.push(Warning::GdcFailed(e.to_string()));
        }
    }
    out.elapsed = t0.elapsed();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Calibration;
    use crate::correction::{evaluation_mask, landmarks, Samples};
    use crate::kitti::parse_object_calib;
    use crate::lidar::{BeamFilter, Scan};
    use crate::synthetic::{disparity_biased, render_frame};

    fn of<'a>(
        stereo: &'a DepthMap,
        calib: &'a Calibration,
        landmarks: Option<&'a DepthMap>,
    ) -> FrameMaps<'a> {
        FrameMaps::new(stereo, calib).with_landmarks(landmarks)
    }

    /// A synthetic frame: biased stereo depth, its calibration, the
    /// 4-beam landmarks and the full scan's reference depth.
    fn frame() -> (DepthMap, Calibration, DepthMap, DepthMap) {
        let f = render_frame(320, 160).unwrap();
        let calib = parse_object_calib("calib", &f.calib).unwrap();
        let stereo = disparity_biased(&f.truth, calib.fb(), 0.5);
        let scan = Scan {
            points: f.scan.clone(),
            dropped_non_finite: 0,
        };
        let size = (stereo.width, stereo.height);
        let sparse = landmarks::landmarks(&scan, Some(&BeamFilter::four_beam()), &calib, size);
        let full = landmarks::project(&scan, &calib, size);
        (stereo, calib, sparse, full)
    }

    #[test]
    fn gdc_runs_only_with_landmarks_in_the_image() {
        let (stereo, calib, sparse, _) = frame();
        let opts = GdcOptions::default();
        let run = |landmarks| {
            correct_frame(
                of(&stereo, &calib, landmarks),
                &opts,
                OnGdcError::Fail,
                &|| false,
            )
            .unwrap()
        };
        let none = run(None);
        assert!(none.corrected.is_none() && none.warnings.is_empty());
        let empty = DepthMap::zeros(stereo.width, stereo.height);
        let skipped = run(Some(&empty));
        assert!(skipped.corrected.is_none());
        assert_eq!(skipped.warnings, [Warning::NoLandmarkInImage]);
        let ran = run(Some(&sparse));
        assert!(ran.warnings.is_empty(), "{:?}", ran.warnings);
        let d = ran.diagnostics.as_ref().unwrap();
        assert!(d.landmarks_used > 0 && d.converged);
        assert_ne!(ran.best(&stereo), &stereo);
        // GDC's own answer, then carried up the columns.
        let mut direct = gdc::correct(&stereo, &calib, &sparse, &opts).unwrap().depth;
        let carry = opts.column_carry.unwrap();
        let carried = column_carry::carry(&stereo, &mut direct, &sparse, &calib, &carry);
        assert_eq!(ran.diagnostics.as_ref().unwrap().carried_pixels, carried);
        assert_eq!(ran.corrected.as_ref(), Some(&direct));
        // Without the carry, exactly GDC's answer.
        let plain = GdcOptions {
            column_carry: None,
            ..opts.clone()
        };
        let bare = correct_frame(
            of(&stereo, &calib, Some(&sparse)),
            &plain,
            OnGdcError::Fail,
            &|| false,
        )
        .unwrap();
        let gdc_only = gdc::correct(&stereo, &calib, &sparse, &plain).unwrap();
        assert_eq!(bare.corrected.as_ref(), Some(&gdc_only.depth));
    }

    #[test]
    fn bad_input_and_a_stop_are_errors_under_either_policy() {
        let (stereo, calib, sparse, _) = frame();
        let bad = GdcOptions {
            k: 0,
            ..GdcOptions::default()
        };
        for policy in [OnGdcError::Fail, OnGdcError::KeepStereo] {
            let e = correct_frame(of(&stereo, &calib, Some(&sparse)), &bad, policy, &|| false);
            assert!(matches!(e, Err(Error::Invalid { .. })), "{e:?}");
            let opts = GdcOptions::default();
            let e = correct_frame(of(&stereo, &calib, Some(&sparse)), &opts, policy, &|| true);
            assert!(matches!(e, Err(Error::DeadlineExceeded(_))), "{e:?}");
        }
    }

    #[test]
    fn a_spread_map_of_another_size_is_refused_naming_it() {
        let (stereo, calib, sparse, _) = frame();
        let small = DepthMap::zeros(stereo.width / 2, stereo.height);
        let f = of(&stereo, &calib, Some(&sparse)).with_disparity_std(Some(&small));
        let e = correct_frame(f, &GdcOptions::default(), OnGdcError::KeepStereo, &|| false);
        assert!(
            matches!(&e, Err(Error::Invalid { field, .. }) if field == "disparity_std"),
            "{e:?}"
        );
    }

    #[test]
    fn the_evaluated_pixels_do_not_depend_on_whether_gdc_ran() {
        let (stereo, calib, sparse, full) = frame();
        let ran = correct_frame(
            of(&stereo, &calib, Some(&sparse)),
            &GdcOptions::default(),
            OnGdcError::Fail,
            &|| false,
        )
        .unwrap();
        let with = Samples::of(&stereo, ran.best(&stereo), Some(&sparse), &full).unwrap();
        let without = Samples::of(&stereo, &stereo, Some(&sparse), &full).unwrap();
        assert_eq!(with.column(0), without.column(0));
        assert_eq!(with.column(2), without.column(2));
        let mask = evaluation_mask(&stereo, Some(&sparse), &full);
        assert_eq!(mask.iter().filter(|m| **m).count(), with.len());
        // No landmark pixel is evaluated; every other pixel with both
        // depths is.
        for i in 0..mask.len() {
            let expect = full.data[i] > 0.0 && stereo.data[i] > 0.0 && sparse.data[i] == 0.0;
            assert_eq!(mask[i], expect, "pixel {i}");
        }
        // GDC lowered the error where it ran.
        let (before, after) = with.stats();
        assert!(after.all.median < before.all.median, "{before:?} {after:?}");
    }
}
