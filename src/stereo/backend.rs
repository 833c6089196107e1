//! The stereo backend: whatever turns a batch of rectified pairs into depth
//! maps. The service's model thread owns exactly one `Box<dyn
//! StereoBackend>` and calls it from that thread only, so a backend needs
//! `Send` but not `Sync`, and inference may take `&mut self`.
//!
//! Contract of a batch: one output per pair, in order, each map of its
//! pair's size, depth in metres (0 = no depth); the pairs of one batch may
//! differ in size (the backend pads them as its model requires). An error
//! fails the whole batch; the backend must stay usable for the next one.
//!
//! A backend writes two methods, [`StereoBackend::description`] and
//! [`StereoBackend::run_batch`]; every other entry point (`info`,
//! `backend`, `infer`, `infer_until`, `infer_outputs`) is a provided
//! wrapper over those two.
//! Each wrapper calls a required method directly and no other wrapper, so
//! none can recurse, and every entry point sees the same outputs as
//! `run_batch`, confidence maps included.

use super::contract::ModelInfo;
use super::pad::StereoPair;
use crate::depth::DepthMap;
use crate::error::Result;

/// What a backend runs on, for `/v1/model`, `GetModelInfo` and metrics.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct BackendInfo {
    /// `ort`, `fake`, ...
    pub backend: String,
    /// `cpu`, `cuda`, ...
    pub device: String,
    /// `fp32`, `bf16`, ...
    pub precision: String,
    /// The file name of the model file the backend runs: the model asked
    /// for, or its OpenVINO variant (`stereo::variant`).
    pub model_file: String,
    /// Why this backend runs: the flag that asked for it, or what `auto`
    /// weighed (`stereo::select`). Empty until the selection sets it.
    pub backend_reason: String,
}

/// One pair's model outputs, every map of the pair's size (cropped like the
/// depth).
#[derive(Clone, Debug, PartialEq)]
pub struct StereoOutput {
    /// Depth from the soft-argmin (metres, 0 = no depth): what `infer` returns.
    pub depth: DepthMap,
    /// Contract 2 with the mode: depth from the mode-centred disparity (the
    /// soft-argmin within the model's `mode_window` px of the distribution's
    /// peak), metres, clamped like `depth`.
    pub depth_mode: Option<DepthMap>,
    /// Contract 2: the standard deviation of the distribution over
    /// disparities, in pixels of the image (not metres: a map of the same
    /// layout as a depth map).
    pub disparity_std: Option<DepthMap>,
}

impl StereoOutput {
    /// The output of a model without confidence outputs (contract 1).
    pub fn depth_only(depth: DepthMap) -> Self {
        StereoOutput {
            depth,
            depth_mode: None,
            disparity_std: None,
        }
    }

    /// The depth maps alone (what `infer` returns).
    pub fn depths(outputs: Vec<Self>) -> Vec<DepthMap> {
        outputs.into_iter().map(|o| o.depth).collect()
    }

    /// Per-pair outputs from the batch's maps of each output, in the order
    /// of [`ModelInfo::output_names`]: `depth`, then for contract 2
    /// `disparity_std`, then `depth_mode` where the model has it (one map a
    /// pair in each).
    pub fn from_maps(maps: Vec<Vec<DepthMap>>) -> Vec<Self> {
        let mut maps = maps.into_iter();
        let depth = maps.next().unwrap_or_default();
        let mut std = maps.next().map(Vec::into_iter);
        let mut mode = maps.next().map(Vec::into_iter);
        depth
            .into_iter()
            .map(|depth| StereoOutput {
                depth,
                depth_mode: mode.as_mut().and_then(Iterator::next),
                disparity_std: std.as_mut().and_then(Iterator::next),
            })
            .collect()
    }
}

/// What a loaded backend is: the model contract it checked at load and
/// what runs it. A backend builds it once, at load, and never changes it
/// (the service copies it once, when its model thread starts).
#[derive(Clone, Debug, PartialEq)]
pub struct BackendDescription {
    /// The model contract: input size, padding, depth range, provenance.
    pub model: ModelInfo,
    /// Which runtime, device and precision run it.
    pub backend: BackendInfo,
}

