//! The OpenVINO backend: the same ONNX files and model contract as the ONNX
//! Runtime backend, run by OpenVINO's CPU plugin, in bf16 where the CPU has
//! AMX or AVX-512 BF16, else in f32.
//!
//! The library is loaded at run time (`openvino` with `runtime-linking`):
//! `PLPP_OPENVINO_LIB` (the `libopenvino_c` file or its folder), else the
//! path `scripts/setup-openvino.sh` writes to. The model is reshaped and
//! compiled once per batch shape (a fixed-size model has one shape per batch
//! size); compiled shapes are kept, at most [`MAX_SHAPES`] of them.

use std::path::{Path, PathBuf};
use std::time::Instant;

use openvino::{Core, DeviceType, ElementType, PartialShape, RwPropertyKey, Shape, Tensor};
use tracing::{debug, info};

use super::backend::{BackendDescription, BackendInfo, BatchRun, StereoBackend, StereoOutput};
use super::pad::{crop_batch, pad_batch};
use super::variant::ModelFile;
use crate::error::{Error, Result};

/// The OpenVINO release scripts/setup-openvino.sh fetches, and its ABI
/// suffix (the `.so.<abi>` of its libraries).
pub const OPENVINO_VERSION: &str = "2026.5.0";
const OPENVINO_ABI: &str = "2650";

/// Compiled batch shapes kept at once.
pub const MAX_SHAPES: usize = 4;

/// Inference precision on the CPU.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    Bf16,
    F32,
}

impl Precision {
    fn hint(self) -> &'static str {
        match self {
            Precision::Bf16 => "bf16",
            Precision::F32 => "f32",
        }
    }

    fn label(self) -> &'static str {
        match self {
            Precision::Bf16 => "bf16",
            Precision::F32 => "fp32",
        }
    }
}

/// OpenVINO settings.
#[derive(Clone, Debug, PartialEq)]
pub struct OpenVinoConfig {
    pub precision: Precision,
    /// Inference threads (0: OpenVINO's default, one per core).
    pub threads: usize,
    /// Executor streams (1: one request at a time uses every thread).
    pub streams: usize,
    /// Where compiled models are cached, so that a restart does not
    /// recompile (`None`: no cache).
    pub cache_dir: Option<PathBuf>,
}

/// Whether this CPU computes bf16 natively (AMX or AVX-512 BF16), from
/// /proc/cpuinfo; `false` where that cannot be read.
pub fn cpu_has_bf16() -> bool {
    super::cpu::CpuClass::detect() == super::cpu::CpuClass::Bf16
}

/// `${PLPP_CACHE:-$HOME/.cache/plpp}/openvino/<version>/libopenvino_c.so.<abi>`.
pub fn cache_library_path() -> PathBuf {
    super::runtime::plpp_cache()
        .join("openvino")
        .join(OPENVINO_VERSION)
        .join(format!("libopenvino_c.so.{OPENVINO_ABI}"))
}

/// The OpenVINO C library to load: `PLPP_OPENVINO_LIB` (file or folder),
/// else the setup script's cache path.
pub fn library_path() -> Result<PathBuf> {
    let p = match std::env::var_os("PLPP_OPENVINO_LIB") {
        Some(p) => {
            let p = PathBuf::from(p);
            if p.is_dir() {
                p.join(format!("libopenvino_c.so.{OPENVINO_ABI}"))
            } else {
                p
            }
        }
        None => cache_library_path(),
    };
    if p.is_file() {
        Ok(p)
    } else {
        Err(Error::Model(format!(
            "OpenVINO library not found at {}: run scripts/setup-openvino.sh (or set PLPP_OPENVINO_LIB)",
            p.display()
        )))
    }
}

fn ov_err(path: &Path, what: &str, e: impl std::fmt::Display) -> Error {
    Error::Model(format!("{}: OpenVINO {what}: {e}", path.display()))
}

struct Compiled {
    /// `[height, width]` of the padded pairs (batch 1).
    shape: [usize; 2],
    /// One request a stream: a batch of several pairs runs as that many
    /// requests at once.
    requests: Vec<openvino::InferRequest>,
    // The request runs on the compiled model: keep it alive beside it.
    _model: openvino::CompiledModel,
}

/// A loaded, contract-checked stereo model on OpenVINO.
pub struct OpenVinoBackend {
    core: Core,
    path: PathBuf,
    description: BackendDescription,
    compiled: Vec<Compiled>,
    /// Executor streams: the pairs of a batch run as batch-1 requests,
    /// this many at once.
    streams: usize,
}

