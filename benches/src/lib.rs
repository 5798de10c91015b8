//! `tilt3d-bench`: measurements of the tilt3d IPC on the machine it runs on.
//!
//! - [`transport`]: iceoryx2 against a Unix-domain-socket + serde baseline
//!   (and the same socket with raw bytes), between two real processes,
//!   same core and cross core, for a scan packet, a grid tile and a whole
//!   300 × 300 map layer; blocking, event-driven wake-ups on both sides.
//! - [`latency`]: the running process group on the simulator, started
//!   through `tilt3d-launch`, measured per stage from the stamps the wire
//!   types carry: scanner, iceoryx2 hop, mapper (with the one-scan DAF delay
//!   reported on its own), and the 40 ms cycle's jitter and missed deadlines;
//!   idle, under a CPU hog, and under the hog with the project's real-time
//!   settings.
//!
//! Every run prints a table and writes JSON with the machine it ran on
//! (cores, CPU model, kernel, load). Numbers from different runs are not
//! comparable on a shared 2-core VM (docs/iceoryx2-notes.md §2.2): compare within
//! one run.
//!
//! # How to run
//!
//! Transport (≈ 1 min with the defaults: 2 s per transport, payload and
//! placement):
//!
//! ```text
//! cargo run --release -p tilt3d-bench -- transport
//! ```
//!
//! Group latency, 60 s measured (started by `cargo run`, the bench first
//! builds the group's binaries with the same cargo and profile, then runs
//! `tilt3d-launch` from beside itself; add `--mode hog`, `--mode rt` (the hog
//! with the real-time settings) or `--mode rt-idle` (the settings alone)):
//!
//! ```text
//! cargo run --release -p tilt3d-bench -- latency --seconds 60
//! ```
//!
//! `--json FILE` chooses where the JSON goes (default
//! `<target>/tilt3d-bench/<bench>-<unix time>.json`); `--help` on each
//! subcommand lists the rest. `--mode hog` and `--mode rt` need `stress-ng`
//! (installed with apt-get when missing and the bench runs as root); `rt`
//! and `rt-idle` need the permission to use SCHED_FIFO (root or an rtprio limit).

pub mod latency;
pub mod machine;
pub mod results;
pub mod shm;
pub mod stats;
pub mod transport;

pub use results::{default_json_path, write_json};
pub use shm::{RUN_PREFIX, remove_run_shm};
