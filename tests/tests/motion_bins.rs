//! The tilt3d-turntable and tilt3d-pose processes against the virtual
//! devices on ptys, seen through iceoryx2 as the mapper sees them.

use std::process::Command;
use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use tilt3d_common::clock::monotonic_ns;
use tilt3d_common::ipc::Ipc;
use tilt3d_config::TurntableLimits;
use tilt3d_shared_types::{
    PoseStamped, TurntableCommand, TurntableCommandKind, TurntableReply, TurntableState, pose_flags, services,
    turntable_faults, turntable_flags,
};
use tilt3d_sim_devices::base::{BaseNoise, BaseSensorModel, VirtualBase};
use tilt3d_sim_devices::stepper::{SharedStepper, StepperConfig, StepperModel, VirtualStepper};
use tilt3d_sim_devices::{BaseTruth, BaseTruthSample, TurntableTruth};
use tilt3d_tests::{ChildGuard, TestGroup, bin};

/// Drains `consumer` for `secs`, returning everything received.
fn collect<T: std::fmt::Debug + ZeroCopySend + Copy + 'static>(
    consumer: &tilt3d_common::ipc::Consumer<T>,
    secs: f64,
) -> Vec<T> {
    let end = Instant::now() + Duration::from_secs_f64(secs);
    let mut out = Vec::new();
    while Instant::now() < end {
        consumer.drain(|s| out.push(*s)).unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }
    out
}

fn command(kind: TurntableCommandKind, pan_deg: f64, pitch_deg: f64, pan_speed_dps: f64) -> TurntableCommand {
    TurntableCommand { kind: kind as u32, _reserved: 0, pan_deg, pitch_deg, pan_speed_dps, pitch_speed_dps: 0.0 }
}

