//! One error type for every format; each variant names where the problem is.

use std::path::PathBuf;

/// An error reading, validating or writing one of deckwatch's files.
#[derive(Debug, thiserror::Error)]
pub enum ProtoError {
    /// The file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The file is not valid TOML, or does not match the schema (missing or
    /// unknown key, wrong type). `message` carries the parser's line/column.
    #[error("{}: {message}", path.display())]
    Parse { path: PathBuf, message: String },
    /// A field holds a value that is well-typed but not acceptable.
    #[error("{}: field `{field}`: {message}", path.display())]
    Invalid {
        path: PathBuf,
        field: String,
        message: String,
    },
    /// A line of a table file is malformed.
    #[error("{}:{line}: {message}", path.display())]
    Line {
        path: PathBuf,
        line: usize,
        message: String,
    },
    /// The file is of a format major version this reader does not know.
    #[error("{}: format `{format}` version {found} is not supported (this build reads {supported})", path.display())]
    Version {
        path: PathBuf,
        format: String,
        found: String,
        supported: String,
    },
}

impl ProtoError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }

    pub(crate) fn invalid(
        path: impl Into<PathBuf>,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Self::Invalid {
            path: path.into(),
            field: field.into(),
            message: message.into(),
        }
    }

    pub(crate) fn line(path: impl Into<PathBuf>, line: usize, message: impl Into<String>) -> Self {
        Self::Line {
            path: path.into(),
            line,
            message: message.into(),
        }
    }

    /// The field an [`ProtoError::Invalid`] error is about, if any.
    pub fn field(&self) -> Option<&str> {
        match self {
            Self::Invalid { field, .. } => Some(field),
            _ => None,
        }
    }
}