impl OpenVinoBackend {
    /// Loads the library, checks the model's contract and compiles it for
    /// the model's own input size (batch 1), so that a bad model or a
    /// missing library fails at start, not on the first request.
    pub fn load(path: &Path, config: &OpenVinoConfig) -> Result<Self> {
        Self::load_file(ModelFile::read(path)?.openvino_variant()?, config)
    }

    /// Compiles `file`, the file OpenVINO runs (already resolved to the
    /// model's variant, [`ModelFile::openvino_variant`]).
    pub fn load_file(file: ModelFile, config: &OpenVinoConfig) -> Result<Self> {
        let info = file.contract()?;
        let path = file.path.as_path();
        let lib = library_path()?;
        openvino_sys::library::load_from(&lib).map_err(|e| {
            Error::Model(format!("cannot load OpenVINO from {}: {e}", lib.display()))
        })?;
        let mut core = Core::new().map_err(|e| ov_err(path, "core", e))?;
        let cpu = DeviceType::CPU;
        let threads = config.threads.to_string();
        let streams = config.streams.max(1).to_string();
        let mut props = vec![
            (
                RwPropertyKey::HintInferencePrecision,
                config.precision.hint(),
            ),
            (RwPropertyKey::NumStreams, streams.as_str()),
        ];
        if config.threads > 0 {
            props.push((RwPropertyKey::InferenceNumThreads, threads.as_str()));
        }
        core.set_properties(&cpu, props)
            .map_err(|e| ov_err(path, "CPU properties", e))?;
        if let Some(dir) = &config.cache_dir {
            if std::fs::create_dir_all(dir).is_ok() {
                let d = dir.display().to_string();
                // The cache directory is a core-wide property.
                core.set_property(&DeviceType::Other("".into()), &RwPropertyKey::CacheDir, &d)
                    .or_else(|_| core.set_property(&cpu, &RwPropertyKey::CacheDir, &d))
                    .map_err(|e| ov_err(path, "cache directory", e))?;
            }
        }
        let mut backend = OpenVinoBackend {
            core,
            path: path.to_path_buf(),
            description: BackendDescription {
                model: info,
                backend: BackendInfo {
                    backend: "openvino".into(),
                    device: "cpu".into(),
                    precision: config.precision.label().into(),
                    model_file: file.file_name(),
                    backend_reason: String::new(),
                },
            },
            compiled: Vec::new(),
            streams: config.streams.max(1),
        };
        let t0 = Instant::now();
        let shape = [backend.info().input_height, backend.info().input_width];
        backend.compiled_for(shape)?;
        let info = backend.info();
        info!(model = %info.name, version = %info.version, path = %path.display(),
              precision = config.precision.label(), threads = config.threads, streams = config.streams,
              compile_s = t0.elapsed().as_secs_f64(), "stereo model loaded (OpenVINO)");
        Ok(backend)
    }

    /// The index of the model compiled for batch-1 inputs of `shape`
    /// (`[height, width]`), with `streams` requests, compiling it first
    /// when needed (the least recently used one goes beyond MAX_SHAPES).
    fn compiled_for(&mut self, shape: [usize; 2]) -> Result<usize> {
        if let Some(i) = self.compiled.iter().position(|c| c.shape == shape) {
            // Most recently used last.
            let c = self.compiled.remove(i);
            self.compiled.push(c);
            return Ok(self.compiled.len() - 1);
        }
        let path = self.path.clone();
        let err = |what: &str, e: openvino::InferenceError| ov_err(&path, what, e);
        let path_str = path.display().to_string();
        let mut model = self
            .core
            .read_model_from_file(&path_str, "")
            .map_err(|e| err("read", e))?;
        let [h, w] = shape.map(|v| v as i64);
        let image = PartialShape::new_static(4, &[1, 3, h, w]).map_err(|e| err("shape", e))?;
        let fb = PartialShape::new_static(1, &[1]).map_err(|e| err("shape", e))?;
        model
            .reshape(&[("left", &image), ("right", &image), ("fb", &fb)])
            .map_err(|e| err("reshape (inputs left, right, fb)", e))?;
        let mut compiled = self
            .core
            .compile_model(&model, DeviceType::CPU)
            .map_err(|e| err("compile", e))?;
        let info = &self.description.model;
        for name in info.output_names() {
            compiled.get_output_by_name(name).map_err(|e| {
                err(
                    &format!("output '{name}' (plpp.contract {})", info.contract),
                    e,
                )
            })?;
        }
        let requests = (0..self.streams)
            .map(|_| {
                compiled
                    .create_infer_request()
                    .map_err(|e| err("infer request", e))
            })
            .collect::<Result<Vec<_>>>()?;
        if self.compiled.len() >= MAX_SHAPES {
            self.compiled.remove(0);
        }
        self.compiled.push(Compiled {
            shape,
            requests,
            _model: compiled,
        });
        Ok(self.compiled.len() - 1)
    }
}

