//! tilt3d-pose: dead-reckons the robot's pose from the base's sensor stream
//! and publishes `PoseStamped` at ≥ 100 Hz (one per base sample; while the
//! base is silent, the last pose again with VALID cleared). The logic lives
//! in the library; this is the loop around it.
//!
//! Every `pose.state_period_ms` the dead-reckoning state goes to
//! `pose.state_path`; a restarted process (kill -9, crash, supervisor
//! restart) continues from it instead of from `--start` (see
//! `tilt3d_pose::dead_reckoning`, "Across a restart"). `--fresh` ignores it.

use std::path::{Path, PathBuf};
use std::time::Duration;

use clap::Parser;
use tilt3d_common::clock::monotonic_ns;
use tilt3d_common::heartbeat::HeartbeatPublisher;
use tilt3d_common::ipc::Ipc;
use tilt3d_pose::protocol::DEFAULT_BAUD;
use tilt3d_pose::{
    BaseDevice, DeadReckoner, DeadReckoningSettings, PoseEstimator, SerialBase, StartPose, StateWriter, state_file,
};
use tilt3d_shared_types::{PoseStamped, services};

const ROLE: &str = "pose";

/// Runs the pose (dead-reckoning) process.
#[derive(Debug, Parser)]
#[command(name = "tilt3d-pose", version, about)]
struct Args {
    /// Robot configuration file (TOML); built-in defaults when absent.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Serial device of the robot base (overrides `pose.device`).
    #[arg(long)]
    device: Option<PathBuf>,
    /// Baud rate of the base link (a standard rate: 9600 … 921600).
    #[arg(long, default_value_t = DEFAULT_BAUD, value_parser = parse_baud)]
    baud: u32,
    /// World pose at the first sample: x_m,y_m,heading_deg. Ignored when
    /// resuming from the state file (`pose.state_path`).
    #[arg(long, value_name = "X,Y,HEADING", default_value = "0,0,0", value_parser = parse_start, allow_hyphen_values = true)]
    start: StartPose,
    /// Start over from --start, ignoring (and then replacing) the state file
    /// a previous run left.
    #[arg(long)]
    fresh: bool,
}

fn parse_start(s: &str) -> Result<StartPose, String> {
    use tilt3d_config::limits::{ANGLE_DEG, check_in, check_world_xy};
    let v: Vec<f64> =
        s.split(',').map(|p| p.trim().parse::<f64>()).collect::<Result<_, _>>().map_err(|e| e.to_string())?;
    match v[..] {
        [x, y, h] => {
            check_world_xy("start", x, y).map_err(|e| e.to_string())?;
            check_in("start heading_deg", h, ANGLE_DEG.0, ANGLE_DEG.1).map_err(|e| e.to_string())?;
            Ok(StartPose { x_m: x, y_m: y, z_m: 0.0, heading_deg: h })
        }
        _ => Err(format!("{s:?}: expected three numbers x_m,y_m,heading_deg")),
    }
}

fn parse_baud(s: &str) -> Result<u32, String> {
    use tilt3d_config::limits::STANDARD_BAUDS;
    let b: u32 = s.parse().map_err(|_| format!("{s:?} is not a number"))?;
    if STANDARD_BAUDS.contains(&b) { Ok(b) } else { Err(format!("{b} is not a standard rate ({STANDARD_BAUDS:?})")) }
}

