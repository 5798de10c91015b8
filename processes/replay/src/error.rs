//! Why a replay fails.

use std::path::PathBuf;

use tilt3d_mapper::MapperError;
use tilt3d_mapper::datasets::DatasetError;

/// Why a replay failed. Every variant names the file (and line) at fault.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error(transparent)]
    Config(#[from] tilt3d_config::ConfigError),
    #[error(transparent)]
    Mapper(#[from] MapperError),
    #[error(transparent)]
    Render(#[from] tilt3d_render::RenderError),
    #[error(transparent)]
    Viz(#[from] tilt3d_viz::VizError),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    File(#[from] tilt3d_files::FileError),
    #[error("{origin}: {message}")]
    Input { origin: String, message: String },
}
