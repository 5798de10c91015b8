//! `tilt3d-bench latency`: the real process group on the simulator,
//! measured per stage.
//!
//! The bench writes a scenario that lasts the measurement, a robot
//! configuration (the template deploy/sim/robot-sim.toml with the run's own
//! iceoryx2 root path and prefix, and in `rt` mode the project's real-time
//! settings) and a launch file into its run directory, and starts
//! `tilt3d-launch` from beside its own binary. The launch file does not let
//! the launcher isolate the group (`isolate_ipc = false`): the robot
//! configuration already carries a root path inside the run directory and a
//! prefix with the bench's pid, so the bench knows the group's services, and
//! it checks them against the robot.toml the launcher hands its processes.
//!
//! The bench then subscribes to the scans, tiles and verdicts like any
//! consumer of the group (a WaitSet on their listeners, woken by the
//! producers' notifications) and computes each stage from the stamps the
//! messages carry ([`collector`]). After a warm-up (start-up, history) it
//! records for `--seconds`, stops the group with SIGINT (the launcher's
//! orderly stop) and reports.
//!
//! Modes: `idle`; `hog` = every core loaded by `stress-ng --cpu <nproc>` at
//! normal priority; `rt` = the hog plus the project's real-time settings,
//! taken from its systemd units (deploy/systemd: CPU and SCHED_FIFO priority
//! per role) into the `[realtime]` section. In `rt` the bench checks after
//! the warm-up that every robot process really runs SCHED_FIFO and sets it
//! from outside, the way systemd does, for any that did not, and the
//! bench's own subscriber runs with the mapper's settings. In every mode the
//! simulator, which stands in for hardware whose timing no host load
//! changes, gets SCHED_FIFO above the robot processes' priorities (where
//! permitted; a warning otherwise), so a missed deadline is the robot
//! processes' own. The JSON records every process's scheduling.

pub mod causes;
pub mod collector;
pub mod system;
pub mod world;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use iceoryx2::prelude::CallbackProgression;
use iceoryx2::waitset::WaitSetRunResult;
use serde::Serialize;
use tilt3d_common::clock::monotonic_ns;
use tilt3d_common::ipc::{Consumer, Ipc};
use tilt3d_config::{IpcConfig, RealtimeConfig, RealtimePolicy, RobotConfig};
use tilt3d_launch::plan::LaunchPlan;
use tilt3d_launch::run::{ROBOT_PROCESSES, sibling_binary};
use tilt3d_shared_types::{FlatnessVerdict, GridTile, Heartbeat, ScanPacket, name_str, services};

use crate::machine::MachineInfo;
use causes::{CounterLog, MissCause, NamedMiss};
use collector::{Counts, Stage, StageCollector};
use system::{CpuUse, Hog, ProcessScheduling, StealLog, StealSummary};
use world::Motion;

/// Load and scheduling of a latency run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Nothing else running.
    Idle,
    /// Every core loaded by stress-ng at normal priority.
    Hog,
    /// The hog plus the project's real-time settings (SCHED_FIFO, CPU pinning).
    Rt,
    /// The real-time settings with nothing else running: the robot's default
    /// where it may use them (root or CAP_SYS_NICE, the systemd units).
    RtIdle,
}

impl Mode {
    /// Whether the robot processes run with the project's real-time settings.
    fn realtime(self) -> bool {
        matches!(self, Mode::Rt | Mode::RtIdle)
    }
}

/// `--bridge`: the group's Zenoh bridge beside the measured group.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum BridgeMode {
    /// No bridge.
    Off,
    /// The bridge connected to a fleet server on this host (`tilt3d-fleet
    /// --same-host`, which records each tile's mapper → fleet latency).
    PeerUp,
    /// The bridge pointed at a loopback port nobody listens on: its peer is gone.
    PeerGone,
}

/// `tilt3d-bench latency` options.
#[derive(Debug, Clone, Args)]
pub struct LatencyArgs {
    /// Measured seconds (after the warm-up).
    #[arg(long, default_value_t = 60.0)]
    pub seconds: f64,
    #[arg(long, value_enum, default_value_t = Mode::Idle)]
    pub mode: Mode,
    /// Seconds after the first scan before recording starts (start-up, history, attach).
    #[arg(long, default_value_t = 5.0)]
    pub warmup_seconds: f64,
    /// A cycle longer than the configured cycle plus this is a missed deadline, ms.
    #[arg(long, default_value_t = 5.0)]
    pub tolerance_ms: f64,
    /// The simulated robot stands still instead of driving back and forth.
    #[arg(long)]
    pub hold_still: bool,
    /// Robot configuration template (default: deploy/sim/robot-sim.toml of the source tree).
    #[arg(long)]
    pub robot_config: Option<PathBuf>,
    /// Run directory: generated files, the group's output and logs
    /// (default: <target>/tilt3d-bench/latency-<mode>-<time>/).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Do not build the group's binaries first (the default when started by `cargo run`).
    #[arg(long)]
    pub no_build: bool,
    /// Seconds to wait for the first ScanPacket before giving up.
    #[arg(long, default_value_t = 30.0)]
    pub first_scan_timeout_s: f64,
    /// Write the JSON result here (default: <target>/tilt3d-bench/latency-<time>.json).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// `rt` and `rt-idle` modes: the real-time policy of the robot processes (the
    /// simulator stays SCHED_FIFO above them).
    #[arg(long, value_enum, default_value_t = Policy::Fifo)]
    pub policy: Policy,
    /// `rt` and `rt-idle` modes: `units` pins each robot process to the CPU its systemd
    /// unit names (deploy/systemd, `CPUAffinity=`); `none` leaves every one
    /// free to move to the other core when the host stalls one.
    #[arg(long, value_enum, default_value_t = Pinning::Units)]
    pub pinning: Pinning,
    /// The simulator's CPUs, e.g. `1` (default: every CPU). The simulator
    /// stands in for the hardware at a priority above the robot's, so its
    /// own work (ray casting a scan, some 0.3 ms) preempts whatever robot
    /// process shares its CPU; keeping it off the mapper's CPU tells that
    /// apart from the robot's own latency.
    #[arg(long, value_delimiter = ',')]
    pub sim_cpus: Vec<usize>,
    /// Run `tilt3d-bridge` with the group (its [bridge] rates from the robot
    /// configuration): `peer-up` to a fleet server here, `peer-gone` to
    /// nobody; the report adds its bytes per second and the tile latency.
    #[arg(long, value_enum, default_value_t = BridgeMode::Off)]
    pub bridge: BridgeMode,
    /// With --bridge: the bridge also publishes the ROS 2 node
    /// (docs/ros2.md). With `peer-up`, a ROS 2 subscriber of every topic
    /// (tests/zenoh/ros2_client.py: eclipse-zenoh, rosbags) reads them
    /// through the fleet server's router, so the traffic flows; the report
    /// adds its costmap latency (tile stamp → received) and bytes per topic.
    #[arg(long)]
    pub ros2: bool,
}

/// CPUs a `cpu_set_t` can name.
const CPU_SETSIZE: usize = libc::CPU_SETSIZE as usize;

