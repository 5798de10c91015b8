//! Settings every process shares: IPC, logging, real-time; and the pose process.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::validate::{Validate, Violations};

/// iceoryx2 settings of the process group. Every process of one group must
/// use the same `root_path` and `prefix`; tests give each run its own.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IpcConfig {
    /// iceoryx2 `global.root-path` (node files, event sockets).
    pub root_path: PathBuf,
    /// iceoryx2 `global.prefix` of every shared-memory segment.
    pub prefix: String,
    /// A consumer whose producer was silent for this long runs the dead-node
    /// check, ms (3 cycles, docs/iceoryx2-notes.md §6).
    pub deadline_ms: u64,
    /// Scan history kept by the scanner's service for a restarted mapper, scans
    /// (≥ 1 s at 25 Hz).
    pub scan_history: usize,
    /// Heartbeat period, ms.
    pub heartbeat_ms: u64,
}

impl Default for IpcConfig {
    fn default() -> Self {
        Self {
            root_path: PathBuf::from("/tmp/iceoryx2/"),
            prefix: "tilt3d_".to_string(),
            deadline_ms: 120,
            scan_history: 32,
            heartbeat_ms: 500,
        }
    }
}

impl Validate for IpcConfig {
    fn validate(&self, v: &mut Violations) {
        if !self.root_path.is_absolute() {
            v.push("root_path", format!("{} must be an absolute path", self.root_path.display()));
        }
        if self.prefix.is_empty() || !self.prefix.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-') {
            v.push("prefix", format!("{:?} must be non-empty ASCII letters, digits, '_' or '-'", self.prefix));
        }
        v.range("deadline_ms", self.deadline_ms as f64, 10.0, 10_000.0);
        v.range("scan_history", self.scan_history as f64, 25.0, 250.0);
        v.range("heartbeat_ms", self.heartbeat_ms as f64, 10.0, 60_000.0);
    }
}

/// Logging: an `EnvFilter` directive (`RUST_LOG` overrides it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LogConfig {
    pub filter: String,
}

impl Default for LogConfig {
    fn default() -> Self {
        Self { filter: "info,iceoryx2_bb_loggers=warn".to_string() }
    }
}

/// Real-time settings of the group's processes, on by default: a process
/// that may (root, `CAP_SYS_NICE` or an rtprio limit, as the systemd units
/// grant) runs SCHED_FIFO; one that may not falls back to SCHED_OTHER with
/// one warning. On a quiet 2-core machine the same 2-minute run missed 49 of
/// 2 984 deadlines at SCHED_OTHER and 0 of 3 000 with these settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeConfig {
    pub enabled: bool,
    /// CPUs per role (e.g. `scanner = [1]`); empty = no pinning (the
    /// default: an unpinned process moves to the other core when the host
    /// stalls one; README "Performance").
    pub cpus: std::collections::BTreeMap<String, Vec<usize>>,
    /// Real-time priority per role (1..99) under `policy`; absent =
    /// SCHED_OTHER. The defaults follow deploy/systemd; `sim` (the simulator
    /// standing in for the hardware, which is never starved of CPU) sits
    /// above them all.
    pub fifo_priority: std::collections::BTreeMap<String, i32>,
    /// The real-time policy of those priorities: `"fifo"` (the default, as
    /// deploy/systemd) or `"rr"` (round-robin among equal priorities; with
    /// one priority per role the two differ only in a process's time slice).
    pub policy: RealtimePolicy,
    /// Lock all memory (`mlockall`) and pre-fault the buffers.
    pub lock_memory: bool,
}

/// A real-time scheduling policy (sched(7)).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RealtimePolicy {
    /// SCHED_FIFO: runs until it blocks or a higher priority wakes.
    #[default]
    Fifo,
    /// SCHED_RR: as FIFO, but shares its priority level in time slices.
    Rr,
}

impl RealtimePolicy {
    /// Its name in sched(7).
    pub fn sched_name(self) -> &'static str {
        match self {
            Self::Fifo => "SCHED_FIFO",
            Self::Rr => "SCHED_RR",
        }
    }
}

