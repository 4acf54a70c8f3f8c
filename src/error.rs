//! The library's typed errors. Every message names the file (when there is one) and the problem.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DmeError {
    #[error("{path}: {message}")]
    Input { path: PathBuf, message: String },

    #[error("{path}: cannot write: {message}")]
    Output { path: PathBuf, message: String },

    #[error("{path}: {message}")]
    Model { path: PathBuf, message: String },

    #[error("{path}: malformed dataset: {message}")]
    Dataset { path: PathBuf, message: String },

    #[error("image is {width}×{height}: {message}")]
    ImageSize {
        width: usize,
        height: usize,
        message: String,
    },

    #[error("invalid configuration: {0}")]
    Config(String),

    #[error("{0}")]
    Other(String),
}

impl DmeError {
    pub fn input(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        DmeError::Input {
            path: path.into(),
            message: message.into(),
        }
    }
    pub fn output(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        DmeError::Output {
            path: path.into(),
            message: message.into(),
        }
    }
    pub fn model(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        DmeError::Model {
            path: path.into(),
            message: message.into(),
        }
    }
    pub fn dataset(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        DmeError::Dataset {
            path: path.into(),
            message: message.into(),
        }
    }
}

pub type Result<T, E = DmeError> = std::result::Result<T, E>;
