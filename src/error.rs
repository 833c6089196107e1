//! The library's one error type. Every variant says which input was wrong and
//! why, so the service can map it to a status code in exactly one place.

use std::path::PathBuf;

/// Errors of the plpp library.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An input value is malformed or out of range. `field` names the input
    /// (a request field, or `file: key` for calibration files).
    #[error("invalid {field}: {reason}")]
    Invalid { field: String, reason: String },
    /// Reading or writing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The queue in front of the model is full.
    #[error("overloaded: {0}")]
    Overloaded(String),
    /// The server holds as much as it may of something a new request would
    /// add to (the response bytes its clients have not read yet).
    #[error("unavailable: {0}")]
    Unavailable(String),
    /// The request's deadline passed before its work started.
    #[error("deadline exceeded: {0}")]
    DeadlineExceeded(String),
    /// The client did not send its request within the read timeout.
    #[error("request timeout: {0}")]
    ReadTimeout(String),
    /// The stereo model failed to load or run.
    #[error("model: {0}")]
    Model(String),
    /// A failure that is neither the caller's nor the model's: a worker
    /// that panicked or stopped, a server that could not start.
    #[error("internal: {0}")]
    Internal(String),
}

impl Error {
    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Invalid {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// An [`Error::Invalid`] naming `field` unless the map `what` has the
    /// size `want` of the map `against` (sizes as width x height).
    pub fn check_size(
        field: &str,
        (what, got): (&str, (usize, usize)),
        (against, want): (&str, (usize, usize)),
    ) -> Result<()> {
        if got == want {
            return Ok(());
        }
        Err(Error::invalid(
            field,
            format!(
                "{what} is {}x{} but {against} is {}x{}",
                got.0, got.1, want.0, want.1
            ),
        ))
    }

    /// Wraps an I/O error with the path it concerns.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}

/// Result with the library's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;
