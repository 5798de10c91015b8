//! The online run: the simulated world in real time as the hardware behind
//! the process group. Three devices on pseudo-terminals, each speaking its
//! real protocol: the LMS291 (lms2xx telegrams), the turntable's motion
//! controller (stepper pulses) and the robot base (odometry, gyro, tilt).
//! The robot's own drivers open the symlinks exactly as they would open the
//! real serial ports. All stamps are CLOCK_MONOTONIC, the group's clock.
//!
//! Scenario time 0 is `start_delay` after the devices come up, so that the
//! process group is attached before the robot starts to drive; before it
//! the robot stands at its start pose.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use tilt3d_common::clock::monotonic_ns;
use tilt3d_common::heartbeat::HeartbeatPublisher;
use tilt3d_common::ipc::Ipc;
use tilt3d_config::RobotConfig;
use tilt3d_sim_devices::base::{BaseNoise, BaseSensorModel, VirtualBase};
use tilt3d_sim_devices::host_line::HostLineConfig;
use tilt3d_sim_devices::lms291::{FaultConfig, Lms291Handle, VirtualLms291, VirtualLmsConfig};
use tilt3d_sim_devices::stepper::{SharedStepper, StepperConfig, StepperModel, VirtualStepper};

use crate::motion::BaseMotion;
use crate::offline::BASE_RATE_HZ;
use crate::rng::{Purpose, stream};
use crate::scenario::Scenario;
use crate::sensor::SimScanner;
use crate::world::World;

/// Where the devices appear and how long the world runs.
#[derive(Debug, Clone)]
pub struct OnlineOptions {
    pub lms_link: PathBuf,
    pub turntable_link: PathBuf,
    pub base_link: PathBuf,
    /// Real time between the devices coming up and scenario time 0.
    pub start_delay: Duration,
    /// Stop after the scenario's duration (plus the delay); otherwise run
    /// until SIGINT/SIGTERM.
    pub stop_at_end: bool,
    /// The serial line to the scanner's host (receive buffer, USB adapter).
    pub line: HostLineConfig,
    /// The group's configuration: with it the simulator takes its real-time
    /// priority (role `sim`) and publishes the devices' counters on the
    /// group's heartbeat service, where `tilt3d-status` shows them.
    pub robot: Option<RobotConfig>,
}

/// The simulator's place in the group: its heartbeat with the LMS291's counters.
struct DeviceReport {
    heartbeat: Option<(Ipc, HeartbeatPublisher)>,
}

impl DeviceReport {
    /// Takes the `sim` real-time settings and joins the group; without a
    /// configuration, or when the group cannot be joined, it only logs.
    fn start(robot: Option<&RobotConfig>) -> Self {
        let Some(robot) = robot else { return Self { heartbeat: None } };
        tilt3d_common::realtime::apply("sim", &robot.realtime);
        let joined = Ipc::new("sim", &robot.ipc).and_then(|ipc| HeartbeatPublisher::new(&ipc).map(|hb| (ipc, hb)));
        match joined {
            Ok(h) => Self { heartbeat: Some(h) },
            Err(e) => {
                tracing::warn!(error = %e, "cannot publish the devices' counters; tilt3d-status will not show them");
                Self { heartbeat: None }
            }
        }
    }

    fn tick(&mut self, lms: &Lms291Handle) {
        if let Some((_, hb)) = self.heartbeat.as_mut()
            && let Err(e) = hb.tick(&lms.stats().counters())
        {
            tracing::debug!(error = %e, "heartbeat not published");
        }
    }

    /// The device's counters at exit: in the log and on stdout.
    fn finish(&mut self, lms: &Lms291Handle) {
        let stats = lms.stats();
        if let Some((_, hb)) = self.heartbeat.as_mut() {
            let _ = hb.publish_now(monotonic_ns(), &stats.counters());
        }
        if stats.bytes_overrun > 0 {
            tracing::warn!(bytes = stats.bytes_overrun, "the host lost bytes to overruns during the run");
        }
        println!("virtual LMS291: {stats}");
    }
}

