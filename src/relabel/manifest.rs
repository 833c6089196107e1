//! `relabel.json`: the settings that determine a job's outputs (model,
//! backend and precision, landmark source, GDC options, cloud settings).
//! A rerun that resumes into a folder made with other settings would mix
//! two datasets, so it is refused unless `--overwrite` redoes every frame.

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::atomic;
use crate::error::{Error, Result};

/// The model a job ran: the in-process backend's, or what the servers
/// answer to `GetModelInfo`.
#[derive(Clone, Debug, Serialize)]
pub struct ModelUsed {
    pub name: String,
    pub version: String,
    pub backend: String,
    pub precision: String,
    /// The model file the backend runs (a variant of the one asked for, for OpenVINO).
    pub model_file: String,
}

/// The file of a job (`relabel.json`, or `relabel.shard-I-of-N.json`).
pub(crate) fn path(out: &Path, shard_suffix: &str) -> PathBuf {
    out.join(format!("relabel{shard_suffix}.json"))
}

/// Writes `settings` as the folder's manifest, or checks it against the
/// one there. With `overwrite` the old one is replaced.
pub(crate) fn check_or_write<T: Serialize>(
    file: &Path,
    settings: &T,
    overwrite: bool,
) -> Result<()> {
    let ours = serde_json::to_value(settings)
        .map_err(|e| Error::Internal(format!("manifest JSON: {e}")))?;
    if !overwrite {
        match std::fs::read(file) {
            Ok(bytes) => {
                let theirs: serde_json::Value = serde_json::from_slice(&bytes).map_err(|e| {
                    Error::invalid(file.display().to_string(), format!("not JSON: {e}"))
                })?;
                if theirs == ours {
                    return Ok(());
                }
                let differ = differing_keys(&theirs, &ours);
                return Err(Error::invalid(
                    "out",
                    format!(
                        "{} was made with other settings ({}): rerun with --overwrite to redo it, or use another folder",
                        file.display(),
                        differ.join(", ")
                    ),
                ));
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(Error::io(file, e)),
        }
    }
    let mut bytes = serde_json::to_vec_pretty(&ours)
        .map_err(|e| Error::Internal(format!("manifest JSON: {e}")))?;
    bytes.push(b'\n');
    atomic::write(file, &bytes)
}

/// The top-level keys whose values differ (or all, for non-objects).
fn differing_keys(a: &serde_json::Value, b: &serde_json::Value) -> Vec<String> {
    match (a, b) {
        (serde_json::Value::Object(x), serde_json::Value::Object(y)) => {
            let mut keys: Vec<String> = x
                .keys()
                .chain(y.keys())
                .filter(|k| x.get(*k) != y.get(*k))
                .cloned()
                .collect();
            keys.sort();
            keys.dedup();
            keys
        }
        _ => vec!["everything".into()],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_settings_resume_other_settings_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let f = path(dir.path(), "");
        let a = serde_json::json!({"model": "m", "gdc": {"k": 10}});
        let b = serde_json::json!({"model": "m", "gdc": {"k": 12}});
        check_or_write(&f, &a, false).unwrap();
        check_or_write(&f, &a, false).unwrap();
        let e = check_or_write(&f, &b, false).unwrap_err().to_string();
        assert!(
            e.contains("gdc") && e.contains("--overwrite") && !e.contains("model,"),
            "{e}"
        );
        check_or_write(&f, &b, true).unwrap();
        check_or_write(&f, &b, false).unwrap();
    }
}
