//! A model's OpenVINO variant: a model file may name, in its metadata
//! ([`OPENVINO_VARIANT_KEY`]), a sibling file that holds the same network
//! (the same weights and contract, equal in fp32 up to rounding) as a graph
//! OpenVINO runs faster. Graph rewrites pay differently per runtime: the
//! default model's 3D convolutions are rewritten as 2D ones for ONNX
//! Runtime's CPU kernels, while OpenVINO's bf16 kernels run the plain 3D
//! graph faster (model/README.md). The OpenVINO backend runs the variant;
//! ONNX Runtime runs the file it is given.
//!
//! Invariants checked here, so that a variant cannot change what a caller
//! gets: the key names a plain file name in the same folder (no path), the
//! file exists, and its contract ([`ModelInfo`]) equals the named model's.
//! A variant's own key is not followed (no chains).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use super::contract::ModelInfo;
use super::onnx_metadata;
use crate::error::{Error, Result};

/// The ONNX metadata key that names a model's OpenVINO variant (a file
/// name in the model's folder).
pub const OPENVINO_VARIANT_KEY: &str = "openvino_variant";

/// A model file and its ONNX metadata, read once.
#[derive(Clone, Debug)]
pub struct ModelFile {
    pub path: PathBuf,
    pub metadata: HashMap<String, String>,
}

impl ModelFile {
    /// Reads the metadata of the model at `path`.
    pub fn read(path: &Path) -> Result<ModelFile> {
        if !path.is_file() {
            return Err(Error::Model(format!(
                "model file {} not found (set --model or PLPP_MODEL)",
                path.display()
            )));
        }
        Ok(ModelFile {
            path: path.to_path_buf(),
            metadata: onnx_metadata::read(path)?,
        })
    }

    /// The model contract in the metadata.
    pub fn contract(&self) -> Result<ModelInfo> {
        ModelInfo::from_metadata(&self.path.display().to_string(), |k| {
            self.metadata.get(k).cloned()
        })
    }

    /// The file OpenVINO runs for this model: its variant when the
    /// metadata names one, else itself.
    pub fn openvino_variant(self) -> Result<ModelFile> {
        let Some(name) = self.metadata.get(OPENVINO_VARIANT_KEY) else {
            return Ok(self);
        };
        let plain = !name.is_empty()
            && name != "."
            && name != ".."
            && Path::new(name).file_name() == Some(std::ffi::OsStr::new(name));
        if !plain {
            return Err(Error::Model(format!(
                "{}: metadata {OPENVINO_VARIANT_KEY} = {name:?} must be a file name in the model's folder",
                self.path.display()
            )));
        }
        let sibling = self
            .path
            .parent()
            .unwrap_or_else(|| Path::new("."))
            .join(name);
        let variant = ModelFile::read(&sibling).map_err(|e| {
            Error::Model(format!(
                "{}: its OpenVINO variant ({OPENVINO_VARIANT_KEY} = {name}) cannot be read: {e}",
                self.path.display()
            ))
        })?;
        let (want, got) = (self.contract()?, variant.contract()?);
        if want != got {
            return Err(Error::Model(format!(
                "{}: its OpenVINO variant {} has another contract ({got:?} against {want:?})",
                self.path.display(),
                sibling.display()
            )));
        }
        Ok(variant)
    }

    /// The file name alone, for replies that should not show server paths.
    pub fn file_name(&self) -> String {
        file_name(&self.path)
    }
}

/// The last component of `path`, lossily as UTF-8.
pub(crate) fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// A copy of the tiny model named `name` in `dir` with `entries` added to
/// its metadata (for the unit tests here and of the backend choice).
#[cfg(test)]
pub(crate) fn tiny_with(dir: &Path, name: &str, entries: &[(&str, &str)]) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let bytes = std::fs::read(root.join("models/tiny_random.onnx")).unwrap();
    let path = dir.join(name);
    std::fs::write(&path, onnx_metadata::with_entries(&bytes, entries)).unwrap();
    path
}

#[cfg(test)]
mod tests {
    use super::*;

    fn resolve(path: &Path) -> Result<PathBuf> {
        ModelFile::read(path)?.openvino_variant().map(|f| f.path)
    }

    #[test]
    fn a_model_without_the_key_runs_itself() {
        let dir = tempfile::tempdir().unwrap();
        let a = tiny_with(dir.path(), "a.onnx", &[]);
        assert_eq!(resolve(&a).unwrap(), a);
    }

    #[test]
    fn the_variant_is_the_named_sibling_and_its_own_key_is_not_followed() {
        let dir = tempfile::tempdir().unwrap();
        let a = tiny_with(dir.path(), "a.onnx", &[(OPENVINO_VARIANT_KEY, "b.onnx")]);
        let b = tiny_with(dir.path(), "b.onnx", &[(OPENVINO_VARIANT_KEY, "c.onnx")]);
        tiny_with(dir.path(), "c.onnx", &[]);
        assert_eq!(resolve(&a).unwrap(), b);
        let f = ModelFile::read(&a).unwrap().openvino_variant().unwrap();
        assert_eq!(f.file_name(), "b.onnx");
        assert_eq!(
            f.metadata.get(OPENVINO_VARIANT_KEY).map(String::as_str),
            Some("c.onnx"),
            "the metadata is the variant's"
        );
    }

    #[test]
    fn refuses_a_path_a_missing_file_and_another_contract_naming_the_problem() {
        let dir = tempfile::tempdir().unwrap();
        for bad in ["../b.onnx", "sub/b.onnx", "/tmp/b.onnx", "..", ""] {
            let a = tiny_with(dir.path(), "a.onnx", &[(OPENVINO_VARIANT_KEY, bad)]);
            let e = resolve(&a).unwrap_err().to_string();
            assert!(
                e.contains(OPENVINO_VARIANT_KEY) && e.contains("must be a file name"),
                "{bad}: {e}"
            );
        }
        let a = tiny_with(dir.path(), "a.onnx", &[(OPENVINO_VARIANT_KEY, "gone.onnx")]);
        let e = resolve(&a).unwrap_err().to_string();
        assert!(
            e.contains("gone.onnx") && e.contains("cannot be read"),
            "{e}"
        );
        let a = tiny_with(dir.path(), "a.onnx", &[(OPENVINO_VARIANT_KEY, "b.onnx")]);
        tiny_with(dir.path(), "b.onnx", &[("depth_max", "80.0")]);
        let e = resolve(&a).unwrap_err().to_string();
        assert!(
            e.contains("another contract") && e.contains("b.onnx"),
            "{e}"
        );
    }
}
