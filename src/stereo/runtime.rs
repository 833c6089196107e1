//! ONNX Runtime: where the shared library comes from, the one environment a
//! process may have (ort rc.15 refuses a second), and session settings.

use std::path::PathBuf;
use std::sync::OnceLock;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The ONNX Runtime version scripts/setup-ort.sh fetches (ort's `api-31`
/// needs at least 1.21; the wheel's library is what the team tested).
pub const ORT_VERSION: &str = "1.32.0";

/// Where the library is looked for: `ORT_DYLIB_PATH`, else the cache path
/// scripts/setup-ort.sh writes to. A missing library is an error that says
/// how to get it.
pub fn dylib_path() -> Result<PathBuf> {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        let p = PathBuf::from(p);
        return if p.is_file() {
            Ok(p)
        } else {
            Err(Error::Model(format!(
                "ORT_DYLIB_PATH={} is not a file: point it at libonnxruntime.so, or unset it and run scripts/setup-ort.sh",
                p.display()
            )))
        };
    }
    let p = cache_dylib_path();
    if p.is_file() {
        Ok(p)
    } else {
        Err(Error::Model(format!(
            "ONNX Runtime library not found at {}: run scripts/setup-ort.sh (or set ORT_DYLIB_PATH)",
            p.display()
        )))
    }
}

/// `${PLPP_CACHE:-$HOME/.cache/plpp}/ort/libonnxruntime.so.<version>`.
pub fn cache_dylib_path() -> PathBuf {
    cache_dylib_path_from(std::env::var_os("PLPP_CACHE"), std::env::var_os("HOME"))
}

/// `${PLPP_CACHE:-$HOME/.cache/plpp}`: where the setup scripts put the
/// runtime libraries.
pub fn plpp_cache() -> PathBuf {
    cache_from(std::env::var_os("PLPP_CACHE"), std::env::var_os("HOME"))
}

fn cache_from(plpp_cache: Option<std::ffi::OsString>, home: Option<std::ffi::OsString>) -> PathBuf {
    plpp_cache.map(PathBuf::from).unwrap_or_else(|| {
        PathBuf::from(home.unwrap_or_else(|| "/root".into())).join(".cache/plpp")
    })
}

/// [`cache_dylib_path`] for given values of `PLPP_CACHE` and `HOME`.
fn cache_dylib_path_from(
    plpp_cache: Option<std::ffi::OsString>,
    home: Option<std::ffi::OsString>,
) -> PathBuf {
    cache_from(plpp_cache, home)
        .join("ort")
        .join(format!("libonnxruntime.so.{ORT_VERSION}"))
}

static ENVIRONMENT: OnceLock<std::result::Result<ort::environment::Environment, String>> =
    OnceLock::new();

/// The process's ONNX Runtime environment, created on first use. It is kept
/// for the life of the process: ort allows one, and only while it lives.
pub fn environment() -> Result<&'static ort::environment::Environment> {
    ENVIRONMENT
        .get_or_init(|| {
            let path = dylib_path().map_err(|e| e.to_string())?;
            let builder = ort::init_from(&path)
                .map_err(|e| format!("cannot load ONNX Runtime from {}: {e}", path.display()))?;
            builder
                .with_name("plpp")
                .build()
                .map_err(|e| format!("cannot create the ONNX Runtime environment: {e}"))
        })
        .as_ref()
        .map_err(|e| Error::Model(e.clone()))
}

/// Which execution provider runs the graph.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ExecutionProvider {
    #[default]
    Cpu,
    /// Needs a build with the `cuda` feature and an ONNX Runtime with CUDA.
    Cuda,
}

/// Graph optimisation level (ONNX Runtime's names).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum OptLevel {
    Disable,
    Basic,
    Extended,
    #[default]
    All,
}

/// Session settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SessionConfig {
    /// Threads inside one operator (0 = ONNX Runtime's default: one per core).
    pub intra_op_threads: usize,
    pub optimization: OptLevel,
    pub provider: ExecutionProvider,
}

impl Default for SessionConfig {
    fn default() -> Self {
        SessionConfig {
            intra_op_threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            optimization: OptLevel::All,
            provider: ExecutionProvider::Cpu,
        }
    }
}

impl OptLevel {
    pub(crate) fn to_ort(self) -> ort::session::builder::GraphOptimizationLevel {
        use ort::session::builder::GraphOptimizationLevel as G;
        match self {
            OptLevel::Disable => G::Disable,
            OptLevel::Basic => G::Level1,
            OptLevel::Extended => G::Level2,
            OptLevel::All => G::All,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cache_path_follows_plpp_cache() {
        // The variables are process-wide, so the test passes values in.
        let lib = format!("ort/libonnxruntime.so.{ORT_VERSION}");
        assert_eq!(
            cache_dylib_path_from(Some("/x/cache".into()), Some("/home/u".into())),
            PathBuf::from("/x/cache").join(&lib)
        );
        assert_eq!(
            cache_dylib_path_from(None, Some("/home/u".into())),
            PathBuf::from("/home/u/.cache/plpp").join(&lib)
        );
    }
}
