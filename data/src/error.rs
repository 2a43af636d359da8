//! The one error type of the `data` crate: every message names the file or value at fault
//! and what was expected.

use std::path::{Path, PathBuf};

/// Errors from reading, validating and writing data.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// An I/O failure on a named path.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A file whose content is not what was expected.
    #[error("{path}: {message}")]
    Format { path: PathBuf, message: String },
    /// A value (argument, configuration entry, pose...) that is out of range or inconsistent.
    #[error("{0}")]
    Invalid(String),
}

impl DataError {
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.as_ref().to_path_buf(),
            source,
        }
    }

    pub fn format(path: impl AsRef<Path>, message: impl Into<String>) -> Self {
        Self::Format {
            path: path.as_ref().to_path_buf(),
            message: message.into(),
        }
    }

    pub fn invalid(message: impl Into<String>) -> Self {
        Self::Invalid(message.into())
    }
}

pub type Result<T> = std::result::Result<T, DataError>;
