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
//! [`obstacle_memory`] (Eq. 14), [`flatness`] (Eq. 13–14), [`pipeline`],
//! then [`export`], [`beam_log`] and [`npy`] (docs/interfaces.md),
//! [`checkpoint`] and [`datasets`]; [`state_gate`] is the rule feeding the
//! samples that makes a run replayable exactly. [`error`] holds
//! [`MapperError`]. No module imports one that imports it back, and none
//! reaches up into this root.

pub mod beam_log;
pub mod checkpoint;
pub mod daf;
pub mod datasets;
pub mod edge_filter;
pub mod error;
pub mod error_budget;
pub mod export;
pub mod flatness;
pub mod frames;
pub mod grid;
pub mod history;
pub mod npy;
pub mod obstacle_memory;
pub mod pipeline;
pub mod smoothing;
pub mod state_gate;

pub use beam_log::BeamLog;
pub use checkpoint::CheckpointError;
pub use error::MapperError;
pub use export::{MapExport, MapMeta, read_map_export, write_map_export};
pub use flatness::PlanarPose;
pub use grid::{ElevationGrid, GridScanStats};
pub use history::PushError;
pub use pipeline::{BeamCounts, BeamDecision, Mapper, MapperCounters, ScanReport};