/// SCHED_FIFO priorities of the deployed units (deploy/systemd) and of the simulator.
pub const DEFAULT_FIFO_PRIORITIES: [(&str, i32); 5] =
    [("sim", 70), ("scanner", 60), ("turntable", 55), ("pose", 50), ("mapper", 45)];

impl Default for RealtimeConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            cpus: Default::default(),
            fifo_priority: DEFAULT_FIFO_PRIORITIES.iter().map(|&(r, p)| (r.to_string(), p)).collect(),
            policy: RealtimePolicy::Fifo,
            lock_memory: true,
        }
    }
}

impl RealtimeConfig {
    /// Everything at SCHED_OTHER, unpinned, memory unlocked.
    pub fn disabled() -> Self {
        Self {
            enabled: false,
            cpus: Default::default(),
            fifo_priority: Default::default(),
            policy: RealtimePolicy::Fifo,
            lock_memory: false,
        }
    }
}

impl Validate for RealtimeConfig {
    fn validate(&self, v: &mut Violations) {
        for (role, p) in &self.fifo_priority {
            v.range(&format!("fifo_priority.{role}"), f64::from(*p), 1.0, 99.0);
        }
    }
}

/// The pose process: dead reckoning from the robot base's sensors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PoseConfig {
    /// Serial device of the base (odometry, gyro, tilt sensor).
    pub device: PathBuf,
    /// `PoseStamped` publication rate, Hz (≥ 100).
    pub rate_hz: f64,
    /// Relative odometry error used for the position σ, e.g. 0.01.
    pub odometry_sigma_rel: f64,
    /// Gyro drift used for the heading σ, deg/s.
    pub gyro_drift_dps: f64,
    /// Dead-reckoning state file (the last pose and the base readings it
    /// came from), rewritten atomically every `state_period_ms` so that a
    /// restarted process continues the pose instead of starting over;
    /// relative to the config file.
    pub state_path: PathBuf,
    /// How often the state file is rewritten, ms.
    pub state_period_ms: u64,
}

impl Default for PoseConfig {
    fn default() -> Self {
        Self {
            device: PathBuf::from("/dev/ttyUSB2"),
            rate_hz: 100.0,
            odometry_sigma_rel: 0.01,
            gyro_drift_dps: 0.01,
            state_path: PathBuf::from("tilt3d-pose.state"),
            state_period_ms: 100,
        }
    }
}

impl Validate for PoseConfig {
    fn validate(&self, v: &mut Violations) {
        v.range("rate_hz", self.rate_hz, 100.0, 2000.0);
        v.range("odometry_sigma_rel", self.odometry_sigma_rel, 0.0, 1.0);
        v.range("gyro_drift_dps", self.gyro_drift_dps, 0.0, 10.0);
        if self.state_path.as_os_str().is_empty() || self.state_path.file_name().is_none() {
            v.push("state_path", format!("{:?} must name a file", self.state_path.display().to_string()));
        }
        // Below 10 ms the writes cost more than the poses they save; above
        // 1 s a restart replays more than the 1 s the process group allows.
        v.range("state_period_ms", self.state_period_ms as f64, 10.0, 1000.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose_violations(c: &PoseConfig) -> Vec<String> {
        let mut v = Violations::default();
        v.section("pose", |v| c.validate(v));
        match v.into_result("test") {
            Ok(()) => Vec::new(),
            Err(e) => e.to_string().lines().map(str::to_string).collect(),
        }
    }

    #[test]
    fn pose_state_file_keys_are_checked() {
        assert!(pose_violations(&PoseConfig::default()).is_empty());
        let bad = PoseConfig { state_path: PathBuf::from(""), state_period_ms: 5, ..PoseConfig::default() };
        let text = pose_violations(&bad).join("\n");
        assert!(text.contains("pose.state_path"), "{text}");
        assert!(text.contains("pose.state_period_ms"), "{text}");
        let dir = PoseConfig { state_path: PathBuf::from("/var/lib/tilt3d/.."), ..PoseConfig::default() };
        assert!(pose_violations(&dir).join("\n").contains("pose.state_path"));
    }
}