fn tensor(path: &Path, ty: ElementType, dims: &[usize], bytes: &[u8]) -> Result<Tensor> {
    let dims: Vec<i64> = dims.iter().map(|&d| d as i64).collect();
    let shape = Shape::new(&dims).map_err(|e| ov_err(path, "shape", e))?;
    let mut t = Tensor::new(ty, &shape).map_err(|e| ov_err(path, "tensor", e))?;
    let raw = t
        .get_raw_data_mut()
        .map_err(|e| ov_err(path, "tensor", e))?;
    if raw.len() != bytes.len() {
        return Err(Error::Model(format!(
            "tensor of {} bytes for {} bytes of input",
            raw.len(),
            bytes.len()
        )));
    }
    raw.copy_from_slice(bytes);
    Ok(t)
}

impl StereoBackend for OpenVinoBackend {
    fn description(&self) -> &BackendDescription {
        &self.description
    }

    /// Runs the pairs as batch-1 requests, in rounds of `streams`; `stop`
    /// is checked between rounds (a round, once started, runs to its end).
    fn run_batch(&mut self, run: BatchRun<'_>) -> Result<Vec<StereoOutput>> {
        let t0 = Instant::now();
        let batch = pad_batch(run.pairs, &self.description.model)?;
        // One batch-1 request a pair, `streams` of them at once. A batch-N
        // request would hold N pairs' activations (the cost volumes) at
        // once, in a model compiled for N and kept beside those compiled
        // for other N; on a CPU it buys no speed, the cores being busy
        // with one pair already (docs/service.md, Memory). Between rounds
        // the run stops once nobody waits for it.
        let i = self.compiled_for([batch.height, batch.width])?;
        let t_compile = t0.elapsed();
        let path = self.path.clone();
        let err = |what: &str, e: openvino::InferenceError| ov_err(&path, what, e);
        let plane = 3 * batch.height * batch.width;
        let image = [1, 3, batch.height, batch.width];
        let requests = &mut self.compiled[i].requests;
        let t_run = Instant::now();
        let names = self.description.model.output_names();
        let mut data: Vec<Vec<f32>> = names
            .iter()
            .map(|_| Vec::with_capacity(batch.n * batch.height * batch.width))
            .collect();
        // Item k + j goes to request j: a round of up to `streams` pairs
        // runs at once, then the next round.
        let mut k = 0;
        while k < batch.n {
            if k > 0 && (run.stop)() {
                return Err(super::backend::stopped_run());
            }
            let round = requests.len().min(batch.n - k);
            for (j, req) in requests.iter_mut().take(round).enumerate() {
                let item = k + j;
                let left = tensor(
                    &path,
                    ElementType::U8,
                    &image,
                    &batch.left[item * plane..(item + 1) * plane],
                )?;
                let right = tensor(
                    &path,
                    ElementType::U8,
                    &image,
                    &batch.right[item * plane..(item + 1) * plane],
                )?;
                let fb_bytes: Vec<u8> = batch.fb[item..item + 1]
                    .iter()
                    .flat_map(|v| v.to_le_bytes())
                    .collect();
                let fb = tensor(&path, ElementType::F32, &[1], &fb_bytes)?;
                req.set_tensor("left", &left)
                    .map_err(|e| err("input left", e))?;
                req.set_tensor("right", &right)
                    .map_err(|e| err("input right", e))?;
                req.set_tensor("fb", &fb).map_err(|e| err("input fb", e))?;
                req.infer_async().map_err(|e| err("run", e))?;
            }
            for req in requests.iter_mut().take(round) {
                req.wait(WAIT_MS).map_err(|e| err("run", e))?;
                for (name, data) in names.iter().zip(&mut data) {
                    let what = format!("output {name}");
                    let out = req.get_tensor(name).map_err(|e| err(&what, e))?;
                    let raw = out.get_raw_data().map_err(|e| err(&what, e))?;
                    data.extend(
                        raw.chunks_exact(4)
                            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])),
                    );
                }
            }
            k += round;
        }
        let run = t_run.elapsed();
        let maps = data
            .iter()
            .map(|d| crop_batch(d, batch.width, batch.height, &batch.sizes))
            .collect::<Result<Vec<_>>>()?;
        debug!(
            n = batch.n,
            streams = self.streams,
            prepare_ms = t_compile.as_secs_f64() * 1e3,
            run_ms = run.as_secs_f64() * 1e3,
            "stereo batch (OpenVINO)"
        );
        Ok(StereoOutput::from_maps(maps))
    }
}

/// The longest wait for a started request (ms): far beyond any run; a
/// request that takes longer fails its batch.
const WAIT_MS: i64 = 3_600_000;
