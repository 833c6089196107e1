//! The `metadata_props` of an ONNX file, read without a runtime: the model
//! contract must be checkable by every backend, and OpenVINO does not
//! expose ONNX metadata. Only field 14 of `ModelProto` is decoded; prost
//! skips the graph and the weights by their length prefixes.

use std::collections::HashMap;
use std::path::Path;

use crate::error::{Error, Result};

#[derive(Clone, PartialEq, prost::Message)]
struct ModelProto {
    #[prost(message, repeated, tag = "14")]
    metadata_props: Vec<StringStringEntry>,
}

#[derive(Clone, PartialEq, prost::Message)]
struct StringStringEntry {
    #[prost(string, tag = "1")]
    key: String,
    #[prost(string, tag = "2")]
    value: String,
}

/// The key-value metadata of the ONNX model at `path`.
pub fn read(path: &Path) -> Result<HashMap<String, String>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let model: ModelProto = prost::Message::decode(bytes.as_slice())
        .map_err(|e| Error::Model(format!("{}: not an ONNX model: {e}", path.display())))?;
    Ok(model
        .metadata_props
        .into_iter()
        .map(|e| (e.key, e.value))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_the_contract_of_the_committed_models() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let md = read(&root.join("models/tiny_random.onnx")).unwrap();
        assert_eq!(md.get("name").map(String::as_str), Some("tiny-random"));
        let info = crate::stereo::ModelInfo::from_metadata("tiny", |k| md.get(k).cloned()).unwrap();
        assert_eq!((info.input_width, info.input_height), (1248, 384));
        let md = read(&root.join("tests/data/tiny_missing_metadata.onnx")).unwrap();
        assert!(!md.contains_key("padding"));
        assert!(read(&root.join("Cargo.toml")).is_err());
    }
}
