//! The mapping core's error type (its non-hot-path operations: files,
//! exports, checkpoints).

use crate::checkpoint::CheckpointError;
use crate::npy;

/// Errors of the mapping core's non-hot-path operations.
#[derive(Debug, thiserror::Error)]
pub enum MapperError {
    #[error(transparent)]
    Config(#[from] tilt3d_config::ConfigError),
    #[error("{path}: {source}")]
    Io { path: std::path::PathBuf, source: std::io::Error },
    #[error(transparent)]
    File(#[from] tilt3d_files::FileError),
    #[error(transparent)]
    Npy(#[from] npy::NpyError),
    #[error("{path}: {message}")]
    Json { path: std::path::PathBuf, message: String },
    #[error("{path}: {message}")]
    Export { path: std::path::PathBuf, message: String },
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error("{path}: {source}")]
    CheckpointFile { path: std::path::PathBuf, source: CheckpointError },
    #[error("scan {seq} has {got} beams, the beam log's rows have {expected}")]
    BeamLogWidth { seq: u64, expected: usize, got: usize },
}