/// `--policy`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Policy {
    Fifo,
    Rr,
}

impl From<Policy> for RealtimePolicy {
    fn from(p: Policy) -> Self {
        match p {
            Policy::Fifo => RealtimePolicy::Fifo,
            Policy::Rr => RealtimePolicy::Rr,
        }
    }
}

/// `--pinning`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Pinning {
    /// The CPUs of deploy/systemd's units.
    Units,
    /// No CPU affinity.
    None,
}

impl LatencyArgs {
    pub fn validated(self) -> Result<Self, String> {
        let check = |name: &str, v: f64, lo: f64, hi: f64, lo_open: bool| {
            let ok = v.is_finite() && v <= hi && if lo_open { v > lo } else { v >= lo };
            if ok {
                Ok(())
            } else {
                Err(format!("--{name} {v} must be within {}{lo}..={hi}", if lo_open { ">" } else { "" }))
            }
        };
        check("seconds", self.seconds, 0.0, 3600.0, true)?;
        check("warmup-seconds", self.warmup_seconds, 0.0, 120.0, false)?;
        check("tolerance-ms", self.tolerance_ms, 0.0, 1000.0, true)?;
        check("first-scan-timeout-s", self.first_scan_timeout_s, 1.0, 600.0, false)?;
        if let Some(&c) = self.sim_cpus.iter().find(|&&c| c >= CPU_SETSIZE) {
            return Err(format!("--sim-cpus {c} is not a CPU number (0..{CPU_SETSIZE})"));
        }
        if !self.mode.realtime() && (self.policy != Policy::Fifo || self.pinning != Pinning::Units) {
            return Err(format!(
                "--policy and --pinning set the real-time settings of --mode rt and rt-idle; --mode {} runs the \
                 robot at SCHED_OTHER",
                format!("{:?}", self.mode).to_lowercase()
            ));
        }
        Ok(self)
    }
}

// ------------------------------------------------------------------- results

#[derive(Debug, Clone, Serialize)]
pub struct LatencySettings {
    pub mode: Mode,
    pub seconds: f64,
    pub warmup_seconds: f64,
    pub cycle_ms: u32,
    pub tolerance_ms: f64,
    pub motion: &'static str,
    pub hog: Option<String>,
    /// `rt` only: the robot processes' real-time policy and CPU pinning.
    pub policy: Option<Policy>,
    pub pinning: Option<Pinning>,
    /// `--sim-cpus` (empty: every CPU).
    pub sim_cpus: Vec<usize>,
    pub bridge: BridgeMode,
}

/// What the bridge did in a `--bridge` run.
#[derive(Debug, Clone, Serialize)]
pub struct BridgeFigures {
    pub mode: BridgeMode,
    pub endpoint: String,
    /// The bridge's last heartbeat counters (forwarded, dropped, bytes_sent, …).
    pub counters: Option<serde_json::Value>,
    /// Payload bytes handed to Zenoh per second of the bridge's uptime.
    pub bytes_per_s: Option<f64>,
    /// `peer-up`: mapper publish → merged by the fleet, µs: p50, p99, max, count.
    pub fleet_tile_latency_us: Option<[u64; 4]>,
    /// `--ros2`: whether the ROS 2 node ran.
    pub ros2: bool,
    /// `--ros2 --bridge peer-up`: the ROS 2 subscriber's costmap latency,
    /// ms: p50, p99, count.
    pub ros2_costmap_latency_ms: Option<[f64; 3]>,
    /// `--ros2 --bridge peer-up`: bytes per second the subscriber received, by topic.
    pub ros2_bytes_per_s: Option<serde_json::Map<String, serde_json::Value>>,
}

#[derive(Debug, Clone, Serialize)]
pub struct GroupInfo {
    pub run_dir: String,
    pub launcher_log: String,
    pub ipc_root_path: String,
    pub ipc_prefix: String,
    /// Scheduling of the group's processes and of the bench, after the warm-up.
    pub processes: Vec<ProcessScheduling>,
    /// CPU use of each process over the measurement (% of one core).
    pub cpu: Vec<CpuUse>,
    /// The robot processes together (simulator, launcher and bench excluded).
    pub group_cpu_percent_of_one_core: f64,
    /// The launcher's summary.json (its own counters, the mapper's statistics).
    pub launcher_summary: Option<serde_json::Value>,
}

#[derive(Debug, Clone, Serialize)]
pub struct LatencyReport {
    pub bench: &'static str,
    pub machine: MachineInfo,
    pub settings: LatencySettings,
    pub group: GroupInfo,
    pub stages: Vec<Stage>,
    pub counts: Counts,
    /// The VM's steal time over the measurement and before each missed deadline.
    pub steal: Option<StealSummary>,
    /// Missed deadlines by cause (causes.rs), and each one (the first
    /// [`MISSES_LISTED`]) with what its cause rests on.
    pub misses_by_cause: std::collections::BTreeMap<&'static str, u64>,
    pub misses: Vec<NamedMiss>,
    /// The `mapper_tile` samples over 1 ms (the first 4 096): seconds into
    /// the measurement and latency, ms; where in time the tail lies (a
    /// period, a burst, the host's steal).
    pub mapper_tile_tail: Vec<[f64; 2]>,
    /// `--bridge peer-up` / `peer-gone`.
    pub bridge: Option<BridgeFigures>,
    /// Why the run ended before its time, if it did.
    pub ended_early: Option<String>,
    pub warnings: Vec<String>,
}

/// Missed deadlines listed one by one in the report (all are counted).
pub const MISSES_LISTED: usize = 200;

