//! Loaders for the real data sets in `shared/data` (data/README.md), shared
//! by tests and the replay tool.

pub mod tdtk;

/// Why a data file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{path}: {source}")]
    Io { path: std::path::PathBuf, source: std::io::Error },
    #[error("{origin} line {line}: {message}")]
    Parse { origin: String, line: usize, message: String },
}
