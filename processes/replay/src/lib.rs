//! tilt3d-replay: real scanner logs through the same DAF (Eq. 9–11) and
//! mapping core (Eq. 1–8, 12–14) as the robot, via [`tilt3d_mapper::Mapper`].
//!
//! Two kinds of log:
//! - [`tdtk`]: a 3DTK nodding-LMS sweep (`scanNNN_ranges_cm.txt`, placed in
//!   the world by `scanNNN.frames` or `scanNNN.pose`); the tilt slices are
//!   the DAF's scan index i, the beams its j;
//! - [`carmen`]: a 2-D CARMEN log (FLASER lines, gzip or plain), mapped as
//!   a horizontal scan plane at the scanner's height at each logged pose;
//! - [`mcap`]: a tilt3d MCAP recording of the live group (raw scans, poses,
//!   turntable states), re-run deterministically and compared with the
//!   map tiles the live mapper published.
//!
//! Both write into one output directory (docs/interfaces.md):
//! - the map export `elevation.npy`, `obstacle.npy`, `meta.json` (world
//!   frame: x forward, y left, z up; 3DTK's left-handed frame is converted);
//! - the beam decisions `beams_seq.npy`, `beams_range_cm.npy`,
//!   `beams_decision.npy` (one row per scan, as wide as the log's scans:
//!   360 for 3DTK, 361 for the csail log);
//! - `robot_path.npy` (float32 (K, 3): x_m, y_m, heading_deg of each scan's
//!   pose, which tilt3d-render draws);
//! - `map.png` (tilt3d-render);
//! - `points.ply`: the world points of the beams the DAF accepted (green)
//!   and rejected (red), binary little-endian, see [`ply`];
//! - `replay.json`: what was replayed, the settings the replay imposed on
//!   the configuration, the mapper's counters.

mod attitude;
pub mod carmen;
mod drive;
mod error;
pub mod mcap;
mod outputs;
pub mod ply;
pub mod rosbag;
pub mod tdtk;

pub use attitude::eq6_angles_deg;
pub use drive::Progress;
pub use error::ReplayError;
pub use outputs::{PATH_FILE, PLY_FILE, PNG_FILE, ReplaySummary, SUMMARY_FILE};
