//! tilt3d mapping core (docs/system.md §4–§10): a pure library, no IPC and no
//! I/O in the per-scan path. The process binary, the simulator and the
//! replay tool drive it through [`Mapper`]:
//!
//! ```text
//! push_turntable / push_pose  (≥ 200 / 100 Hz)
//! process_scan(scan i+1) → report of scan i   (one scan of DAF delay)
//! front_strip_verdict() / fill_local_tile(&mut tile)   (each cycle)
//! export_map(dir) / save_checkpoint(path) / flush()     (on demand, at exit)
//! ```
//!
//! Modules follow the processing order: [`frames`] (Eq. 1–3, 6–7),
//! [`error_budget`] (Eq. 4–5), [`history`] (state at each beam's time),
//! [`daf`] (Eq. 9–11), [`grid`] (Eq. 8), [`smoothing`] (Eq. 12),
//! [`flatness`] (Eq. 13–14), [`pipeline`], then [`export`] and [`npy`]
//! (docs/interfaces.md), [`checkpoint`] and [`datasets`]; [`state_gate`] is the
//! rule feeding the samples that makes a run replayable exactly.

pub mod checkpoint;
pub mod daf;
pub mod datasets;
pub mod edge_filter;
pub mod error_budget;
pub mod export;
pub mod flatness;
pub mod frames;
pub mod grid;
pub mod history;
pub mod npy;
pub mod pipeline;
pub mod smoothing;
pub mod state_gate;

pub use checkpoint::CheckpointError;
pub use export::{BeamLog, MapExport, MapMeta, read_map_export, write_map_export};
pub use flatness::PlanarPose;
pub use grid::{ElevationGrid, GridScanStats};
pub use history::PushError;
pub use pipeline::{BeamCounts, BeamDecision, Mapper, MapperCounters, ScanReport};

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