/// The console table of a report.
pub fn format_table(r: &LatencyReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "latency: process group on the simulator, mode {:?}, {:.0} s measured, cycle {} ms (+{} ms tolerance)\n{}",
        r.settings.mode,
        r.settings.seconds,
        r.settings.cycle_ms,
        r.settings.tolerance_ms,
        r.machine.line()
    );
    let _ = writeln!(s, "{:<20}{:>8}{:>10}{:>10}{:>10}{:>10}  what", "stage (µs)", "n", "p50", "p99", "p99.9", "max");
    for st in &r.stages {
        let m = &st.summary;
        let _ = writeln!(
            s,
            "{:<20}{:>8}{:>10}{:>10}{:>10}{:>10}  {}",
            st.name, m.count, m.p50_us, m.p99_us, m.p999_us, m.max_us, st.what
        );
    }
    let c = &r.counts;
    let _ = writeln!(
        s,
        "scans {} (seen {}), tiles {}, verdicts {}; missed deadlines {} (late tiles {}), lost scans {}, \
         scanner restarts {}, bad stamps {}, outputs without a DAF successor {}",
        c.scans,
        c.scans_seen,
        c.tiles,
        c.verdicts,
        c.missed_deadlines,
        c.late_tiles,
        c.lost_scans,
        c.scanner_restarts,
        c.bad_stamps,
        c.without_daf_successor
    );
    for p in &r.group.processes {
        let _ = writeln!(
            s,
            "  {:<18} pid {:>7}  {:<12} prio {:>2}  cpus {:?}{}",
            p.name,
            p.pid,
            p.policy,
            p.priority,
            p.cpus,
            if p.set_by.is_empty() { String::new() } else { format!("  (set by {})", p.set_by) }
        );
    }
    if !r.group.cpu.is_empty() {
        let each: Vec<String> = r
            .group
            .cpu
            .iter()
            .map(|c| format!("{} {:.1}", c.name.trim_start_matches("tilt3d-"), c.percent_of_one_core))
            .collect();
        let _ = writeln!(
            s,
            "CPU (% of one core over the measurement): robot processes {:.1}; {}",
            r.group.group_cpu_percent_of_one_core,
            each.join(", ")
        );
    }
    if let Some(stats) = r.group.launcher_summary.as_ref().and_then(|j| j.get("mapper_stats")) {
        // The mapper's own split of its latency (mapper_stats.json), where
        // this build of the mapper writes it.
        let part = |key: &str| {
            let h = stats.get(key)?;
            Some(format!(
                "{} p50 / p99.9 / max {} / {} / {} µs",
                key,
                h.get("p50_us")?,
                h.get("p99_9_us")?,
                h.get("max_us")?
            ))
        };
        let parts: Vec<String> = [
            "latency_receive_to_wake_us",
            "latency_processing_us",
            "processing_cpu_us",
            "latency_checkpoint_us",
            "checkpoint_write_us",
        ]
        .iter()
        .filter_map(|k| part(k))
        .collect();
        if !parts.is_empty() {
            let _ = writeln!(s, "mapper loop: {}", parts.join("; "));
        }
    }
    if let Some(st) = &r.steal {
        let misses: Vec<String> = st.in_1s_before_each_miss_ms.iter().map(|v| format!("{v:.0}")).collect();
        let _ = writeln!(
            s,
            "VM steal: {:.0} ms ({:.2} % of CPU time), in {:.0} % of the seconds, per second median {:.1} / max \
             {:.0} ms; in the second before each missed deadline (ms): [{}]; mapper_tile samples over 1 ms: {}, \
             {} of them with as much steal in the second before",
            st.total_ms,
            st.percent_of_cpu_time,
            st.seconds_with_steal_percent,
            st.median_in_1s_ms,
            st.max_in_1s_ms,
            misses.join(", "),
            st.tail_samples,
            st.tail_samples_with_steal
        );
    }
    if !r.misses.is_empty() {
        let by: Vec<String> = r.misses_by_cause.iter().map(|(c, n)| format!("{c} {n}")).collect();
        let _ = writeln!(s, "missed deadlines by cause: {}", by.join(", "));
        for m in r.misses.iter().take(20) {
            let _ = writeln!(
                s,
                "  at {:>7.1} s  {:<13} {:>6.1} ms late  {}: {}",
                m.at_s,
                format!("{:?}", m.kind),
                m.late_ms,
                m.cause.label(),
                m.evidence
            );
        }
        if r.misses.len() > 20 {
            let _ = writeln!(s, "  … {} more in the JSON", r.misses.len() - 20);
        }
    }
    if let Some(b) = &r.bridge {
        let c = |k: &str| b.counters.as_ref().and_then(|c| c.get(k)).and_then(|v| v.as_u64()).unwrap_or(0);
        let _ = write!(
            s,
            "bridge {:?} ({}): {:.1} kB/s to Zenoh, tiles forwarded {} (held back {}), dropped by the link {}",
            b.mode,
            b.endpoint,
            b.bytes_per_s.unwrap_or(0.0) / 1000.0,
            c("forwarded_tile"),
            c("dropped_rate_tile"),
            c("dropped_link"),
        );
        if let Some([p50, p99, max, n]) = b.fleet_tile_latency_us {
            let _ = write!(s, "; tile mapper → fleet p50 {p50} µs, p99 {p99} µs, max {max} µs ({n} tiles)");
        }
        if b.ros2 {
            let _ = write!(s, "; ROS 2 node on, {} published", c("ros2_published"));
        }
        if let Some([p50, p99, n]) = b.ros2_costmap_latency_ms {
            let _ = write!(s, "; costmap tile → ROS 2 subscriber p50 {p50:.2} ms, p99 {p99:.2} ms ({n} costmaps)");
        }
        if let Some(by) = &b.ros2_bytes_per_s {
            let total: f64 = by.values().filter_map(|v| v.as_f64()).sum();
            let _ = write!(s, ", {:.1} kB/s received", total / 1000.0);
        }
        let _ = writeln!(s);
    }
    if let Some(e) = &r.ended_early {
        let _ = writeln!(s, "ended early: {e}");
    }
    for w in &r.warnings {
        let _ = writeln!(s, "warning: {w}");
    }
    let _ = writeln!(s, "run dir: {}", r.group.run_dir);
    s
}

// ----------------------------------------------------------- the IPC side

/// What the periodic check of [`collect`] decides.
pub enum Tick {
    Continue,
    Stop(String),
}

/// How [`collect`] ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CollectEnd {
    /// `until` was reached.
    Done,
    /// The tick asked to stop (the reason).
    Stopped(String),
    /// SIGINT or SIGTERM.
    Signalled,
}

/// The bench's subscription to the group's scans, tiles and verdicts.
pub struct GroupSubscription {
    scans: Consumer<ScanPacket>,
    tiles: Consumer<GridTile>,
    verdicts: Consumer<FlatnessVerdict>,
}

impl GroupSubscription {
    pub fn new(ipc: &Ipc) -> Result<Self> {
        Ok(Self {
            scans: ipc.consumer(services::SCAN)?,
            tiles: ipc.consumer(services::MAP_TILE)?,
            verdicts: ipc.consumer(services::FLATNESS)?,
        })
    }

