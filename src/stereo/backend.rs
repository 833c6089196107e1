//! The stereo backend: whatever turns a batch of rectified pairs into depth
//! maps. The service's model thread owns exactly one `Box<dyn
//! StereoBackend>` and calls it from that thread only, so a backend needs
//! `Send` but not `Sync`, and `infer` may take `&mut self`.
//!
//! Contract of `infer`: one depth map per pair, in order, each of its
//! pair's size, in metres (0 = no depth); the pairs of one batch may differ
//! in size (the backend pads them as its model requires). An error fails the
//! whole batch; the backend must stay usable for the next one.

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
}

/// How often a running batch checks whether anyone still waits for it.
pub const STOP_POLL: std::time::Duration = std::time::Duration::from_millis(20);

/// The error of a run stopped because nobody waits for it.
pub fn stopped_run() -> crate::error::Error {
    crate::error::Error::DeadlineExceeded(
        "model run stopped: every request of the batch expired or went away".into(),
    )
}