/// A stereo depth backend (see the module doc for the contract).
///
/// Implementors write [`Self::description`] and [`Self::run_batch`]
/// only. The provided methods are wrappers for callers and must not be
/// overridden: the trait cannot forbid it, but an override could answer
/// differently from `run_batch` and break the promise that every entry
/// point gives the same maps.
pub trait StereoBackend: Send {
    /// Required: what this backend runs (see [`BackendDescription`]).
    fn description(&self) -> &BackendDescription;

    /// Required: runs one batch with every output the model has. The
    /// confidence maps are `Some` exactly when `info().has_confidence()`
    /// (`depth_mode` when `info().has_mode()`). May give up, with
    /// `DeadlineExceeded` ([`stopped_run`]), once `stop()` turns true
    /// (polled, every [`STOP_POLL`] or so, while the model runs): nobody
    /// waits for the batch any more. A backend that cannot stop a run runs
    /// it to the end.
    fn run_batch(&mut self, run: BatchRun<'_>) -> Result<Vec<StereoOutput>>;

    /// Provided: [`Self::run_batch`] on `pairs` with `stop`.
    fn infer_outputs(
        &mut self,
        pairs: &[StereoPair<'_>],
        stop: Stop<'_>,
    ) -> Result<Vec<StereoOutput>> {
        self.run_batch(BatchRun { pairs, stop })
    }

    /// Provided: the model contract ([`BackendDescription::model`]).
    fn info(&self) -> &ModelInfo {
        &self.description().model
    }

    /// Provided: what runs the model ([`BackendDescription::backend`]).
    fn backend(&self) -> &BackendInfo {
        &self.description().backend
    }

    /// Provided: the depth maps of [`Self::run_batch`], never stopped.
    fn infer(&mut self, pairs: &[StereoPair<'_>]) -> Result<Vec<DepthMap>> {
        let stop = &|| false;
        Ok(StereoOutput::depths(
            self.run_batch(BatchRun { pairs, stop })?,
        ))
    }

    /// Provided: the depth maps of [`Self::run_batch`] with its `stop`.
    fn infer_until(&mut self, pairs: &[StereoPair<'_>], stop: Stop<'_>) -> Result<Vec<DepthMap>> {
        Ok(StereoOutput::depths(
            self.run_batch(BatchRun { pairs, stop })?,
        ))
    }
}

/// Whether the caller has given up on a run: polled by long work (a model
/// run, GDC's stages and CG), which then returns early.
pub type Stop<'a> = &'a (dyn Fn() -> bool + Sync);

/// One batch for [`StereoBackend::run_batch`]: the pairs, and the probe
/// that says nobody waits for them any more.
#[derive(Clone, Copy)]
pub struct BatchRun<'a> {
    pub pairs: &'a [StereoPair<'a>],
    pub stop: Stop<'a>,
}

/// How often a running batch checks whether anyone still waits for it.
pub(crate) const STOP_POLL: std::time::Duration = std::time::Duration::from_millis(20);

/// The error of a run stopped because nobody waits for it.
pub(crate) fn stopped_run() -> crate::error::Error {
    crate::error::Error::DeadlineExceeded(
        "model run stopped: every request of the batch expired or went away".into(),
    )
}

#[cfg(test)]
pub(crate) mod tests {
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Arc;

    use super::*;
    use crate::error::Error;
    use crate::rgb::RgbImage;
    use crate::stereo::contract::PadConvention;

    /// Depth, spread and mode-centred depth the minimal backend fills its
    /// maps with.
    pub(crate) const DEPTH: f32 = 20.0;
    pub(crate) const STD: f32 = 0.75;
    pub(crate) const MODE: f32 = 21.0;

    /// A new backend as its author would write it: the two required
    /// methods and nothing else, with a contract-2 model (spread and mode).
    pub(crate) struct Minimal {
        description: BackendDescription,
        /// Runs of `infer_outputs` so far.
        pub(crate) runs: Arc<AtomicUsize>,
    }

    impl Minimal {
        pub(crate) fn new() -> Self {
            Minimal {
                description: BackendDescription {
                    model: ModelInfo {
                        contract: 2,
                        mode_window: Some(3),
                        name: "minimal".into(),
                        version: "1".into(),
                        kind: "psmnet".into(),
                        input_height: 16,
                        input_width: 32,
                        size_multiple: 16,
                        dynamic_shape: true,
                        padding: PadConvention { value: [0, 0, 0] },
                        depth_min: 1.0,
                        depth_max: 80.0,
                        weights: "none: constant maps".into(),
                        license: "MIT".into(),
                    },
                    backend: BackendInfo {
                        backend: "minimal".into(),
                        device: "cpu".into(),
                        precision: "fp32".into(),
                        model_file: "minimal.onnx".into(),
                        backend_reason: String::new(),
                    },
                },
                runs: Arc::default(),
            }
        }
    }

    impl StereoBackend for Minimal {
        fn description(&self) -> &BackendDescription {
            &self.description
        }

        fn run_batch(&mut self, run: BatchRun<'_>) -> Result<Vec<StereoOutput>> {
            self.runs.fetch_add(1, Ordering::AcqRel);
            if (run.stop)() {
                return Err(stopped_run());
            }
            let map = |p: &StereoPair<'_>, v: f32| {
                DepthMap::from_vec(
                    p.left.width,
                    p.left.height,
                    vec![v; p.left.width * p.left.height],
                )
            };
            run.pairs
                .iter()
                .map(|p| {
                    Ok(StereoOutput {
                        depth: map(p, DEPTH)?,
                        depth_mode: Some(map(p, MODE)?),
                        disparity_std: Some(map(p, STD)?),
                    })
                })
                .collect()
        }
    }

    fn image(width: usize, height: usize) -> RgbImage {
        RgbImage {
            width,
            height,
            data: vec![0; width * height * 3],
        }
    }

    /// Every entry point of `model` against the outputs it must agree with.
    fn check_entry_points(model: &mut dyn StereoBackend, runs: &AtomicUsize) {
        let (a, b) = (image(8, 4), image(6, 3));
        let pairs = [
            StereoPair {
                left: &a,
                right: &a,
                fb: 400.0,
            },
            StereoPair {
                left: &b,
                right: &b,
                fb: 400.0,
            },
        ];
        assert_eq!(model.info().name, "minimal");
        assert!(model.info().has_confidence() && model.info().has_mode());
        assert_eq!(model.backend().model_file, "minimal.onnx");
        let before = runs.load(Ordering::Acquire);
        let outputs = model.infer_outputs(&pairs, &|| false).unwrap();
        assert_eq!(outputs.len(), 2);
        for (out, p) in outputs.iter().zip(&pairs) {
            let size = (p.left.width, p.left.height);
            let std = out.disparity_std.as_ref().expect("the spread map");
            let mode = out.depth_mode.as_ref().expect("the mode-centred depth");
            assert_eq!((std.width, std.height), size);
            assert!(std.data.iter().all(|&v| v == STD));
            assert!(mode.data.iter().all(|&v| v == MODE));
            assert!(out.depth.data.iter().all(|&v| v == DEPTH));
        }
        let depths = StereoOutput::depths(outputs);
        assert_eq!(model.infer(&pairs).unwrap(), depths);
        assert_eq!(model.infer_until(&pairs, &|| false).unwrap(), depths);
        // The stop reaches the backend through the wrapper.
        let stopped = model.infer_until(&pairs, &|| true).unwrap_err();
        assert!(matches!(stopped, Error::DeadlineExceeded(_)), "{stopped}");
        // One run of the required method per call: no wrapper runs twice
        // or calls another wrapper back.
        assert_eq!(runs.load(Ordering::Acquire) - before, 4);
    }

    #[test]
    fn a_backend_with_only_the_required_methods_answers_every_entry_point() {
        let mut model = Minimal::new();
        let runs = model.runs.clone();
        check_entry_points(&mut model, &runs);
        let minimal = Minimal::new();
        let runs = minimal.runs.clone();
        let mut boxed: Box<dyn StereoBackend> = Box::new(minimal);
        check_entry_points(boxed.as_mut(), &runs);
    }
}
