//! Writing a file so that it is either absent or complete: the bytes go to
//! a temporary name in the same folder (`.NAME.tmp`), which is then renamed
//! over the final name. A rename within one folder is atomic on POSIX file
//! systems, so a job killed at any moment leaves at most a stale temporary
//! file, never a truncated output; [`remove_stale`] clears those before a
//! rerun redoes the frame.
//!
//! Invariant: no two processes of a correctly configured job write the same
//! final name (shards own disjoint frames, and the job-level files carry the
//! shard in their names), so the fixed temporary name cannot be shared.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};

/// The temporary name of `path`: `.NAME.tmp` in the same folder.
pub(crate) fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp"))
}

/// Writes `bytes` to `path` through its temporary name. The data is not
/// synced to the device: a killed process loses nothing that was renamed
/// (the page cache survives it); only a power cut could.
pub(crate) fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = temp_path(path);
    let mut f = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
    f.write_all(bytes).map_err(|e| Error::io(&tmp, e))?;
    drop(f);
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// Removes the temporary file of `path` left by a killed run, if any.
pub(crate) fn remove_stale(path: &Path) -> Result<()> {
    let tmp = temp_path(path);
    match std::fs::remove_file(&tmp) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(Error::io(&tmp, e)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_through_a_temporary_name_and_clears_stale_ones() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.bin");
        assert_eq!(temp_path(&p), dir.path().join(".a.bin.tmp"));
        std::fs::write(temp_path(&p), b"stale").unwrap();
        remove_stale(&p).unwrap();
        assert!(!temp_path(&p).exists());
        remove_stale(&p).unwrap();
        write(&p, b"hello").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"hello");
        assert!(!temp_path(&p).exists());
    }
}
