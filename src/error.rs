//! The library's typed errors. Every message names the file (when there is one) and the problem
//! in one line; the I/O or decoder error behind it, when there is one, is kept as its
//! [`source`](std::error::Error::source) for programs that want to look at it.

use std::path::PathBuf;

/// The error behind a [`DmeError`]: an I/O, decoder or encoder error.
pub type Source = Box<dyn std::error::Error + Send + Sync + 'static>;

/// What went wrong, and with which file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DmeError {
    /// A file that cannot be read as what it should be (photograph, map, dataset image).
    #[error("{path}: {message}")]
    Input {
        /// The file.
        path: PathBuf,
        /// What is wrong with it, in a few words.
        message: String,
        /// The I/O or decoder error, when there is one.
        #[source]
        source: Option<Source>,
    },

    /// A file or folder that cannot be written.
    #[error("{path}: cannot write: {message}")]
    Output {
        /// The file or folder.
        path: PathBuf,
        /// Why, in a few words.
        message: String,
        /// The I/O or encoder error, when there is one.
        #[source]
        source: Option<Source>,
    },

    /// A model file that cannot be used (corrupt, another format version, wrong kind).
    #[error("{path}: {message}")]
    Model {
        /// The model file.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
        /// The I/O error, when there is one.
        #[source]
        source: Option<Source>,
    },

    /// A dataset folder whose manifest or files do not make a dataset.
    #[error("{path}: malformed dataset: {message}")]
    Dataset {
        /// The dataset's folder or manifest.
        path: PathBuf,
        /// What is wrong.
        message: String,
        /// The I/O or parser error, when there is one.
        #[source]
        source: Option<Source>,
    },

    /// An image of a size the estimators cannot work on.
    #[error("image is {width}×{height}: {message}")]
    ImageSize {
        /// Its width in pixels.
        width: usize,
        /// Its height in pixels.
        height: usize,
        /// What is wrong with that size.
        message: String,
    },

    /// Settings that contradict each other or are out of range.
    #[error("invalid configuration: {0}")]
    Config(String),

    /// Anything else, said in one line.
    #[error("{0}")]
    Other(String),
}

impl DmeError {
    /// [`DmeError::Input`] without a source.
    pub fn input(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        DmeError::Input {
            path: path.into(),
            message: message.into(),
            source: None,
        }
    }

    /// [`DmeError::Output`] without a source.
    pub fn output(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        DmeError::Output {
            path: path.into(),
            message: message.into(),
            source: None,
        }
    }

    /// [`DmeError::Model`] without a source.
    pub fn model(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        DmeError::Model {
            path: path.into(),
            message: message.into(),
            source: None,
        }
    }

    /// [`DmeError::Dataset`] without a source.
    pub fn dataset(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        DmeError::Dataset {
            path: path.into(),
            message: message.into(),
            source: None,
        }
    }

    /// The same error, caused by `source` (kept for [`std::error::Error::source`]; the message
    /// already says what it means). Errors without a file keep no source.
    pub fn with_source(mut self, source: impl Into<Source>) -> Self {
        match &mut self {
            DmeError::Input { source: s, .. }
            | DmeError::Output { source: s, .. }
            | DmeError::Model { source: s, .. }
            | DmeError::Dataset { source: s, .. } => *s = Some(source.into()),
            _ => {}
        }
        self
    }
}

/// The library's result type.
pub type Result<T, E = DmeError> = std::result::Result<T, E>;

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error as _;

    #[test]
    fn the_source_is_kept_and_the_message_stays_one_line() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "gone");
        let e = DmeError::input("a.png", "no such file").with_source(io);
        assert_eq!(e.to_string(), "a.png: no such file");
        let source = e.source().expect("a source");
        let io = source
            .downcast_ref::<std::io::Error>()
            .expect("an io::Error");
        assert_eq!(io.kind(), std::io::ErrorKind::NotFound);
        assert!(DmeError::Config("x".into())
            .with_source(std::fmt::Error)
            .source()
            .is_none());
    }
}