    /// Feeds `collector` until `until`. Sleeps in a WaitSet on the three
    /// listeners (no polling); every 250 ms it calls `tick`, which may stop
    /// the run. On each wake-up scans are drained before tiles and verdicts,
    /// so the scan a tile waited for is known when the tile is handled.
    pub fn collect(
        &self,
        ipc: &Ipc,
        collector: &mut StageCollector,
        until: Instant,
        mut tick: impl FnMut(&StageCollector) -> Tick,
    ) -> Result<CollectEnd> {
        let ws = ipc.waitset()?;
        let attach = |l| ws.attach_notification(l).map_err(|e| anyhow::anyhow!("WaitSet attach: {e:?}"));
        let g_scan = attach(self.scans.listener())?;
        let g_tile = attach(self.tiles.listener())?;
        let g_verdict = attach(self.verdicts.listener())?;
        let g_tick =
            ws.attach_interval(Duration::from_millis(250)).map_err(|e| anyhow::anyhow!("WaitSet interval: {e:?}"))?;
        loop {
            let now = Instant::now();
            if now >= until {
                return Ok(CollectEnd::Done);
            }
            let mut woke = [None::<u64>; 3];
            let mut ticked = false;
            let result = ws
                .wait_and_process_once_with_timeout(
                    |id| {
                        let t = monotonic_ns();
                        if id.has_event_from(&g_scan) {
                            woke[0].get_or_insert(t);
                        } else if id.has_event_from(&g_tile) {
                            woke[1].get_or_insert(t);
                        } else if id.has_event_from(&g_verdict) {
                            woke[2].get_or_insert(t);
                        } else if id.has_event_from(&g_tick) {
                            ticked = true;
                        }
                        CallbackProgression::Continue
                    },
                    until - now,
                )
                .map_err(|e| anyhow::anyhow!("WaitSet wait: {e:?}"))?;
            if matches!(result, WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt) {
                return Ok(CollectEnd::Signalled);
            }
            let scans = &self.scans;
            if let Some(w) = woke[0] {
                scans.take_events();
                scans.drain(|p| collector.on_scan(p, w))?;
            }
            if let Some(w) = woke[1] {
                self.tiles.take_events();
                self.tiles.drain(|t| {
                    // The scan this tile waited for was published before the
                    // tile: if it is not known yet, it is queued.
                    if collector.scan_receive_ns(t.scan_seq + 1).is_none() {
                        let _ = scans.drain(|p| collector.on_scan(p, monotonic_ns()));
                    }
                    collector.on_tile(t, w)
                })?;
            }
            if let Some(w) = woke[2] {
                self.verdicts.take_events();
                self.verdicts.drain(|v| {
                    if collector.scan_receive_ns(v.scan_seq + 1).is_none() {
                        let _ = scans.drain(|p| collector.on_scan(p, monotonic_ns()));
                    }
                    collector.on_verdict(v, w)
                })?;
            }
            if ticked && let Tick::Stop(why) = tick(collector) {
                return Ok(CollectEnd::Stopped(why));
            }
        }
    }
}

// ------------------------------------------------------------ the run

/// The group's binaries the launcher runs from beside itself.
fn group_binaries() -> Vec<String> {
    let mut v: Vec<String> =
        ["launch", "sim", "render", "bridge", "fleet"].iter().map(|n| format!("tilt3d-{n}")).collect();
    v.extend(ROBOT_PROCESSES.iter().map(|n| format!("tilt3d-{n}")));
    v
}

/// Started by `cargo run`, builds the group's binaries with the same cargo
/// and profile first, so the launched processes are never stale against the
/// bench (a stale build fails iceoryx2's wire check). A failing build is
/// reported, and the check for the binaries below says what is missing.
fn build_group(warnings: &mut Vec<String>) {
    let Some(cargo) = std::env::var_os("CARGO") else { return };
    let profile_dir =
        std::env::current_exe().ok().and_then(|p| p.parent().and_then(|d| d.file_name()).map(|n| n.to_owned()));
    let release = match profile_dir.as_ref().and_then(|n| n.to_str()) {
        Some("release") => true,
        Some("debug") => false,
        _ => return,
    };
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../Cargo.toml");
    let mut cmd = Command::new(cargo);
    cmd.arg("build").arg("--manifest-path").arg(&manifest).arg("--bins");
    if release {
        cmd.arg("--release");
    }
    for b in group_binaries() {
        cmd.arg("-p").arg(b);
    }
    tracing::info!(profile = if release { "release" } else { "debug" }, "building the group's binaries");
    match cmd.stdin(Stdio::null()).status() {
        Ok(s) if s.success() => {}
        Ok(s) => warnings.push(format!("building the group's binaries failed ({s}); using what is there")),
        Err(e) => warnings.push(format!("cannot run cargo to build the group's binaries: {e}")),
    }
}