fn main() -> std::process::ExitCode {
    tilt3d_common::cli::exit_code(run())
}

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    let cfg = tilt3d_config::RobotConfig::load_or_default(args.config.as_deref())?;
    tilt3d_common::logging::init(ROLE, &cfg.log.filter);
    let rt = tilt3d_common::realtime::apply(ROLE, &cfg.realtime);
    let pc = &cfg.pose;
    let device_path = args.device.clone().unwrap_or_else(|| pc.device.clone());
    tracing::info!(device = %device_path.display(), start = ?args.start, realtime = ?rt, "pose starting");

    let ipc = Ipc::new(ROLE, &cfg.ipc)?;
    let mut poses = ipc.producer::<PoseStamped>(services::POSE)?;
    let mut heartbeat = HeartbeatPublisher::new(&ipc)?;
    let mut base = SerialBase::open(&device_path, args.baud).unwrap_or_else(|e| {
        tracing::warn!(error = %e, "robot base not there yet; retrying");
        SerialBase::connect_later(&device_path, args.baud)
    });
    // Relative to the config file, like every path in it.
    let state_path = tilt3d_config::resolve_relative(args.config.as_deref(), &pc.state_path);
    let settings = DeadReckoningSettings::from_config(pc);
    let (reckoner, resumed) = initial_reckoner(settings, &args, &state_path);
    let mut est = PoseEstimator::new(reckoner);
    let mut state = StateSaver { writer: StateWriter::new(&state_path), errors: 0, failing: false };
    let state_period_ns = pc.state_period_ms * 1_000_000;
    let mut last_state_ns = 0u64;
    let mut saved_accepted = u64::MAX;

    let period = Duration::from_secs_f64(1.0 / pc.rate_hz);
    // Silent for three periods: the pose is no longer VALID.
    let silent_after_ns = 3 * period.as_nanos() as u64;
    let mut last_sample_ns = 0u64;
    let mut last_reconnect_ns = 0u64;
    let mut lost = false;
    while !ipc.shutdown_requested() {
        let now = monotonic_ns();
        if lost {
            if now.saturating_sub(last_reconnect_ns) >= 500_000_000 {
                last_reconnect_ns = now;
                if base.reconnect().is_ok() {
                    tracing::info!("robot base reconnected");
                    lost = false;
                }
            }
            if lost {
                poses.publish(&est.current(false))?;
                std::thread::sleep(period);
            }
        } else {
            match base.next_sample(period) {
                Ok(Some(t)) => {
                    last_sample_ns = t.host_receive_ns;
                    // Rejected samples are counted by the reckoner and logged at debug.
                    if let Ok(p) = est.on_sample(&t) {
                        poses.publish(&p)?;
                    }
                }
                Ok(None) => {
                    let valid = monotonic_ns().saturating_sub(last_sample_ns) < silent_after_ns;
                    poses.publish(&est.current(valid))?;
                }
                Err(e) => {
                    tracing::warn!(error = %e, "robot base lost; publishing the last pose as invalid");
                    lost = true;
                    last_reconnect_ns = monotonic_ns();
                }
            }
        }
        let c = est.reckoner().counters();
        let now = monotonic_ns();
        // Only when a sample moved the state: a silent base leaves the file be.
        if now.saturating_sub(last_state_ns) >= state_period_ns && c.accepted != saved_accepted {
            last_state_ns = now;
            saved_accepted = c.accepted;
            state.save(&est);
        }
        let d = base.decode_stats();
        heartbeat.tick(&[
            ("accepted", c.accepted),
            ("rejected", c.rejected()),
            ("rejected_nonfinite", c.rejected_non_finite),
            ("rejected_range", c.rejected_out_of_range),
            ("rejected_fault", c.rejected_device_fault),
            ("rejected_time", c.rejected_time),
            ("rejected_jump", c.rejected_jump),
            ("seq_gaps", c.seq_gaps),
            ("device_restarts", c.device_restarts),
            ("rx_bad_crc", d.bad_crc),
            ("rx_dropped", d.dropped()),
            ("rx_garbage_bytes", d.garbage_bytes),
            ("bad_messages", base.bad_messages()),
            ("published", poses.sent()),
            ("state_errors", state.errors),
            ("resumed", u64::from(resumed)),
        ])?;
    }
    state.save(&est);
    tracing::info!(state = %state.writer.path().display(), "pose stopping");
    Ok(())
}

/// The reckoner to start with and whether it resumes: the state file's,
/// unless `--fresh`, there is none, or it is unusable (then a fresh start
/// from `--start`, logged).
fn initial_reckoner(settings: DeadReckoningSettings, args: &Args, state_path: &Path) -> (DeadReckoner, bool) {
    let fresh = || (DeadReckoner::new(settings, args.start), false);
    if args.fresh {
        tracing::info!(state = %state_path.display(), start = ?args.start, "--fresh: ignoring the state file, starting at --start");
        return fresh();
    }
    match state_file::load(state_path) {
        Ok(Some(snap)) => {
            // Negative: the host restarted since (CLOCK_MONOTONIC began again).
            let saved_ms_ago = (i128::from(monotonic_ns()) - i128::from(snap.stamp_ns)) / 1_000_000;
            tracing::warn!(
                state = %state_path.display(),
                x_m = snap.x_m,
                y_m = snap.y_m,
                heading_deg = snap.heading_deg,
                device_time_us = snap.anchor.device_time_us,
                saved_ms_ago = saved_ms_ago as i64,
                "resuming dead reckoning from the state file (--start ignored; the first base sample decides how)"
            );
            (DeadReckoner::resume(settings, &snap), true)
        }
        Ok(None) => {
            tracing::info!(state = %state_path.display(), start = ?args.start, "no state file: starting at --start");
            fresh()
        }
        Err(e) => {
            tracing::error!(error = %e, start = ?args.start, "state file refused: starting fresh at --start (the file will be replaced)");
            fresh()
        }
    }
}

/// The state file's writer and its failures (the first of a run of them
/// is logged, and the recovery).
struct StateSaver {
    writer: StateWriter,
    errors: u64,
    failing: bool,
}

impl StateSaver {
    fn save(&mut self, est: &PoseEstimator) {
        let Some(snap) = est.reckoner().snapshot() else { return };
        match self.writer.save(&snap) {
            Ok(()) if self.failing => {
                self.failing = false;
                tracing::info!(state = %self.writer.path().display(), "state file written again");
            }
            Ok(()) => {}
            Err(e) => {
                if !self.failing {
                    tracing::error!(error = %e, "cannot save the dead-reckoning state: a restart would lose the pose");
                }
                self.failing = true;
                self.errors += 1;
            }
        }
    }
}