#[derive(Debug, thiserror::Error)]
pub enum OnlineError {
    #[error("cannot start the virtual {device} at {path}: {source}")]
    Device { device: &'static str, path: PathBuf, source: std::io::Error },
}

/// Runs the world until its end (or a termination signal).
pub fn run_online(scenario: &Scenario, opts: &OnlineOptions) -> Result<(), OnlineError> {
    tilt3d_common::signals::install_termination();
    // Before any device thread starts: they inherit the priority.
    let mut report = DeviceReport::start(opts.robot.as_ref());
    let epoch = monotonic_ns() + opts.start_delay.as_nanos() as u64;
    let world = Arc::new(World::from_scenario(scenario));
    let base = Arc::new(BaseMotion::from_scenario(scenario, epoch));
    let stepper =
        SharedStepper::new(StepperModel::new(StepperConfig::from_limits(&scenario.turntable_limits()), monotonic_ns()));

    let table_dev = VirtualStepper::spawn(&opts.turntable_link, stepper.clone()).map_err(|source| {
        OnlineError::Device { device: "turntable controller", path: opts.turntable_link.clone(), source }
    })?;
    let noise = BaseNoise {
        odometry_scale: scenario.robot.noise.odometry_scale,
        gyro_drift_dps: scenario.robot.noise.gyro_drift_dps,
        tilt_sigma_deg: scenario.robot.noise.tilt_sigma_deg,
    };
    let base_model = BaseSensorModel::new(noise, stream(scenario.seed, Purpose::BaseSensors), monotonic_ns());
    let base_dev = VirtualBase::spawn(&opts.base_link, base.clone(), base_model, BASE_RATE_HZ as f64)
        .map_err(|source| OnlineError::Device { device: "robot base", path: opts.base_link.clone(), source })?;

    let scanner =
        SimScanner::new(world, base, Arc::new(stepper.clone()), scenario.mount, scenario.scanner, scenario.seed, epoch);
    let mut lms_cfg = VirtualLmsConfig::new(&opts.lms_link);
    lms_cfg.seed = scenario.seed;
    lms_cfg.line = opts.line;
    lms_cfg.faults = FaultConfig { scan_crc_corrupt_rate: scenario.scanner.crc_error_rate, ..FaultConfig::default() };
    let lms = VirtualLms291::start(lms_cfg, Box::new(scanner)).map_err(|source| OnlineError::Device {
        device: "LMS291",
        path: opts.lms_link.clone(),
        source,
    })?;
    tracing::info!(
        scenario = %scenario.name,
        lms = %opts.lms_link.display(),
        turntable = %opts.turntable_link.display(),
        base = %opts.base_link.display(),
        "devices up; scenario time 0 in {:.1} s",
        opts.start_delay.as_secs_f64()
    );

    let end = epoch + (scenario.duration_s * 1e9) as u64;
    while !tilt3d_common::signals::termination_requested() {
        if opts.stop_at_end && monotonic_ns() >= end {
            tracing::info!("end of the scenario");
            break;
        }
        report.tick(&lms.handle());
        std::thread::sleep(Duration::from_millis(50));
    }
    report.finish(&lms.handle());
    lms.stop();
    table_dev.stop();
    base_dev.stop();
    Ok(())
}

/// Only the virtual LMS291 (`tilt3d-sim lms291`): ranges from the scenario's
/// world with the table following its program ideally, or a fixed test
/// pattern without a scenario. Runs until SIGINT/SIGTERM.
pub fn run_lms291_only(
    scenario: Option<&Scenario>,
    link: &std::path::Path,
    line: HostLineConfig,
    robot: Option<&RobotConfig>,
) -> Result<(), OnlineError> {
    use tilt3d_sim_devices::RangeSource;
    tilt3d_common::signals::install_termination();
    let mut report = DeviceReport::start(robot);
    let epoch = monotonic_ns();
    let source: Box<dyn RangeSource> = match scenario {
        Some(s) => Box::new(SimScanner::new(
            Arc::new(World::from_scenario(s)),
            Arc::new(BaseMotion::from_scenario(s, epoch)),
            Arc::new(crate::motion::IdealTurntable::from_scenario(s, epoch)),
            s.mount,
            s.scanner,
            s.seed,
            epoch,
        )),
        None => Box::new(tilt3d_sim_devices::lms291::TestPattern::new()),
    };
    let mut cfg = VirtualLmsConfig::new(link);
    cfg.line = line;
    if let Some(s) = scenario {
        cfg.seed = s.seed;
        cfg.faults = FaultConfig { scan_crc_corrupt_rate: s.scanner.crc_error_rate, ..FaultConfig::default() };
    }
    let lms = VirtualLms291::start(cfg, source).map_err(|source| OnlineError::Device {
        device: "LMS291",
        path: link.to_path_buf(),
        source,
    })?;
    tracing::info!(link = %link.display(), "virtual LMS291 up (9600 baud at power-on)");
    while !tilt3d_common::signals::termination_requested() {
        report.tick(&lms.handle());
        std::thread::sleep(Duration::from_millis(50));
    }
    report.finish(&lms.handle());
    lms.stop();
    Ok(())
}