fn wait_for_robot_toml(path: &Path, launcher: &mut Child, timeout: Duration) -> Result<RobotConfig> {
    let start = Instant::now();
    let mut last_err = String::from("not written yet");
    while start.elapsed() < timeout {
        if let Some(status) = launcher.try_wait()? {
            bail!("tilt3d-launch exited ({status}) before starting the group");
        }
        if path.exists() {
            // It may be half-written: retry until it parses.
            match RobotConfig::load(path) {
                Ok(c) => return Ok(c),
                Err(e) => last_err = e.to_string(),
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    bail!("{} did not appear within {:.0} s: {last_err}", path.display(), timeout.as_secs_f64())
}

fn same_group(a: &IpcConfig, b: &IpcConfig) -> bool {
    a.root_path == b.root_path && a.prefix == b.prefix
}

/// The run: files, hog, launcher, measurement, orderly stop, report.
pub fn run(args: &LatencyArgs) -> Result<LatencyReport> {
    let machine = MachineInfo::detect();
    let mut warnings = Vec::new();
    if !args.no_build {
        build_group(&mut warnings);
    }
    let missing: Vec<String> = group_binaries().into_iter().filter(|b| !sibling_binary(b).is_file()).collect();
    if !missing.is_empty() {
        let dir = sibling_binary("x").parent().map(Path::to_path_buf).unwrap_or_default();
        let release = if dir.ends_with("debug") { "" } else { " --release" };
        bail!(
            "the group's binaries are not beside the bench ({}): missing {}. Build them with \
             `cargo build{release} --bins -p {}` (same CARGO_TARGET_DIR; `cargo run` does it first): \
             a package without a main.rs has no binary yet",
            dir.display(),
            missing.join(", "),
            group_binaries().join(" -p ")
        );
    }

    let mode_name = format!("{:?}", args.mode).to_lowercase();
    let stamp = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let dir = args.run_dir.clone().unwrap_or_else(|| {
        crate::results::default_json_path("x").with_file_name(format!("latency-{mode_name}-{stamp}"))
    });
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let dir = dir.canonicalize()?;

    // Files for the launcher.
    let name = format!("bench-latency-{mode_name}");
    // Start-up (devices, attach), the warm-up, the measurement and the stop.
    let duration_s = args.first_scan_timeout_s.min(10.0) + args.warmup_seconds + args.seconds + 5.0;
    let motion = if args.hold_still { Motion::Still } else { Motion::Drive };
    let scenario = dir.join("scenario.toml");
    std::fs::write(&scenario, world::scenario_toml(&name, duration_s, motion))?;
    let out = dir.join("out");
    let run_dir = out.join(&name);
    let template_path = args.robot_config.clone().unwrap_or_else(world::default_robot_template);
    let template = RobotConfig::load(&template_path)?;
    let mut project_rt = world::project_realtime(&world::default_systemd_dir(), &ROBOT_PROCESSES, machine.nproc)?;
    project_rt.policy = args.policy.into();
    if args.pinning == Pinning::None {
        project_rt.cpus.clear();
    }
    // The simulator is the hardware in every mode: a real LMS291's mirror and
    // UART keep time whatever the host's scheduler does, so it runs above the
    // robot processes even where they run SCHED_OTHER (idle, hog).
    let sim_fifo_priority = project_rt.fifo_priority.values().max().map(|p| (p + 10).min(99));
    let realtime = args.mode.realtime().then_some(project_rt);
    let robot = world::bench_robot_config(
        template,
        // Short: iceoryx2's event sockets live under it (108-byte limit).
        std::env::temp_dir().join(format!("t3dbench-{}", std::process::id())),
        format!("{}{}_", crate::shm::RUN_PREFIX, std::process::id()),
        realtime.clone(),
    );
    let robot_path = dir.join("robot.toml");
    std::fs::write(&robot_path, robot.to_toml())?;
    // The bridge's peer: a fleet server on a loopback port, or that port with nobody on it.
    let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let mut fleet = match args.bridge {
        BridgeMode::PeerUp => Some(start_fleet(&dir, &endpoint, port)?),
        BridgeMode::Off | BridgeMode::PeerGone => None,
    };
    if args.ros2 && args.bridge == BridgeMode::Off {
        bail!("--ros2 runs the ROS 2 node in the bridge: give --bridge peer-up or peer-gone");
    }
    let mut ros2_client = match (args.ros2, args.bridge) {
        (true, BridgeMode::PeerUp) => Some(start_ros2_client(&dir, &endpoint)?),
        _ => None,
    };
    let bridge = (args.bridge != BridgeMode::Off).then_some(("bench", endpoint.as_str(), args.ros2));
    let launch = dir.join("launch.toml");
    std::fs::write(&launch, world::launch_toml(&scenario, &robot_path, &out, bridge))?;
    let plan = LaunchPlan::load(&launch, None, None)?;
    plan.check()?;
    let cycle_ms = plan.robot.scanner.cycle_ms;

    // The hog, bounded by its own timeout.
    let total = Duration::from_secs_f64(duration_s + 60.0);
    let mut hog = match args.mode {
        Mode::Idle | Mode::RtIdle => None,
        Mode::Hog | Mode::Rt => Some(Hog::start(&system::ensure_stress_ng()?, machine.nproc, total)?),
    };
    let hog_command = hog.as_ref().map(|h| h.command.clone());

    let log_path = dir.join("launch.log");
    let log = std::fs::File::create(&log_path)?;
    tracing::info!(log = %log_path.display(), "starting tilt3d-launch");
    let mut launcher = Command::new(sibling_binary("tilt3d-launch"))
        .arg(&launch)
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .context("starting tilt3d-launch")?;

    if let Some(&c) = args.sim_cpus.iter().find(|&&c| c >= machine.nproc) {
        bail!("--sim-cpus {c}: this machine has CPUs 0..{}", machine.nproc);
    }
    let sim_cpus = (!args.sim_cpus.is_empty()).then_some(args.sim_cpus.as_slice());
    let scheduling = Scheduling { realtime: realtime.as_ref(), sim_fifo_priority, sim_cpus };
    let outcome = measure(args, &plan, &robot, &scheduling, &mut launcher, &mut hog, &mut warnings);

    // Orderly stop: SIGINT is the launcher's Ctrl-C (stop in order, export, summary).
    if !system::stop_child(&mut launcher, libc::SIGINT, Duration::from_secs(40)) {
        warnings.push("tilt3d-launch did not stop within 40 s of SIGINT and was killed".into());
    }
    if let Some(h) = hog {
        h.stop();
    }
    let ros2_client = ros2_client.as_mut().and_then(|c| {
        if !system::stop_child(c, libc::SIGTERM, Duration::from_secs(30)) {
            warnings.push("the ROS 2 subscriber did not stop within 30 s of SIGTERM and was killed".into());
        }
        std::fs::read_to_string(dir.join("ros2_client.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
    });
    let fleet_robots = fleet.as_mut().and_then(|f| {
        if !system::stop_child(f, libc::SIGTERM, Duration::from_secs(20)) {
            warnings.push("tilt3d-fleet did not stop within 20 s of SIGTERM and was killed".into());
        }
        std::fs::read_to_string(dir.join("fleet-out/robots.json")).ok()
    });
    // The group and the bench's node are gone now.
    crate::shm::remove_run_shm(&robot.ipc.prefix);
    let Measured { collector, ended_early, processes, cpu, steal, counters, measured_from_ns } = outcome?;
    let (misses, misses_by_cause) =
        name_misses(&collector, steal.as_ref(), &counters, plan.robot.ipc.heartbeat_ms * 1_000_000, measured_from_ns);
    let group_cpu_percent_of_one_core = cpu
        .iter()
        .filter(|c| ROBOT_PROCESSES.iter().any(|r| c.name == format!("tilt3d-{r}")))
        .map(|c| c.percent_of_one_core)
        .sum();
    let counts = collector.counts();
    if counts.scans_seen == 0 {
        bail!(
            "the group published no ScanPacket ({}); see {}",
            ended_early.as_deref().unwrap_or("no reason given"),
            log_path.display()
        );
    }
    let launcher_summary = std::fs::read_to_string(run_dir.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
    let bridge = (args.bridge != BridgeMode::Off).then(|| {
        let counters = launcher_summary.as_ref().and_then(|s| s.get("bridge")).cloned();
        let c = |k: &str| counters.as_ref().and_then(|c| c.get(k)).and_then(|v| v.as_u64());
        let bytes_per_s = match (c("bytes_sent"), c("uptime_s")) {
            (Some(b), Some(t)) if t > 0 => Some(b as f64 / t as f64),
            _ => None,
        };
        let fleet_tile_latency_us = fleet_robots
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|j| serde_json::from_value::<[u64; 4]>(j["robots"][0]["tile_latency_us"].clone()).ok());
        let ros2_costmap_latency_ms = ros2_client.as_ref().and_then(|j| {
            let l = &j["costmap_latency_ms"];
            Some([l["p50"].as_f64()?, l["p99"].as_f64()?, l["n"].as_f64()?])
        });
        let ros2_bytes_per_s = ros2_client.as_ref().and_then(|j| j["topics"].as_object()).map(|topics| {
            topics
                .iter()
                .filter_map(|(name, t)| {
                    let (bytes, span) = (t["bytes"].as_f64()?, t["span_s"].as_f64()?);
                    (span > 0.0).then(|| (name.clone(), serde_json::json!(bytes / span)))
                })
                .collect()
        });
        BridgeFigures {
            mode: args.bridge,
            endpoint: endpoint.clone(),
            counters,
            bytes_per_s,
            fleet_tile_latency_us,
            ros2: args.ros2,
            ros2_costmap_latency_ms,
            ros2_bytes_per_s,
        }
    });
    Ok(LatencyReport {
        bench: "latency",
        machine,
        settings: LatencySettings {
            mode: args.mode,
            seconds: args.seconds,
            warmup_seconds: args.warmup_seconds,
            cycle_ms,
            tolerance_ms: args.tolerance_ms,
            motion: if args.hold_still { "still" } else { "back and forth, 4 m legs at 0.25 m/s" },
            hog: hog_command,
            policy: args.mode.realtime().then_some(args.policy),
            pinning: args.mode.realtime().then_some(args.pinning),
            sim_cpus: args.sim_cpus.clone(),
            bridge: args.bridge,
        },
        group: GroupInfo {
            run_dir: run_dir.display().to_string(),
            launcher_log: log_path.display().to_string(),
            ipc_root_path: robot.ipc.root_path.display().to_string(),
            ipc_prefix: robot.ipc.prefix.clone(),
            processes,
            cpu,
            group_cpu_percent_of_one_core,
            launcher_summary,
        },
        stages: collector.stages(),
        counts,
        steal,
        misses_by_cause,
        misses,
        mapper_tile_tail: collector
            .tail()
            .iter()
            .map(|&(at, ns)| [at.saturating_sub(measured_from_ns) as f64 / 1e9, ns as f64 / 1e6])
            .collect(),
        bridge,
        ended_early,
        warnings,
    })
}

/// The ROS 2 subscriber of every topic of the bridge's node, connected
/// (client mode) to the fleet server's router at `endpoint`.
fn start_ros2_client(dir: &Path, endpoint: &str) -> Result<Child> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/zenoh/ros2_client.py");
    let log = std::fs::File::create(dir.join("ros2_client.log"))?;
    Command::new("python3")
        .arg(&script)
        .args(["--connect", endpoint, "--hostile-after", "1e9", "--out"])
        .arg(dir.join("ros2_client.json"))
        .env("ZENOH_ROS2_SDK_CACHE", dir.join("sdk-cache"))
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .with_context(|| format!("starting {} (python3 with eclipse-zenoh, rosbags, pamoja-ros2, zenoh-ros2-sdk: tests/run-all.sh installs them)", script.display()))
}

/// `tilt3d-fleet --same-host` listening on `endpoint`, for the robot id
/// `bench`; returns once it accepts connections.
fn start_fleet(dir: &Path, endpoint: &str, port: u16) -> Result<Child> {
    let config = dir.join("fleet.toml");
    std::fs::write(
        &config,
        format!(
            "out_dir = \"fleet-out\"\nexport_period_s = 0.0\nview_bind = \"\"\n[zenoh]\nmode = \"router\"\nlisten = [\"{endpoint}\"]\n\
             [[robot]]\nid = \"bench\"\nsite = [0.0, 0.0, 0.0]\n"
        ),
    )?;
    let log = std::fs::File::create(dir.join("fleet.log"))?;
    let mut fleet = Command::new(sibling_binary("tilt3d-fleet"))
        .arg(&config)
        .arg("--same-host")
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .context("starting tilt3d-fleet")?;
    let start = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        if let Some(st) = fleet.try_wait()? {
            bail!("tilt3d-fleet exited ({st}); see {}", dir.join("fleet.log").display());
        }
        if start.elapsed() > Duration::from_secs(20) {
            let _ = fleet.kill();
            bail!("tilt3d-fleet does not listen on {endpoint}; see {}", dir.join("fleet.log").display());
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(fleet)
}

/// Each missed deadline with its cause (causes.rs), and the count per cause.
fn name_misses(
    collector: &StageCollector,
    steal: Option<&StealSummary>,
    counters: &CounterLog,
    heartbeat_ns: u64,
    measured_from_ns: u64,
) -> (Vec<NamedMiss>, std::collections::BTreeMap<&'static str, u64>) {
    let mut by_cause: std::collections::BTreeMap<&'static str, u64> = std::collections::BTreeMap::new();
    let mut listed = Vec::new();
    for (i, m) in collector.misses().iter().enumerate() {
        // The steal summary lists the misses in the same order.
        let steal_ms = steal.and_then(|s| s.in_1s_before_each_miss_ms.get(i).copied()).filter(|v| v.is_finite());
        let (cause, evidence) = causes::name_miss(m, steal_ms, counters, heartbeat_ns);
        *by_cause.entry(cause.label()).or_default() += 1;
        if listed.len() < MISSES_LISTED {
            listed.push(NamedMiss {
                at_s: m.at_ns.saturating_sub(measured_from_ns) as f64 * 1e-9,
                kind: m.kind,
                late_ms: m.late_ns as f64 / 1e6,
                steal_1s_before_ms: steal_ms,
                cause,
                evidence,
            });
        }
    }
    // Misses beyond those kept with their times are counted, not named.
    let unnamed = collector.counts().missed_deadlines.saturating_sub(collector.misses().len() as u64);
    if unnamed > 0 {
        by_cause.insert("not kept", unnamed);
    }
    for c in MissCause::ALL {
        by_cause.entry(c.label()).or_default();
    }
    (listed, by_cause)
}

/// How a run schedules the group.
struct Scheduling<'a> {
    /// The project's real-time settings (`rt` only).
    realtime: Option<&'a RealtimeConfig>,
    /// The simulator's SCHED_FIFO priority, in every mode.
    sim_fifo_priority: Option<i32>,
    /// `--sim-cpus`; `None`: every CPU.
    sim_cpus: Option<&'a [usize]>,
}

/// Scheduling of the group's processes: sets SCHED_FIFO on the simulator
/// (every mode), and in `rt` from outside (as systemd would) on any robot
/// process that did not set it itself.
fn check_scheduling(launcher_pid: u32, scheduling: &Scheduling, warnings: &mut Vec<String>) -> Vec<ProcessScheduling> {
    let mut out = Vec::new();
    for (pid, comm) in system::children_of(launcher_pid) {
        let role = comm.strip_prefix("tilt3d-").unwrap_or(&comm).to_string();
        let Some(mut s) = system::scheduling_of(pid, &comm) else { continue };
        let wanted = if role == "sim" {
            scheduling.sim_fifo_priority.map(|p| (RealtimePolicy::Fifo, p))
        } else {
            scheduling.realtime.and_then(|rt| rt.fifo_priority.get(&role).map(|&p| (rt.policy, p)))
        };
        if let Some((policy, prio)) = wanted {
            let sim_cpus_ok = role != "sim" || scheduling.sim_cpus.is_none_or(|c| s.cpus == c);
            if s.policy == policy.sched_name() && s.priority == prio && sim_cpus_ok {
                s.set_by = "process";
            } else {
                if role != "sim" {
                    warnings.push(format!(
                        "{comm} runs {} {} although [realtime] asks {} {prio}: set from outside, as systemd does",
                        s.policy,
                        s.priority,
                        policy.sched_name()
                    ));
                }
                let cpus = match scheduling.realtime {
                    _ if role == "sim" => scheduling.sim_cpus,
                    Some(rt) => rt.cpus.get(&role).map(Vec::as_slice),
                    None => None,
                };
                match system::set_realtime(pid, policy, prio, cpus) {
                    Ok(()) => {
                        if let Some(again) = system::scheduling_of(pid, &comm) {
                            s = again;
                        }
                        s.set_by = "bench";
                    }
                    Err(e) => warnings.push(format!("cannot set {} on {comm}: {e}", policy.sched_name())),
                }
            }
        }
        out.push(s);
    }
    out
}

/// What [`measure`] recorded.
struct Measured {
    collector: StageCollector,
    ended_early: Option<String>,
    processes: Vec<ProcessScheduling>,
    cpu: Vec<CpuUse>,
    steal: Option<StealSummary>,
    /// The group's heartbeat counters over the run (for the miss causes).
    counters: CounterLog,
    /// When the measurement began (CLOCK_MONOTONIC ns).
    measured_from_ns: u64,
}

fn measure(
    args: &LatencyArgs,
    plan: &LaunchPlan,
    robot: &RobotConfig,
    scheduling: &Scheduling,
    launcher: &mut Child,
    hog: &mut Option<Hog>,
    warnings: &mut Vec<String>,
) -> Result<Measured> {
    let handed = wait_for_robot_toml(&plan.robot_config_path(), launcher, Duration::from_secs(30))?;
    let ipc_cfg = if same_group(&handed.ipc, &robot.ipc) {
        robot.ipc.clone()
    } else {
        warnings.push(format!(
            "the launcher moved the group to {} / {}: following it",
            handed.ipc.root_path.display(),
            handed.ipc.prefix
        ));
        handed.ipc.clone()
    };
    let ipc = Ipc::new("bench", &ipc_cfg)?;
    if let Some(rt) = scheduling.realtime {
        // The bench's subscriber is a consumer like the mapper: its settings.
        let mine = RealtimeConfig {
            enabled: true,
            cpus: rt
                .cpus
                .get("mapper")
                .map(|c| [("bench".to_string(), c.clone())].into_iter().collect())
                .unwrap_or_default(),
            fifo_priority: rt
                .fifo_priority
                .get("mapper")
                .map(|&p| [("bench".to_string(), p)].into_iter().collect())
                .unwrap_or_default(),
            policy: rt.policy,
            lock_memory: true,
        };
        let got = tilt3d_common::realtime::apply("bench", &mine);
        if got.fifo_priority.is_none() {
            warnings.push("the bench could not set SCHED_FIFO on itself".into());
        }
    }

    let cycle_ns = u64::from(plan.robot.scanner.cycle_ms) * 1_000_000;
    let tolerance_ns = (args.tolerance_ms * 1e6) as u64;
    let sub = GroupSubscription::new(&ipc)?;
    let launcher_pid = launcher.id();
    let mut processes = Vec::new();
    let mut steal = StealLog::new(args.first_scan_timeout_s + args.warmup_seconds + args.seconds);
    if steal.is_none() {
        warnings.push("/proc/stat has no steal time: missed deadlines cannot be set against the VM's".into());
    }
    let heartbeats = ipc.consumer::<Heartbeat>(services::HEARTBEAT)?;
    let mut counters = CounterLog::default();
    let mut alive = |_: &StageCollector| {
        if let Some(log) = steal.as_mut() {
            log.sample(monotonic_ns());
        }
        let _ = heartbeats.drain(|hb| counters.record(name_str(&hb.role), hb.stamp_ns, hb.counters()));
        if matches!(launcher.try_wait(), Ok(Some(_))) {
            return Tick::Stop("tilt3d-launch exited".into());
        }
        if hog.as_mut().is_some_and(|h| !h.running()) {
            return Tick::Stop("stress-ng stopped".into());
        }
        Tick::Continue
    };

    // 1. The first scan: the group is up.
    tracing::info!("waiting for the group's first scan");
    let mut probe = StageCollector::new(cycle_ns, tolerance_ns, u64::MAX);
    let deadline = Instant::now() + Duration::from_secs_f64(args.first_scan_timeout_s);
    let mut ended_early = None;
    while probe.counts().scans_seen == 0 && ended_early.is_none() {
        if Instant::now() >= deadline {
            ended_early =
                Some(format!("no ScanPacket within {:.0} s of starting the group", args.first_scan_timeout_s));
            break;
        }
        let slice = deadline.min(Instant::now() + Duration::from_millis(500));
        match sub.collect(&ipc, &mut probe, slice, &mut alive)? {
            CollectEnd::Done => {}
            other => ended_early = Some(format!("{other:?} before the first scan")),
        }
    }
    if ended_early.is_some() {
        return Ok(Measured {
            collector: probe,
            ended_early,
            processes,
            cpu: Vec::new(),
            steal: None,
            counters,
            measured_from_ns: monotonic_ns(),
        });
    }

    // 2. Warm-up, then the measurement: only messages stamped after the
    //    warm-up are recorded; the scheduling is checked half-way through it.
    let warmup = Duration::from_secs_f64(args.warmup_seconds);
    let mut collector = StageCollector::new(cycle_ns, tolerance_ns, monotonic_ns() + warmup.as_nanos() as u64);
    let start = Instant::now();
    tracing::info!(
        warmup_s = args.warmup_seconds,
        measure_s = args.seconds,
        "first scan received: warming up, then measuring"
    );
    #[derive(PartialEq)]
    enum Then {
        CheckScheduling,
        StartCpuClock,
        StopCpuClock,
    }
    let phases = [
        (start + warmup / 2, Then::CheckScheduling),
        (start + warmup, Then::StartCpuClock),
        (start + warmup + Duration::from_secs_f64(args.seconds), Then::StopCpuClock),
    ];
    let mut cpu_start = (monotonic_ns(), Vec::new());
    let mut cpu = Vec::new();
    let mut cpu_stop_ns = 0;
    for (until, then) in phases {
        match sub.collect(&ipc, &mut collector, until, &mut alive)? {
            CollectEnd::Done => {}
            CollectEnd::Stopped(why) => {
                ended_early = Some(why);
                break;
            }
            CollectEnd::Signalled => {
                ended_early = Some("interrupted".into());
                break;
            }
        }
        match then {
            Then::CheckScheduling => processes = check_scheduling(launcher_pid, scheduling, warnings),
            Then::StartCpuClock => cpu_start = (monotonic_ns(), system::cpu_snapshot(launcher_pid)),
            Then::StopCpuClock => {
                let now = monotonic_ns();
                cpu = system::cpu_use(&cpu_start.1, &system::cpu_snapshot(launcher_pid), now - cpu_start.0);
                cpu_stop_ns = now;
            }
        }
    }
    // The last sample brackets the end of the measurement.
    let steal = steal.map(|mut log| {
        log.sample(monotonic_ns());
        let nproc = std::thread::available_parallelism().map_or(1, usize::from);
        let miss_times: Vec<u64> = collector.misses().iter().map(|m| m.at_ns).collect();
        log.summary(cpu_start.0, cpu_stop_ns.max(cpu_start.0), nproc, &miss_times, collector.tail())
    });
    if let Some(me) = system::scheduling_of(std::process::id(), "tilt3d-bench") {
        processes.push(me);
    }
    Ok(Measured { collector, ended_early, processes, cpu, steal, counters, measured_from_ns: cpu_start.0 })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args() -> LatencyArgs {
        LatencyArgs {
            seconds: 60.0,
            mode: Mode::Idle,
            warmup_seconds: 5.0,
            tolerance_ms: 5.0,
            hold_still: false,
            robot_config: None,
            run_dir: None,
            no_build: true,
            first_scan_timeout_s: 30.0,
            json: None,
            policy: Policy::Fifo,
            pinning: Pinning::Units,
            sim_cpus: Vec::new(),
            bridge: BridgeMode::Off,
            ros2: false,
        }
    }

    #[test]
    fn argument_ranges_are_checked_and_named() {
        assert!(args().validated().is_ok());
        assert!(LatencyArgs { sim_cpus: vec![1], ..args() }.validated().is_ok());
        let e = LatencyArgs { sim_cpus: vec![1, 5000], ..args() }.validated().unwrap_err();
        assert!(e.contains("--sim-cpus 5000"), "{e}");
        for (a, key) in [
            (LatencyArgs { seconds: 0.0, ..args() }, "--seconds"),
            (LatencyArgs { seconds: f64::INFINITY, ..args() }, "--seconds"),
            (LatencyArgs { seconds: 4000.0, ..args() }, "--seconds"),
            (LatencyArgs { warmup_seconds: -1.0, ..args() }, "--warmup-seconds"),
            (LatencyArgs { tolerance_ms: 0.0, ..args() }, "--tolerance-ms"),
            (LatencyArgs { first_scan_timeout_s: 0.5, ..args() }, "--first-scan-timeout-s"),
            (LatencyArgs { policy: Policy::Rr, ..args() }, "--mode rt"),
            (LatencyArgs { pinning: Pinning::None, mode: Mode::Hog, ..args() }, "--mode rt"),
        ] {
            let e = a.validated().unwrap_err();
            assert!(e.contains(key), "{e}");
        }
        assert!(LatencyArgs { warmup_seconds: 0.0, ..args() }.validated().is_ok());
        let rt = LatencyArgs { mode: Mode::Rt, policy: Policy::Rr, pinning: Pinning::None, ..args() };
        assert!(rt.validated().is_ok());
    }

    #[test]
    fn report_json_and_table() {
        let c = StageCollector::new(40_000_000, 5_000_000, 0);
        let report = LatencyReport {
            bench: "latency",
            machine: MachineInfo { nproc: 2, cpu_model: "X".into(), kernel: "6.1".into(), loadavg: [0.1, 0.2, 0.3] },
            settings: LatencySettings {
                mode: Mode::Rt,
                seconds: 60.0,
                warmup_seconds: 5.0,
                cycle_ms: 40,
                tolerance_ms: 5.0,
                motion: "still",
                hog: Some("stress-ng --cpu 2".into()),
                policy: Some(Policy::Fifo),
                pinning: Some(Pinning::Units),
                sim_cpus: vec![1],
                bridge: BridgeMode::PeerUp,
            },
            group: GroupInfo {
                run_dir: "/r".into(),
                launcher_log: "/r/launch.log".into(),
                ipc_root_path: "/r/iox2".into(),
                ipc_prefix: "t3dbench_1_".into(),
                processes: vec![ProcessScheduling {
                    name: "tilt3d-scanner".into(),
                    pid: 7,
                    policy: "SCHED_FIFO".into(),
                    priority: 60,
                    cpus: vec![1],
                    set_by: "process",
                }],
                cpu: vec![CpuUse { name: "tilt3d-scanner".into(), pid: 7, percent_of_one_core: 1.5 }],
                group_cpu_percent_of_one_core: 1.5,
                launcher_summary: Some(serde_json::json!({"mapper_stats": {
                    "latency_processing_us": {"p50_us": 600, "p99_9_us": 4000, "max_us": 9000}
                }})),
            },
            stages: c.stages(),
            counts: c.counts(),
            steal: Some(StealSummary {
                total_ms: 120.0,
                percent_of_cpu_time: 0.1,
                max_in_1s_ms: 40.0,
                median_in_1s_ms: 0.0,
                seconds_with_steal_percent: 12.0,
                in_1s_before_each_miss_ms: vec![38.0],
                tail_samples: 20,
                tail_samples_with_steal: 12,
                per_second_ms: vec![0.0, 38.0],
            }),
            misses_by_cause: [("host steal", 1), ("late wake-up", 0)].into_iter().collect(),
            misses: vec![NamedMiss {
                at_s: 12.5,
                kind: collector::MissKind::RequestLate,
                late_ms: 9.0,
                steal_1s_before_ms: Some(38.0),
                cause: MissCause::HostSteal,
                evidence: "38 ms stolen in the second before, 9.0 ms late".into(),
            }],
            mapper_tile_tail: vec![[3.25, 2.5]],
            bridge: Some(BridgeFigures {
                mode: BridgeMode::PeerUp,
                endpoint: "tcp/127.0.0.1:7447".into(),
                counters: Some(
                    serde_json::json!({"forwarded_tile": 300, "dropped_rate_tile": 1200, "dropped_link": 0}),
                ),
                bytes_per_s: Some(160_500.0),
                fleet_tile_latency_us: Some([900, 2500, 4000, 300]),
                ros2: false,
                ros2_costmap_latency_ms: None,
                ros2_bytes_per_s: None,
            }),
            ended_early: None,
            warnings: vec!["w1".into()],
        };
        let j = serde_json::to_value(&report).unwrap();
        assert_eq!(j["settings"]["mode"], "rt");
        assert_eq!(j["machine"]["nproc"], 2);
        let names: Vec<&str> = j["stages"].as_array().unwrap().iter().map(|s| s["name"].as_str().unwrap()).collect();
        for want in ["scanner", "ipc_hop_scan", "mapper_tile", "mapper_verdict", "daf_delay", "cycle_jitter"] {
            assert!(names.contains(&want), "{want} missing from {names:?}");
        }
        // percentiles sit beside the name (flattened), as in the transport JSON
        assert!(j["stages"][0].get("p99_9_us").is_some());
        assert_eq!(j["counts"]["missed_deadlines"], 0);
        let t = format_table(&report);
        assert!(t.contains("ipc_hop_scan") && t.contains("SCHED_FIFO") && t.contains("warning: w1"), "{t}");
        assert!(t.contains("VM steal: 120 ms") && t.contains("missed deadline (ms): [38]"), "{t}");
        assert!(t.contains("over 1 ms: 20, 12 of them"), "{t}");
        assert!(t.contains("mapper loop: latency_processing_us p50 / p99.9 / max 600 / 4000 / 9000 µs"), "{t}");
        assert_eq!(j["steal"]["tail_samples_with_steal"], 12);
        assert_eq!(j["steal"]["in_1s_before_each_miss_ms"][0], 38.0);
        assert!(t.contains("missed deadlines by cause: host steal 1, late wake-up 0"), "{t}");
        assert!(t.contains("RequestLate") && t.contains("host steal: 38 ms stolen"), "{t}");
        assert_eq!(j["misses"][0]["cause"], "host_steal");
        assert_eq!(j["misses_by_cause"]["host steal"], 1);
        assert_eq!(j["settings"]["bridge"], "peer-up");
        assert!(t.contains("bridge PeerUp (tcp/127.0.0.1:7447): 160.5 kB/s"), "{t}");
        assert!(t.contains("tile mapper → fleet p50 900 µs, p99 2500 µs"), "{t}");
    }

    #[test]
    fn group_binaries_cover_the_launcher_and_every_process() {
        let b = group_binaries();
        assert!(b.contains(&"tilt3d-launch".to_string()) && b.contains(&"tilt3d-sim".to_string()));
        for p in ROBOT_PROCESSES {
            assert!(b.contains(&format!("tilt3d-{p}")), "{p}");
        }
    }
}
