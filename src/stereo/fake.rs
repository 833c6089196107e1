//! A deterministic stereo backend for tests and service measurements: no
//! model file, no runtime library, and an output known in closed form.
//!
//! The depth it returns ignores the images' content: pixel `(u, v)` of a
//! `w x h` pair gets the disparity `d(u, v) = D0 + D1 * v / h + D2 * u / w`
//! (pixels) and so the depth `fb / d(u, v)`, clamped to the contract's depth
//! range. A test that knows `fb` can check every pixel exactly. Faults are
//! injectable: a fixed delay per batch (to hold the queue, to test deadlines
//! and overload) and failing batches.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

use super::backend::{BackendDescription, BackendInfo, BatchRun, StereoBackend, StereoOutput};
use super::contract::{ModelInfo, PadConvention};
use crate::depth::DepthMap;
use crate::error::{Error, Result};

/// Disparity at the top-left corner (pixels).
pub const D0: f32 = 8.0;
/// Added disparity from the top row to the bottom row.
pub const D1: f32 = 40.0;
/// Added disparity from the left column to the right column.
pub const D2: f32 = 4.0;

/// The fake's depth at pixel `(u, v)` of a `w x h` image with focal length
/// times baseline `fb` (the rule above, clamped to `[min, max]`).
pub fn depth_at(u: usize, v: usize, w: usize, h: usize, fb: f32, min: f32, max: f32) -> f32 {
    let d = D0 + D1 * v as f32 / h as f32 + D2 * u as f32 / w as f32;
    (fb / d).clamp(min, max)
}

/// How the fake behaves; shared handles let a test change it while a server
/// runs.
#[derive(Clone, Debug, Default)]
pub struct FakeSettings {
    /// Spent at the start of every batch (in steps that check for a stop).
    pub delay: Duration,
    /// While positive, each batch fails and decrements it.
    pub fail_batches: Arc<AtomicUsize>,
    /// Batches run so far (including failed ones).
    pub batches: Arc<AtomicUsize>,
}

/// The fake backend.
pub struct FakeBackend {
    description: BackendDescription,
    settings: FakeSettings,
}

impl FakeBackend {
    /// A fake with a dynamic input shape (any size up to the multiple of 16
    /// above it).
    pub fn new(settings: FakeSettings) -> Self {
        let description = BackendDescription {
            model: ModelInfo {
                contract: 1,
                mode_window: None,
                name: "fake-disparity".into(),
                version: "1".into(),
                kind: "psmnet".into(),
                input_height: 256,
                input_width: 512,
                size_multiple: 16,
                dynamic_shape: true,
                padding: PadConvention { value: [0, 0, 0] },
                depth_min: 1.0,
                depth_max: 80.0,
                weights: "none: disparity from a closed-form rule".into(),
                license: "MIT".into(),
            },
            backend: BackendInfo {
                backend: "fake".into(),
                device: "cpu".into(),
                precision: "fp32".into(),
                model_file: String::new(),
                backend_reason: String::new(),
            },
        };
        FakeBackend {
            description,
            settings,
        }
    }
}

impl StereoBackend for FakeBackend {
    fn description(&self) -> &BackendDescription {
        &self.description
    }

    /// Depth only (a contract-1 model). The delay is spent in steps that
    /// check `stop`, like a real backend that can terminate its run.
    fn run_batch(&mut self, run: BatchRun<'_>) -> Result<Vec<StereoOutput>> {
        self.settings.batches.fetch_add(1, Ordering::AcqRel);
        let until = std::time::Instant::now() + self.settings.delay;
        loop {
            let left = until.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                break;
            }
            if (run.stop)() {
                return Err(super::backend::stopped_run());
            }
            std::thread::sleep(left.min(super::backend::STOP_POLL));
        }
        let failing =
            self.settings
                .fail_batches
                .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| n.checked_sub(1));
        if failing.is_ok() {
            return Err(Error::Model("fake backend: injected batch failure".into()));
        }
        // The size check every backend makes (a fixed-size model refuses
        // larger images), so the fake refuses what a real model would.
        let sizes: Vec<_> = run
            .pairs
            .iter()
            .map(|p| (p.left.width, p.left.height))
            .collect();
        let info = &self.description.model;
        info.padded_size(&sizes)?;
        let (min, max) = (info.depth_min, info.depth_max);
        run.pairs
            .iter()
            .map(|p| {
                let (w, h) = (p.left.width, p.left.height);
                let data = (0..h)
                    .flat_map(|v| (0..w).map(move |u| depth_at(u, v, w, h, p.fb, min, max)))
                    .collect();
                DepthMap::from_vec(w, h, data).map(StereoOutput::depth_only)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rgb::RgbImage;
    use crate::stereo::StereoPair;

    #[test]
    fn depth_follows_the_rule_and_faults_are_injected() {
        let img = RgbImage {
            width: 40,
            height: 20,
            data: vec![0; 40 * 20 * 3],
        };
        let settings = FakeSettings::default();
        settings.fail_batches.store(1, Ordering::Release);
        let mut fake = FakeBackend::new(settings.clone());
        let pair = StereoPair {
            left: &img,
            right: &img,
            fb: 400.0,
        };
        assert!(fake.infer(&[pair]).is_err());
        let out = fake.infer(&[pair, pair]).unwrap();
        assert_eq!(out.len(), 2);
        assert_eq!((out[0].width, out[0].height), (40, 20));
        // d(0, 0) = 8 px -> 50 m; d(20, 10) = 8 + 20 + 2 = 30 px -> 13.33 m.
        assert_eq!(out[0].get(0, 0), 50.0);
        assert!((out[1].get(20, 10) - 400.0 / 30.0).abs() < 1e-5);
        assert_eq!(settings.batches.load(Ordering::Acquire), 2);
    }
}
