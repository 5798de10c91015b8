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
pub mod stats;
pub mod transport;

use std::path::PathBuf;

/// Where a result goes without `--json`: `<target>/tilt3d-bench/<bench>-<unix time>.json`,
/// beside the build (the binary is `<target>/<profile>/tilt3d-bench`), never in the source tree.
pub fn default_json_path(bench: &str) -> PathBuf {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let base = std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().and_then(|d| d.parent()).map(|d| d.join("tilt3d-bench")))
        .unwrap_or_else(|| std::env::temp_dir().join("tilt3d-bench"));
    base.join(format!("{bench}-{secs}.json"))
}

/// Prefix of every iceoryx2 group the bench creates (`t3dbench_<pid>_`).
pub const RUN_PREFIX: &str = "t3dbench_";

/// Removes what a per-run iceoryx2 group leaves in /dev/shm once all its
/// nodes are gone: the global management segment (named per prefix and
/// version) outlives the nodes by design. Only touches names with the
/// bench's own `prefix` (which carries this process's id).
pub fn remove_run_shm(prefix: &str) {
    if !prefix.starts_with(RUN_PREFIX) || prefix.len() <= RUN_PREFIX.len() {
        return;
    }
    let Ok(dir) = std::fs::read_dir("/dev/shm") else { return };
    for e in dir.flatten() {
        if e.file_name().to_str().is_some_and(|n| n.starts_with(prefix)) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// Writes `value` as pretty JSON to `path`, creating its directory.
pub fn write_json(path: &std::path::Path, value: &impl serde::Serialize) -> anyhow::Result<()> {
    use anyhow::Context;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let text = serde_json::to_string_pretty(value)?;
    std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))
}
