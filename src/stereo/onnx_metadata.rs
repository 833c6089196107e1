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

/// `model` (a serialized ONNX model) with `entries` added to its metadata.
/// A serialized protobuf message followed by more fields is that message
/// with the fields merged in, so the graph and weights are untouched; a key
/// given twice reads as its last value. For tests and tools that derive a
/// model file from another (the model tooling in `model/` edits metadata
/// with `model/set_metadata.py`).
pub fn with_entries(model: &[u8], entries: &[(&str, &str)]) -> Vec<u8> {
    let props = ModelProto {
        metadata_props: entries
            .iter()
            .map(|(k, v)| StringStringEntry {
                key: k.to_string(),
                value: v.to_string(),
            })
            .collect(),
    };
    let mut out = model.to_vec();
    out.extend(prost::Message::encode_to_vec(&props));
    out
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

    #[test]
    fn added_entries_are_read_back_and_override_earlier_ones() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let bytes = std::fs::read(root.join("models/tiny_random.onnx")).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.onnx");
        std::fs::write(
            &path,
            with_entries(&bytes, &[("name", "other"), ("x", "1")]),
        )
        .unwrap();
        let md = read(&path).unwrap();
        assert_eq!(md.get("name").map(String::as_str), Some("other"));
        assert_eq!(md.get("x").map(String::as_str), Some("1"));
        assert_eq!(md.get("kind").map(String::as_str), Some("psmnet"));
    }
}
