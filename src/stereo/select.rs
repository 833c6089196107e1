//! Which stereo backend runs the model: the flags shared by `plpp estimate`
//! and `plpp serve`, and the `auto` rule (OpenVINO in bf16 where the CPU
//! computes bf16 natively and the library loads, else ONNX Runtime fp32),
//! which logs one line saying what it chose and why.
//!
//! The default is `auto`: a default must pass the accuracy gate (every
//! 10 m bin's median error within 1% of ONNX Runtime fp32 at 0-50 m, 2%
//! beyond, `examples/backend_gate.rs`), and the default model in bf16 does
//! (model/README.md). The gate belongs to a model file, so `auto` runs bf16
//! only for a model whose metadata records it passed ([`BF16_GATE_KEY`]);
//! any other model gets ONNX Runtime fp32, with the reason logged.

use std::path::{Path, PathBuf};

use clap::Args;
use tracing::{info, warn};

use super::backend::StereoBackend;
use super::onnxruntime::OrtBackend;
use super::openvino_backend::{
    cpu_has_bf16, library_path, OpenVinoBackend, OpenVinoConfig, Precision,
};
use super::runtime::{plpp_cache, ExecutionProvider, OptLevel, SessionConfig};
use super::variant::ModelFile;
use crate::error::Result;

/// The ONNX metadata key that records a passed bf16 accuracy gate (its
/// value says where and by how much); `auto` needs it to choose bf16.
pub const BF16_GATE_KEY: &str = "bf16_gate";

/// The stereo runtime.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum BackendChoice {
    /// OpenVINO bf16 where the CPU has AMX or AVX-512 BF16 and the library
    /// loads, else ONNX Runtime fp32.
    Auto,
    Openvino,
    Ort,
}

/// Stereo backend flags, each also a `PLPP_*` variable.
#[derive(Args, Clone, Debug)]
pub struct BackendFlags {
    /// Stereo runtime: auto (OpenVINO bf16 where the CPU has AMX or AVX-512
    /// BF16 and the library loads, else ONNX Runtime fp32), openvino or ort.
    #[arg(long, env = "PLPP_BACKEND", value_enum, default_value_t = BackendChoice::Auto)]
    pub backend: BackendChoice,
    /// OpenVINO inference precision [default: bf16 where the CPU computes it natively, else f32].
    #[arg(long, env = "PLPP_PRECISION", value_enum)]
    pub precision: Option<Precision>,
    /// OpenVINO executor streams (1: each run uses every thread).
    #[arg(long, env = "PLPP_OV_STREAMS", default_value_t = 1)]
    pub ov_streams: usize,
    /// Threads of the stereo runtime (0 = one per core).
    #[arg(long, env = "PLPP_INTRA_OP_THREADS", default_value_t = 0)]
    pub intra_op_threads: usize,
    /// ONNX Runtime graph optimisation level.
    #[arg(long, env = "PLPP_GRAPH_OPTIMIZATION", value_enum, default_value_t = OptLevel::All)]
    pub graph_optimization: OptLevel,
    /// ONNX Runtime execution provider (cuda needs a build with `--features cuda`).
    #[arg(long, env = "PLPP_EXECUTION_PROVIDER", value_enum, default_value_t = ExecutionProvider::Cpu)]
    pub execution_provider: ExecutionProvider,
    /// Folder where OpenVINO keeps compiled models, so a restart does not
    /// recompile [default: $PLPP_CACHE/openvino-models]; `none` for no cache.
    #[arg(long, env = "PLPP_MODEL_CACHE")]
    pub model_cache: Option<PathBuf>,
}

impl Default for BackendFlags {
    fn default() -> Self {
        BackendFlags {
            backend: BackendChoice::Auto,
            precision: None,
            ov_streams: 1,
            intra_op_threads: 0,
            graph_optimization: OptLevel::All,
            execution_provider: ExecutionProvider::Cpu,
            model_cache: None,
        }
    }
}

impl BackendFlags {
    fn session(&self) -> SessionConfig {
        SessionConfig {
            intra_op_threads: self.intra_op_threads,
            optimization: self.graph_optimization,
            provider: self.execution_provider,
        }
    }

    fn openvino(&self) -> OpenVinoConfig {
        let cache_dir = match &self.model_cache {
            Some(p) if p.as_os_str() == "none" => None,
            Some(p) => Some(p.clone()),
            None => Some(plpp_cache().join("openvino-models")),
        };
        OpenVinoConfig {
            precision: self.precision.unwrap_or(if cpu_has_bf16() {
                Precision::Bf16
            } else {
                Precision::F32
            }),
            threads: self.intra_op_threads,
            streams: self.ov_streams,
            cache_dir,
        }
    }

    /// Loads the model at `path` on the chosen backend.
    pub fn load(&self, path: &Path) -> Result<Box<dyn StereoBackend>> {
        match self.backend {
            BackendChoice::Ort => Ok(Box::new(OrtBackend::load(path, &self.session())?)),
            BackendChoice::Openvino => Ok(Box::new(OpenVinoBackend::load(path, &self.openvino())?)),
            BackendChoice::Auto => self.load_auto(path),
        }
    }

    fn load_auto(&self, path: &Path) -> Result<Box<dyn StereoBackend>> {
        let precision = self.precision.unwrap_or(Precision::Bf16);
        let why_not = if self.execution_provider != ExecutionProvider::Cpu {
            Some("an ONNX Runtime execution provider was asked for".to_string())
        } else if !cpu_has_bf16() {
            Some("this CPU has neither AMX nor AVX-512 BF16".to_string())
        } else if let Err(e) = library_path() {
            Some(e.to_string())
        } else {
            // The gate belongs to the file OpenVINO runs: the model's variant
            // when it names one.
            match ModelFile::read(path).and_then(ModelFile::openvino_variant) {
                Err(e) => Some(e.to_string()),
                Ok(file) if precision == Precision::Bf16 && !bf16_gate_passed(&file) => {
                    Some(format!(
                        "{} records no passed bf16 accuracy gate in its metadata (key {BF16_GATE_KEY}; examples/backend_gate.rs measures it)",
                        file.file_name()
                    ))
                }
                Ok(file) => {
                    let mut ov = self.openvino();
                    ov.precision = precision;
                    let name = file.file_name();
                    match OpenVinoBackend::load_file(file, &ov) {
                        Ok(b) => {
                            info!(
                                backend = "openvino",
                                precision = ?ov.precision,
                                model_file = %name,
                                "stereo backend: OpenVINO (auto: the CPU computes bf16 natively, the library loaded and the model records a passed bf16 gate)"
                            );
                            return Ok(Box::new(b));
                        }
                        Err(e) => {
                            warn!(error = %e, "OpenVINO did not load");
                            Some(format!("OpenVINO did not load: {e}"))
                        }
                    }
                }
            }
        };
        let reason = why_not.unwrap_or_default();
        info!(backend = "ort", %reason, "stereo backend: ONNX Runtime fp32 (auto)");
        Ok(Box::new(OrtBackend::load(path, &self.session())?))
    }
}

/// Whether the model file records a passed bf16 gate.
fn bf16_gate_passed(file: &ModelFile) -> bool {
    file.metadata
        .get(BF16_GATE_KEY)
        .is_some_and(|v| v.starts_with("met"))
}
