//! Which stereo backend runs the model: the flags shared by `plpp estimate`
//! and `plpp serve`, and the `auto` rule, which logs one line saying what
//! it chose and why, and puts the why in the backend's description
//! (`/v1/model`, `GetModelInfo`).
//!
//! The default is `auto`: a default must pass an accuracy gate against
//! ONNX Runtime fp32, and the gate belongs to a model file, so `auto` runs
//! OpenVINO only for a file whose metadata records that it passed:
//! - on a CPU that computes bf16 natively (AMX or AVX-512 BF16), OpenVINO
//!   bf16 ([`BF16_GATE_KEY`]: every 10 m bin's median error within 1% of
//!   ONNX Runtime fp32 at 0-50 m, 2% beyond);
//! - elsewhere, the f32 runtime that a measurement recorded in the
//!   repository ([`super::f32_record`]) found faster for this model on
//!   this CPU class; OpenVINO f32 also needs [`F32_GATE_KEY`] (every bin
//!   within 0.1%);
//! - ONNX Runtime fp32 otherwise (`examples/backend_gate.rs` measures both
//!   gates and the timings).

use std::path::{Path, PathBuf};

use clap::Args;
use tracing::{info, warn};

use super::backend::{BackendDescription, BatchRun, StereoBackend, StereoOutput};
use super::cpu::{this_cpu, CpuClass};
use super::f32_record::{self, F32Timing};
use super::onnxruntime::OrtBackend;
use super::openvino_backend::{OpenVinoBackend, OpenVinoConfig, Precision};
use super::runtime::{plpp_cache, ExecutionProvider, OptLevel, SessionConfig};
use super::variant::ModelFile;
use crate::error::Result;

/// The ONNX metadata key that records a passed bf16 accuracy gate (its
/// value says where and by how much); `auto` needs it to choose bf16.
pub const BF16_GATE_KEY: &str = "bf16_gate";

/// The same for OpenVINO f32 against ONNX Runtime fp32 (every 10 m bin's
/// median error within 0.1%): `auto` needs it to choose OpenVINO f32.
pub const F32_GATE_KEY: &str = "f32_gate";

/// The stereo runtime.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum BackendChoice {
    /// OpenVINO bf16 where the CPU has AMX or AVX-512 BF16, else the f32
    /// runtime recorded as faster on this CPU class; each where the model
    /// records a passed gate for it, else ONNX Runtime fp32.
    Auto,
    Openvino,
    Ort,
}

