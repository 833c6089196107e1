//! Frames that failed: which stage, why. A failed frame is appended to
//! `failures.jsonl` (`{"id", "stage", "error"}` a line) and the job goes
//! on. The file is started afresh by every run, because every run retries
//! the frames that failed before: it lists the failures of the latest run.
//! Lines are written by the last pipeline stage, in frame order, so the
//! file is the same however the stages overlapped.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::error::{Error, Result};

/// Where a frame failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    /// Reading or decoding the stereo pair.
    Image,
    Calibration,
    /// Reading the full scan or the sparse scan.
    Lidar,
    Model,
    Gdc,
    /// Encoding or writing the outputs.
    Write,
}

/// A frame's failure.
#[derive(Debug)]
pub struct FrameFailure {
    pub id: String,
    pub stage: Stage,
    pub error: Error,
}

impl FrameFailure {
    pub fn new(id: &str, stage: Stage, error: Error) -> FrameFailure {
        FrameFailure {
            id: id.to_string(),
            stage,
            error,
        }
    }
}

#[derive(Serialize)]
struct Line<'a> {
    id: &'a str,
    stage: Stage,
    error: String,
}

/// The open failures file.
pub(crate) struct FailureLog {
    path: PathBuf,
    file: std::fs::File,
    count: usize,
}

impl FailureLog {
    /// Creates (truncates) `path`.
    pub(crate) fn create(path: &Path) -> Result<FailureLog> {
        let file = std::fs::File::create(path).map_err(|e| Error::io(path, e))?;
        Ok(FailureLog {
            path: path.to_path_buf(),
            file,
            count: 0,
        })
    }

    /// Appends one failure and flushes it, so a killed job keeps it.
    pub(crate) fn record(&mut self, f: &FrameFailure) -> Result<()> {
        let line = Line {
            id: &f.id,
            stage: f.stage,
            error: f.error.to_string(),
        };
        let mut text = serde_json::to_string(&line)
            .map_err(|e| Error::Internal(format!("failure line: {e}")))?;
        text.push('\n');
        self.file
            .write_all(text.as_bytes())
            .and_then(|_| self.file.flush())
            .map_err(|e| Error::io(&self.path, e))?;
        self.count += 1;
        Ok(())
    }

    pub(crate) fn count(&self) -> usize {
        self.count
    }
}