#[test]
fn turntable_process_runs_a_scenario_program_and_answers_commands() {
    let group = TestGroup::new("turntable");
    let tty = group.dir.path().join("turntable.tty");
    // Keep 20 s of truth: the states are compared after they were collected.
    let cfg = StepperConfig { history_s: 20.0, ..StepperConfig::from_limits(&TurntableLimits::default()) };
    let stepper = SharedStepper::new(StepperModel::new(cfg, monotonic_ns()));
    let device = VirtualStepper::spawn(&tty, stepper.clone()).unwrap();
    let config = group.write_config(&format!("[turntable]\ndevice = {:?}\n", tty.display().to_string()));
    let scenario = tilt3d_tests::workspace_root().join("processes/sim/scenarios/rotating-table.toml");
    let mut child = ChildGuard::spawn(
        "tilt3d-turntable",
        Command::new(bin("tilt3d-turntable")).arg("--config").arg(&config).arg("--program").arg(&scenario),
    );

    let ipc = Ipc::new("test_client", &group.ipc).unwrap();
    let states = ipc.consumer::<TurntableState>(services::TURNTABLE_STATE).unwrap();
    // The sweep of rotating-table.toml: pitch −30°, pan between ±90° at 16°/s.
    let start = Instant::now();
    let mut got = Vec::new();
    while got.iter().all(|s: &TurntableState| (s.pitch_deg + 30.0).abs() > 0.01)
        && start.elapsed() < Duration::from_secs(10)
    {
        got.extend(collect(&states, 0.5));
    }
    let window = collect(&states, 2.0);
    let span_s = (window.last().unwrap().stamp_ns - window[0].stamp_ns) as f64 * 1e-9;
    let rate_hz = (window.len() - 1) as f64 / span_s;
    // 200 Hz nominal; a machine shared with builds may cost a few percent.
    assert!(rate_hz >= 180.0, "{} states over {span_s} s: {rate_hz} Hz (want 200)", window.len());
    for s in &window {
        assert_eq!(s.fault_bits & !turntable_faults::DEVICE_TIMEOUT, 0, "{s:?}");
        assert_ne!(s.flags & turntable_flags::PROGRAM_RUNNING, 0);
        let (pan, pitch) = stepper.angles_deg_at(s.stamp_ns);
        // The backlash, plus the stamp's uncertainty across two processes
        // (half the best round trip; 0.5 ms allowed on a loaded machine).
        let tol = |rate: f64| 0.01 + rate.abs() * 0.0005;
        assert!(
            (pan - s.pan_deg).abs() <= tol(s.pan_rate_dps) && (pitch - s.pitch_deg).abs() <= tol(s.pitch_rate_dps),
            "{s:?} vs truth ({pan}, {pitch})"
        );
    }
    assert!(window.iter().all(|s| (s.pitch_deg + 30.0).abs() < 0.01), "pitch left −30° during the sweep");
    assert!(window.iter().any(|s| s.pan_rate_dps.abs() > 15.9), "the sweep never reached full speed");

    // Commands: an over-speed move is refused with its reason, a valid one runs.
    let name: ServiceName = services::TURNTABLE_COMMAND.try_into().unwrap();
    let rr = ipc
        .node()
        .service_builder(&name)
        .request_response::<TurntableCommand, TurntableReply>()
        .open_or_create()
        .unwrap();
    let client = rr.client_builder().create().unwrap();
    let ask = |cmd: TurntableCommand| -> TurntableReply {
        let pending = client.send_copy(cmd).unwrap();
        let end = Instant::now() + Duration::from_secs(2);
        while Instant::now() < end {
            if let Some(r) = pending.receive().unwrap() {
                return *r.payload();
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        panic!("no reply to {cmd:?}");
    };
    let r = ask(command(TurntableCommandKind::MoveTo, 10.0, -10.0, 25.0));
    assert_eq!((r.accepted, r.reason()), (0, "pan speed 25 deg/s exceeds the maximum 16 deg/s"));
    let r = ask(command(TurntableCommandKind::MoveTo, 10.0, -10.0, 0.0));
    assert_eq!(r.accepted, 1, "{}", r.reason());
    let start = Instant::now();
    let settled = loop {
        let window = collect(&states, 0.3);
        if let Some(s) = window.iter().find(|s| s.flags & turntable_flags::SETTLED != 0) {
            break *s;
        }
        assert!(start.elapsed() < Duration::from_secs(15), "never settled at (10, -10)");
    };
    assert!((settled.pan_deg - 10.0).abs() <= 0.006 && (settled.pitch_deg + 10.0).abs() <= 0.006, "{settled:?}");
    assert_eq!(settled.flags & turntable_flags::PROGRAM_RUNNING, 0);

    child.signal(15);
    let status = child.wait_timeout(Duration::from_secs(5)).expect("tilt3d-turntable did not stop on SIGTERM");
    assert!(status.success(), "{status:?}");
    device.stop();
}

struct Drive {
    epoch_ns: u64,
}

impl BaseTruth for Drive {
    fn sample_at(&self, stamp_ns: u64) -> BaseTruthSample {
        let d = 0.3 * stamp_ns.saturating_sub(self.epoch_ns) as f64 * 1e-9;
        BaseTruthSample {
            distance_m: d,
            x_m: d,
            heading_deg: 0.0,
            pitch_deg: 2.0,
            speed_mps: 0.3,
            ..Default::default()
        }
    }
}

#[test]
fn pose_process_publishes_dead_reckoning_at_100_hz() {
    let group = TestGroup::new("pose");
    let tty = group.dir.path().join("base.tty");
    let epoch = monotonic_ns();
    let base = VirtualBase::spawn(
        &tty,
        Arc::new(Drive { epoch_ns: epoch }),
        BaseSensorModel::with_seed(BaseNoise::default(), 1, epoch),
        100.0,
    )
    .unwrap();
    let config = group.write_config(&format!("[pose]\ndevice = {:?}\n", tty.display().to_string()));
    let mut child = ChildGuard::spawn(
        "tilt3d-pose",
        Command::new(bin("tilt3d-pose")).arg("--config").arg(&config).arg("--start").arg("1,2,90"),
    );
    let ipc = Ipc::new("test_client", &group.ipc).unwrap();
    let poses = ipc.consumer::<PoseStamped>(services::POSE).unwrap();
    let start = Instant::now();
    while collect(&poses, 0.2).iter().all(|p| p.flags & pose_flags::VALID == 0) {
        assert!(start.elapsed() < Duration::from_secs(10), "no valid pose");
    }
    let window = collect(&poses, 2.0);
    let valid: Vec<&PoseStamped> = window.iter().filter(|p| p.flags & pose_flags::VALID != 0).collect();
    assert!(valid.len() >= 180, "{} valid poses in 2 s (want ≥ 100 Hz)", valid.len());
    let first = valid[0];
    let last = valid[valid.len() - 1];
    // Heading 90° from --start: the robot drives along +y, climbing 2°.
    let dt = (last.stamp_ns - first.stamp_ns) as f64 * 1e-9;
    let dy = last.y_m - first.y_m;
    assert!((dy - 0.3 * dt * 2f64.to_radians().cos()).abs() < 0.003, "dy {dy} over {dt} s");
    assert!((last.x_m - 1.0).abs() < 1e-6, "{last:?}");
    assert!((last.z_m - (last.y_m - 2.0) * 2f64.to_radians().tan()).abs() < 1e-4, "{last:?}");
    assert!((last.linear_velocity_mps - 0.3).abs() < 0.01);

    // The base goes away: poses keep coming, marked invalid.
    base.device().disappear();
    std::thread::sleep(Duration::from_millis(300));
    let gone = collect(&poses, 0.5);
    assert!(gone.len() >= 40, "{} poses while the base is gone", gone.len());
    assert!(gone.iter().rev().take(10).all(|p| p.flags & pose_flags::VALID == 0));
    base.device().reappear();
    let start = Instant::now();
    while collect(&poses, 0.2).iter().all(|p| p.flags & pose_flags::VALID == 0) {
        assert!(start.elapsed() < Duration::from_secs(5), "pose did not recover after the base came back");
    }
    child.signal(15);
    let status = child.wait_timeout(Duration::from_secs(5)).expect("tilt3d-pose did not stop on SIGTERM");
    assert!(status.success(), "{status:?}");
    base.stop();
}
