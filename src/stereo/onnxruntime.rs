//! The ONNX Runtime backend: one session over a stereo model with the plpp
//! contract.

use std::path::{Path, PathBuf};
use std::time::Instant;

use ort::session::Session;
use ort::value::Tensor;
use tracing::{debug, info};

use super::backend::{BackendDescription, BackendInfo, BatchRun, StereoBackend, StereoOutput};
use super::contract::ModelInfo;
use super::pad::{crop_batch, pad_batch};
use super::runtime::{environment, ExecutionProvider, SessionConfig};
use crate::error::{Error, Result};

/// A loaded, contract-checked stereo model. Inference takes `&mut self`:
/// one session runs one batch at a time, which is what the service's single
/// model thread does anyway.
pub struct OrtBackend {
    session: Session,
    description: BackendDescription,
    path: PathBuf,
}

fn model_err(path: &Path, what: &str, e: impl std::fmt::Display) -> Error {
    Error::Model(format!("{}: {what}: {e}", path.display()))
}

impl OrtBackend {
    /// Loads `path`, checks its contract metadata and its input and output
    /// names, and builds the session with `config`.
    pub fn load(path: &Path, config: &SessionConfig) -> Result<Self> {
        if !path.is_file() {
            return Err(Error::Model(format!(
                "model file {} not found (set --model or PLPP_MODEL)",
                path.display()
            )));
        }
        let env = environment()?;
        let err = |what: &str, e: &dyn std::fmt::Display| model_err(path, what, e);
        let mut builder = Session::builder(env)
            .map_err(|e| err("session builder", &e))?
            .with_optimization_level(config.optimization.to_ort())
            .map_err(|e| err("optimization level", &e))?;
        if config.intra_op_threads > 0 {
            builder = builder
                .with_intra_threads(config.intra_op_threads)
                .map_err(|e| err("intra-op threads", &e))?;
        }
        builder = match config.provider {
            ExecutionProvider::Cpu => builder,
            ExecutionProvider::Cuda => with_cuda(builder).map_err(|e| err("CUDA", &e))?,
        };
        let session = builder
            .commit_from_file(path)
            .map_err(|e| err("cannot load", &e))?;
        let source = path.display().to_string();
        let info = {
            let md = session
                .metadata()
                .map_err(|e| err("cannot read metadata", &e))?;
            ModelInfo::from_metadata(&source, |k| md.custom(k))?
        };
        let inputs: Vec<String> = session
            .inputs()
            .iter()
            .map(|o| o.name().to_string())
            .collect();
        let outputs: Vec<String> = session
            .outputs()
            .iter()
            .map(|o| o.name().to_string())
            .collect();
        for want in ["left", "right", "fb"] {
            if !inputs.iter().any(|n| n == want) {
                return Err(Error::Model(format!(
                    "{source}: no input '{want}' (inputs: {inputs:?})"
                )));
            }
        }
        for want in info.output_names() {
            if !outputs.iter().any(|n| n == want) {
                return Err(Error::Model(format!(
                    "{source}: no output '{want}' (outputs: {outputs:?}; plpp.contract {})",
                    info.contract
                )));
            }
        }
        info!(model = %info.name, version = %info.version, path = %source,
              threads = config.intra_op_threads, provider = ?config.provider, "stereo model loaded");
        let device = match config.provider {
            ExecutionProvider::Cpu => "cpu",
            ExecutionProvider::Cuda => "cuda",
        };
        Ok(OrtBackend {
            session,
            description: BackendDescription {
                model: info,
                backend: BackendInfo {
                    backend: "ort".into(),
                    device: device.into(),
                    precision: "fp32".into(),
                    model_file: super::variant::file_name(path),
                    backend_reason: String::new(),
                },
            },
            path: path.to_path_buf(),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl StereoBackend for OrtBackend {
    fn description(&self) -> &BackendDescription {
        &self.description
    }

    /// Runs one batch: pads every pair to the batch's common size, runs the
    /// model once, crops each map back to its pair's size. The run uses
    /// ONNX Runtime's run options; a watcher thread sets their terminate
    /// flag once `stop()` turns true, and the run returns early.
    fn run_batch(&mut self, run: BatchRun<'_>) -> Result<Vec<StereoOutput>> {
        let t0 = Instant::now();
        let info = &self.description.model;
        let batch = pad_batch(run.pairs, info)?;
        let shape = [batch.n, 3, batch.height, batch.width];
        let err = |what: &str, e: ort::Error| model_err(&self.path, what, e);
        let left = Tensor::from_array((shape, batch.left)).map_err(|e| err("left tensor", e))?;
        let right = Tensor::from_array((shape, batch.right)).map_err(|e| err("right tensor", e))?;
        let fb = Tensor::from_array(([batch.n], batch.fb)).map_err(|e| err("fb tensor", e))?;
        let t_pad = t0.elapsed();
        let options = ort::session::RunOptions::new().map_err(|e| err("run options", e))?;
        let done = std::sync::atomic::AtomicBool::new(false);
        let stopped = std::sync::atomic::AtomicBool::new(false);
        let (session, path) = (&mut self.session, &self.path);
        let outputs = std::thread::scope(|scope| {
            scope.spawn(|| {
                while !done.load(std::sync::atomic::Ordering::Acquire) {
                    if (run.stop)() {
                        stopped.store(true, std::sync::atomic::Ordering::Release);
                        let _ = options.terminate();
                        return;
                    }
                    std::thread::sleep(super::backend::STOP_POLL);
                }
            });
            let out = session.run_with_options(
                ort::inputs! { "left" => left, "right" => right, "fb" => fb },
                &options,
            );
            done.store(true, std::sync::atomic::Ordering::Release);
            out
        });
        if stopped.load(std::sync::atomic::Ordering::Acquire) {
            return Err(super::backend::stopped_run());
        }
        let outputs = outputs.map_err(|e| model_err(path, "run", e))?;
        let t_run = t0.elapsed() - t_pad;
        let maps = info.output_names().into_iter().map(|name| {
            let value = outputs
                .get(name)
                .ok_or_else(|| Error::Model(format!("model returned no '{name}'")))?;
            let (out_shape, data) = value
                .try_extract_tensor::<f32>()
                .map_err(|e| model_err(&self.path, &format!("{name} output"), e))?;
            let want = [batch.n as i64, batch.height as i64, batch.width as i64];
            if **out_shape != want {
                return Err(Error::Model(format!(
                    "{name} output shape {:?}, expected {want:?}",
                    &**out_shape
                )));
            }
            crop_batch(data, batch.width, batch.height, &batch.sizes)
        });
        let out = StereoOutput::from_maps(maps.collect::<Result<_>>()?);
        debug!(
            n = batch.n,
            pad_ms = t_pad.as_secs_f64() * 1e3,
            run_ms = t_run.as_secs_f64() * 1e3,
            "stereo batch"
        );
        Ok(out)
    }
}

#[cfg(feature = "cuda")]
fn with_cuda(
    builder: ort::session::builder::SessionBuilder,
) -> std::result::Result<ort::session::builder::SessionBuilder, String> {
    builder
        .with_execution_providers([ort::ep::CUDA::default().build().error_on_failure()])
        .map_err(|e| e.to_string())
}

#[cfg(not(feature = "cuda"))]
fn with_cuda(
    _builder: ort::session::builder::SessionBuilder,
) -> std::result::Result<ort::session::builder::SessionBuilder, String> {
    Err("this build has no CUDA support: rebuild with `--features cuda` and use an ONNX Runtime library built with CUDA".into())
}
