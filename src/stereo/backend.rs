//! The stereo backend: whatever turns a batch of rectified pairs into depth
//! maps. The service's model thread owns exactly one `Box<dyn
//! StereoBackend>` and calls it from that thread only, so a backend needs
//! `Send` but not `Sync`, and `infer` may take `&mut self`.
//!
//! Contract of `infer`: one depth map per pair, in order, each of its
//! pair's size, in metres (0 = no depth); the pairs of one batch may differ
//! in size (the backend pads them as its model requires). An error fails the
//! whole batch; the backend must stay usable for the next one.
//! `infer_outputs` returns the same depth maps with, from a contract-2
//! model, the confidence maps beside them ([`StereoOutput`]).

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

/// A stereo depth backend (see the module doc for the contract).
pub trait StereoBackend: Send {
    /// The model contract: input size, padding, depth range, provenance.
    fn info(&self) -> &ModelInfo;
    /// Which runtime, device and precision run it.
    fn backend(&self) -> &BackendInfo;
    /// Runs one batch.
    fn infer(&mut self, pairs: &[StereoPair<'_>]) -> Result<Vec<DepthMap>>;
    /// [`Self::infer`] that may give up, with `DeadlineExceeded`, once
    /// `stop()` turns true (polled from another thread while the model
    /// runs): nobody waits for the batch any more. A backend that cannot
    /// stop a run runs it to the end.
    fn infer_until(
        &mut self,
        pairs: &[StereoPair<'_>],
        stop: &(dyn Fn() -> bool + Sync),
    ) -> Result<Vec<DepthMap>> {
        let _ = stop;
        self.infer(pairs)
    }
    /// [`Self::infer_until`] with every output the model has: the
    /// confidence maps are `Some` exactly when `info().has_confidence()`
    /// and the backend reads them (the default reads depth only).
    fn infer_outputs(
        &mut self,
        pairs: &[StereoPair<'_>],
        stop: &(dyn Fn() -> bool + Sync),
    ) -> Result<Vec<StereoOutput>> {
        Ok(self
            .infer_until(pairs, stop)?
            .into_iter()
            .map(StereoOutput::depth_only)
            .collect())
    }
}

/// How often a running batch checks whether anyone still waits for it.
pub const STOP_POLL: std::time::Duration = std::time::Duration::from_millis(20);

/// The error of a run stopped because nobody waits for it.
pub fn stopped_run() -> crate::error::Error {
    crate::error::Error::DeadlineExceeded(
        "model run stopped: every request of the batch expired or went away".into(),
    )
}