/// Stereo backend flags, each also a `PLPP_*` variable.
#[derive(Args, Clone, Debug)]
pub struct BackendFlags {
    /// Stereo runtime: auto (OpenVINO bf16 where the CPU has AMX or AVX-512
    /// BF16, else the f32 runtime recorded as faster on this CPU class, each
    /// where the model records a passed gate; else ONNX Runtime fp32),
    /// openvino or ort.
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
            precision: self
                .precision
                .unwrap_or(if CpuClass::detect() == CpuClass::Bf16 {
                    Precision::Bf16
                } else {
                    Precision::F32
                }),
            threads: self.intra_op_threads,
            streams: self.ov_streams,
            cache_dir,
        }
    }

    /// Loads the model at `path` on the chosen backend; its description
    /// says why that one ([`BackendInfo::backend_reason`]).
    pub fn load(&self, path: &Path) -> Result<Box<dyn StereoBackend>> {
        let (backend, reason): (Box<dyn StereoBackend>, String) = match self.backend {
            BackendChoice::Ort => (
                Box::new(OrtBackend::load(path, &self.session())?),
                "asked for (--backend ort)".into(),
            ),
            BackendChoice::Openvino => (
                Box::new(OpenVinoBackend::load(path, &self.openvino())?),
                "asked for (--backend openvino)".into(),
            ),
            BackendChoice::Auto => self.load_auto(path)?,
        };
        Ok(Box::new(Chosen::new(backend, reason)))
    }

    /// `auto` (see the module doc): the plan for this CPU and model
    /// ([`Self::plan_auto`]), then the load, falling back to ONNX Runtime
    /// fp32 where OpenVINO does not load.
    fn load_auto(&self, path: &Path) -> Result<(Box<dyn StereoBackend>, String)> {
        let cpu = this_cpu();
        let timing = f32_record::timing(cpu.class, &super::variant::file_name(path));
        let on = format!("auto, on {} ({})", cpu.model_name, cpu.class.label());
        let why_ort = match self.plan_auto(path, cpu.class, timing) {
            AutoPlan::Ort { why } => why,
            AutoPlan::OpenVino {
                precision,
                file,
                why,
            } => match self.load_openvino_file(file, precision) {
                Ok(b) => {
                    let name = &b.backend().model_file;
                    let reason = format!("{on}: {why}");
                    info!(backend = "openvino", ?precision, model_file = %name, %reason, "stereo backend: OpenVINO");
                    return Ok((b, reason));
                }
                Err(e) => {
                    warn!(error = %e, "OpenVINO did not load");
                    format!("OpenVINO did not load: {e}")
                }
            },
        };
        let reason = format!("{on}: {why_ort}");
        info!(backend = "ort", %reason, "stereo backend: ONNX Runtime fp32");
        Ok((Box::new(OrtBackend::load(path, &self.session())?), reason))
    }

    /// What `auto` runs for the model at `path` on a CPU of `class`, given
    /// the recorded f32 timing of this model on that class, decided from
    /// the flags and the model files' metadata before anything loads.
    fn plan_auto(&self, path: &Path, class: CpuClass, timing: Option<&F32Timing>) -> AutoPlan {
        let ort = |why: String| AutoPlan::Ort { why };
        if self.execution_provider != ExecutionProvider::Cpu {
            return ort("an ONNX Runtime execution provider was asked for".into());
        }
        let (precision, why) = if class == CpuClass::Bf16 {
            (
                self.precision.unwrap_or(Precision::Bf16),
                "the CPU computes bf16 natively".to_string(),
            )
        } else if self.precision == Some(Precision::Bf16) {
            return ort(format!(
                "bf16 was asked for, but this CPU does not compute it natively ({})",
                class.label()
            ));
        } else {
            match timing {
                None => {
                    return ort(format!(
                        "no f32 timing of {} on a CPU of this class is recorded (model/results/f32_runtimes.json)",
                        super::variant::file_name(path)
                    ))
                }
                Some(t) if t.openvino_ratio() >= 1.0 => {
                    return ort(format!("ONNX Runtime is the faster f32 runtime: {}", t.summary()))
                }
                Some(t) => (Precision::F32, format!("OpenVINO is the faster f32 runtime: {}", t.summary())),
            }
        };
        // The gate belongs to the file OpenVINO runs: the model's variant
        // when it names one.
        let file = match ModelFile::read(path).and_then(ModelFile::openvino_variant) {
            Ok(file) => file,
            Err(e) => return ort(e.to_string()),
        };
        let key = match precision {
            Precision::Bf16 => BF16_GATE_KEY,
            Precision::F32 => F32_GATE_KEY,
        };
        if gate_passed(&file, key) {
            AutoPlan::OpenVino {
                precision,
                why: format!(
                    "{why}; {} records a passed {precision:?} gate",
                    file.file_name()
                ),
                file,
            }
        } else {
            ort(format!(
                "{why}, but {} records no passed {precision:?} accuracy gate in its metadata (key {key}; examples/backend_gate.rs measures it)",
                file.file_name()
            ))
        }
    }

    /// OpenVINO at `precision` on `file`, the one the plan checked.
    fn load_openvino_file(
        &self,
        file: ModelFile,
        precision: Precision,
    ) -> Result<Box<dyn StereoBackend>> {
        let mut ov = self.openvino();
        ov.precision = precision;
        Ok(Box::new(OpenVinoBackend::load_file(file, &ov)?))
    }
}

/// What `auto` decided to run, and why.
#[derive(Debug)]
enum AutoPlan {
    /// OpenVINO on `file` (the model's variant, or the model), whose gate
    /// for `precision` passed.
    OpenVino {
        precision: Precision,
        file: ModelFile,
        why: String,
    },
    Ort {
        why: String,
    },
}

/// A loaded backend whose description carries why it was chosen.
struct Chosen {
    inner: Box<dyn StereoBackend>,
    description: BackendDescription,
}

impl Chosen {
    fn new(inner: Box<dyn StereoBackend>, reason: String) -> Self {
        let mut description = inner.description().clone();
        description.backend.backend_reason = reason;
        Chosen { inner, description }
    }
}

impl StereoBackend for Chosen {
    fn description(&self) -> &BackendDescription {
        &self.description
    }

    fn run_batch(&mut self, run: BatchRun<'_>) -> Result<Vec<StereoOutput>> {
        self.inner.run_batch(run)
    }
}

