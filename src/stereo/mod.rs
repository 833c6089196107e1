//! Stereo depth: an ONNX stereo model (PSMNet or SDN) behind a backend trait.
//!
//! * [`backend`] - the `StereoBackend` trait the service's model thread owns;
//! * [`contract`] - the model contract (ONNX metadata), checked at load;
//! * [`onnxruntime`] - the ONNX Runtime backend; [`openvino_backend`] - the OpenVINO one;
//! * [`select`] - which backend runs (`--backend auto|openvino|ort`);
//! * [`cpu`] - the CPU's class (bf16, AVX-512, AVX2 + FMA); [`f32_record`] - the recorded f32 timings `auto` reads;
//! * [`variant`] - a model's OpenVINO variant (the same network as a graph OpenVINO runs faster);
//! * [`onnx_metadata`] - the contract's ONNX metadata, read without a runtime;
//! * `fake` (feature `testing`) - a deterministic backend for tests (depth from a closed-form disparity);
//! * [`runtime`] - finding the ONNX Runtime library and the one environment per process;
//! * [`pad`] - pre-processing (pad a batch to the model size) and post-processing (crop).

pub(crate) mod backend;
pub mod cli;
pub(crate) mod contract;
pub(crate) mod cpu;
pub mod f32_record;
#[cfg(feature = "testing")]
pub mod fake;
pub mod onnx_metadata;
pub(crate) mod onnxruntime;
pub mod openvino_backend;
pub(crate) mod pad;
pub mod runtime;
pub(crate) mod select;
pub(crate) mod variant;

use std::path::PathBuf;

pub use backend::{BackendDescription, BackendInfo, BatchRun, StereoBackend, StereoOutput, Stop};
pub use contract::{ModelInfo, PadConvention};
pub use cpu::CpuClass;
pub use onnxruntime::OrtBackend;
pub use openvino_backend::{OpenVinoBackend, Precision};
pub use pad::{crop_batch, pad_batch, PaddedBatch, StereoPair};
pub use runtime::{ExecutionProvider, OptLevel, SessionConfig};
pub use select::{BackendChoice, BackendFlags, BF16_GATE_KEY, F32_GATE_KEY};
pub use variant::{ModelFile, OPENVINO_VARIANT_KEY};

/// The built-in default model, relative to the crate root.
pub const DEFAULT_MODEL: &str = "models/psmnet_kitti2015.onnx";

/// The model to load: `explicit` (a `--model` flag), else `PLPP_MODEL`, else
/// the built-in default in this crate's `models/` folder. The crate root is
/// resolved at compile time, so the default works from any working directory
/// of a binary built from this checkout.
pub fn resolve_model_path(explicit: Option<PathBuf>) -> PathBuf {
    explicit
        .or_else(|| std::env::var_os("PLPP_MODEL").map(PathBuf::from))
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(DEFAULT_MODEL))
}
