//! The error type of every reader and writer in this crate: each names the file, and where it
//! applies the 1-based line and the field that was wrong.
use std::path::PathBuf;

/// What went wrong reading or writing a data file.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// The file could not be opened, read or written.
    #[error("{path}: {source}", path = path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// A field held something that is not what the format allows.
    #[error("{path}:{line}: field `{field}`: {message} (found {found:?})", path = path.display())]
    Field {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// Name of the column or JSON field.
        field: String,
        /// What was found there (possibly shortened).
        found: String,
        /// What is wrong with it.
        message: String,
    },
    /// A line of the file does not have the shape of the format (header, column count...).
    #[error("{path}:{line}: {message}", path = path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// 1-based line number (0 when it concerns the whole file).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A JSON file does not parse or does not have the expected fields.
    #[error("{path}:{line}:{column}: {source}", path = path.display(), line = source.line(), column = source.column())]
    Json {
        /// The file.
        path: PathBuf,
        /// serde_json's error, which carries line and column.
        #[source]
        source: serde_json::Error,
    },
}

/// The result type of this crate.
pub type Result<T> = std::result::Result<T, DataError>;

impl DataError {
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        DataError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    pub(crate) fn field(
        path: &std::path::Path,
        line: usize,
        field: impl Into<String>,
        found: &str,
        message: impl Into<String>,
    ) -> Self {
        let found: String = found.chars().take(60).collect();
        DataError::Field {
            path: path.to_path_buf(),
            line,
            field: field.into(),
            found,
            message: message.into(),
        }
    }

    pub(crate) fn format(path: &std::path::Path, line: usize, message: impl Into<String>) -> Self {
        DataError::Format {
            path: path.to_path_buf(),
            line,
            message: message.into(),
        }
    }
}