/// Whether the model file's metadata records a passed gate under `key`.
fn gate_passed(file: &ModelFile, key: &str) -> bool {
    file.metadata.get(key).is_some_and(|v| v.starts_with("met"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stereo::variant::tiny_with as tiny;
    use crate::stereo::OPENVINO_VARIANT_KEY;

    fn timing(ort_s: f64, openvino_s: f64) -> F32Timing {
        F32Timing {
            cpu_class: CpuClass::Avx2Fma,
            cpu: "test CPU".into(),
            model: "a.onnx".into(),
            openvino_file: "b.onnx".into(),
            frames: 3,
            ort_fp32_median_s: ort_s,
            openvino_f32_median_s: openvino_s,
            measured: "test".into(),
        }
    }

    fn is_ort(plan: &AutoPlan, says: &str) -> bool {
        matches!(plan, AutoPlan::Ort { why } if why.contains(says))
    }

    #[test]
    fn auto_runs_openvino_f32_only_where_recorded_faster_and_gated() {
        let dir = tempfile::tempdir().unwrap();
        let flags = BackendFlags::default();
        let gate = (F32_GATE_KEY, "met: test");
        // a names its variant b; the gate belongs to b
        let a = tiny(dir.path(), "a.onnx", &[(OPENVINO_VARIANT_KEY, "b.onnx")]);
        let ungated = tiny(dir.path(), "b.onnx", &[]);
        let (faster, slower) = (timing(9.0, 7.0), timing(7.0, 9.0));
        let avx2 = CpuClass::Avx2Fma;

        let plan = flags.plan_auto(&a, avx2, None);
        assert!(is_ort(&plan, "no f32 timing of a.onnx"), "{plan:?}");
        let plan = flags.plan_auto(&a, avx2, Some(&slower));
        assert!(is_ort(&plan, "ONNX Runtime is the faster"), "{plan:?}");
        let plan = flags.plan_auto(&a, avx2, Some(&faster));
        assert!(is_ort(&plan, F32_GATE_KEY), "{plan:?}");

        tiny(dir.path(), "b.onnx", &[gate]);
        assert_eq!(ungated, dir.path().join("b.onnx"));
        let plan = flags.plan_auto(&a, avx2, Some(&faster));
        assert!(
            matches!(&plan, AutoPlan::OpenVino { precision: Precision::F32, why, file } if why.contains("b.onnx") && file.file_name() == "b.onnx"),
            "{plan:?}"
        );
        // the same on AVX-512 without bf16; a slower record still wins ORT
        let plan = flags.plan_auto(&a, CpuClass::Avx512, Some(&faster));
        assert!(matches!(plan, AutoPlan::OpenVino { .. }), "{plan:?}");
        // a gate on the named file alone does not count
        let c = tiny(
            dir.path(),
            "c.onnx",
            &[(OPENVINO_VARIANT_KEY, "d.onnx"), gate],
        );
        tiny(dir.path(), "d.onnx", &[]);
        let plan = flags.plan_auto(&c, avx2, Some(&faster));
        assert!(is_ort(&plan, "d.onnx records no passed F32"), "{plan:?}");
        // bf16 asked for where the CPU lacks it; an execution provider
        let bf16 = BackendFlags {
            precision: Some(Precision::Bf16),
            ..BackendFlags::default()
        };
        assert!(is_ort(
            &bf16.plan_auto(&a, avx2, Some(&faster)),
            "does not compute it natively"
        ));
        let cuda = BackendFlags {
            execution_provider: ExecutionProvider::Cuda,
            ..BackendFlags::default()
        };
        assert!(is_ort(
            &cuda.plan_auto(&a, avx2, Some(&faster)),
            "execution provider"
        ));
    }

    #[test]
    fn auto_runs_openvino_bf16_on_bf16_hardware_where_gated() {
        let dir = tempfile::tempdir().unwrap();
        let flags = BackendFlags::default();
        let a = tiny(dir.path(), "a.onnx", &[(OPENVINO_VARIANT_KEY, "b.onnx")]);
        tiny(dir.path(), "b.onnx", &[(F32_GATE_KEY, "met: test")]);
        // no record is needed for bf16, but its own gate is
        let plan = flags.plan_auto(&a, CpuClass::Bf16, None);
        assert!(is_ort(&plan, BF16_GATE_KEY), "{plan:?}");
        tiny(dir.path(), "b.onnx", &[(BF16_GATE_KEY, "met: test")]);
        let plan = flags.plan_auto(&a, CpuClass::Bf16, None);
        assert!(
            matches!(
                plan,
                AutoPlan::OpenVino {
                    precision: Precision::Bf16,
                    ..
                }
            ),
            "{plan:?}"
        );
        // a gate that was not met does not count
        tiny(
            dir.path(),
            "b.onnx",
            &[(BF16_GATE_KEY, "missed: 1.2% at 40-50 m")],
        );
        assert!(is_ort(
            &flags.plan_auto(&a, CpuClass::Bf16, None),
            BF16_GATE_KEY
        ));
    }
}
