//! The one error type of the `data` crate: every message names the file or value at fault
//! and what was expected.

use std::path::{Path, PathBuf};

/// Errors from reading, validating and writing data.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// An I/O failure on a named path. The I/O error is part of the message, not a `source`:
    /// a chain printer (`{:#}`) would otherwise repeat it.
    #[error("{path}: {error}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What the system said.
        error: std::io::Error,
    },
    /// A file whose content is not what was expected.
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong with its content.
        message: String,
    },
    /// A value (argument, configuration entry, pose...) that is out of range or inconsistent.
    #[error("{0}")]
    Invalid(String),
}

impl DataError {
    /// An I/O failure on `path`.
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.as_ref().to_path_buf(),
            error: source,
        }
    }

    /// A file whose content is not what was expected.
    pub fn format(path: impl AsRef<Path>, message: impl Into<String>) -> Self {
        Self::Format {
            path: path.as_ref().to_path_buf(),
            message: message.into(),
        }
    }

    /// A value out of range or inconsistent; `message` names it and what was expected.
    pub fn invalid(message: impl Into<String>) -> Self {
        Self::Invalid(message.into())
    }
}

/// The result of the data crate's operations.
pub type Result<T> = std::result::Result<T, DataError>;

/// The message, for the callers that report errors as text.
impl From<DataError> for String {
    fn from(e: DataError) -> Self {
        e.to_string()
    }
}

/// A name that is none of a choice's values (a split, ...).
impl From<morefusion_choice::UnknownChoice> for DataError {
    fn from(e: morefusion_choice::UnknownChoice) -> Self {
        Self::Invalid(e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn io_errors_print_the_os_error_once_in_a_chain() {
        let e = DataError::io(
            "/no/such/file.png",
            std::io::Error::from(std::io::ErrorKind::NotFound),
        );
        let chain = format!("{:#}", anyhow::Error::new(e));
        assert!(chain.starts_with("/no/such/file.png: "), "{chain}");
        assert_eq!(chain.matches("not found").count(), 1, "{chain}");
    }
}
