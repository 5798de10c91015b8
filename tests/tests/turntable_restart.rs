//! A restarted turntable controller while the motion controller keeps its
//! counts: it must take the controller's cumulative pulse counts as the
//! table's angles (not 0°, 0°) and run the program on from there, with no
//! jump in the published angles (issue "process group": kill -9 any one
//! process, the map must stay right).

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use tilt3d_common::clock::monotonic_ns;
use tilt3d_common::ipc::Ipc;
use tilt3d_config::{TurntableLimits, TurntableSegment};
use tilt3d_shared_types::{TurntableState, services, turntable_faults, turntable_flags};
use tilt3d_sim_devices::TurntableTruth;
use tilt3d_sim_devices::stepper::{SharedStepper, StepperConfig, StepperModel, VirtualStepper};
use tilt3d_tests::{ChildGuard, TestGroup, bin, collect_for, read_log};
use tilt3d_turntable::{ControllerSettings, TurntableController};

const TICK_NS: u64 = 5_000_000;
/// The table's play (docs/system.md §2): after a restart the side of the play
/// the table sits on is unknown, so the estimate may be off by half of it.
const HALF_PLAY_DEG: f64 = 0.005;

/// rotating-table.toml's program: pitch −30°, pan between ±90° at 16°/s.
fn sweep() -> Vec<TurntableSegment> {
    vec![TurntableSegment::Sweep {
        pitch_deg: -30.0,
        pan_min_deg: -90.0,
        pan_max_deg: 90.0,
        duration_s: 30.0,
        speed_dps: None,
    }]
}

/// Consecutive states move no faster than the axes can (plus the play
/// taken up at once by a restarted estimate).
fn assert_continuous(states: &[TurntableState], limits: &TurntableLimits, what: &str) {
    for w in states.windows(2) {
        let dt = (w[1].stamp_ns.saturating_sub(w[0].stamp_ns)) as f64 * 1e-9;
        let pan = (w[1].pan_deg - w[0].pan_deg).abs();
        let pitch = (w[1].pitch_deg - w[0].pitch_deg).abs();
        assert!(
            pan <= limits.pan_max_speed_dps * dt + 2.0 * HALF_PLAY_DEG + 1e-9
                && pitch <= limits.pitch_max_speed_dps * dt + 2.0 * HALF_PLAY_DEG + 1e-9,
            "{what}: angle jump {pan}°/{pitch}° in {dt} s: {:?} -> {:?}",
            w[0],
            w[1]
        );
    }
}

#[test]
fn restarted_controller_takes_the_counts_and_runs_on_offline() {
    // The controller loop closed over the stepper model in simulated time:
    // kill = the first controller is dropped mid-sweep; 300 ms later a new
    // one (fresh bookkeeping, as a new process has) takes over.
    let limits = TurntableLimits::default();
    let settings = ControllerSettings { tick_ns: TICK_NS, lost_after_ns: 200_000_000, reconnect_every_ns: 500_000_000 };
    let stepper = SharedStepper::new(StepperModel::new(
        StepperConfig { history_s: 30.0, ..StepperConfig::from_limits(&limits) },
        0,
    ));
    let mut before = TurntableController::new(settings, limits, sweep(), true, stepper.clone()).unwrap();
    let mut last = before.step(TICK_NS);
    let mut k = 1;
    // Until the sweep is well under way, far from 0° and from an end.
    while !(last.pan_deg.abs() > 40.0 && last.pan_deg.abs() < 80.0 && (last.pitch_deg + 30.0).abs() < 0.01) {
        k += 1;
        last = before.step(k * TICK_NS);
        assert!(k < 4000, "the sweep never got under way: {last:?}");
    }
    drop(before);
    let restart_ns = k * TICK_NS + 300_000_000;
    let (pan_then, pitch_then) = stepper.angles_deg_at(restart_ns);
    // The queued pulses (≤ QUEUE_MAX_US of motion) ran out, then the table stopped.
    assert!((pan_then - last.pan_deg).abs() < 16.0 * 0.05 + HALF_PLAY_DEG, "{pan_then} vs {last:?}");
    assert!((pitch_then + 30.0).abs() <= HALF_PLAY_DEG + 1e-9, "pitch {pitch_then}");

    let mut after = TurntableController::new(settings, limits, sweep(), true, stepper.clone()).unwrap();
    assert!(!after.position_known());
    let mut states = vec![last];
    for j in 0..2000u64 {
        let s = after.step(restart_ns + j * TICK_NS);
        assert!(after.position_known(), "the first tick's ack gives the position");
        let (pan, pitch) = stepper.angles_deg_at(s.stamp_ns);
        assert!(
            (pan - s.pan_deg).abs() <= HALF_PLAY_DEG + 0.0015 && (pitch - s.pitch_deg).abs() <= HALF_PLAY_DEG + 0.0015,
            "tick {j} after the restart: {s:?} vs the table's ({pan}, {pitch})"
        );
        assert_eq!(s.fault_bits, 0, "{s:?}");
        assert_ne!(s.flags & turntable_flags::PROGRAM_RUNNING, 0, "{s:?}");
        states.push(s);
    }
    assert!(
        (states[1].pan_deg - pan_then).abs() <= HALF_PLAY_DEG + 0.0015,
        "first state {:?} vs table {pan_then}",
        states[1]
    );
    assert_continuous(&states, &limits, "offline restart");
    // The sweep runs on: 10 s reach an end (±90°) and full speed again.
    let (lo, hi) = states.iter().fold((f64::MAX, f64::MIN), |(lo, hi), s| (lo.min(s.pan_deg), hi.max(s.pan_deg)));
    assert!(hi > 89.99 || lo < -89.99, "the sweep did not run on: pan in [{lo}, {hi}]");
    assert!(states.iter().any(|s| s.pan_rate_dps.abs() > 15.9));
    assert!(states.iter().all(|s| (s.pitch_deg + 30.0).abs() <= 0.01), "pitch left −30°");
    assert_eq!(after.counters().resyncs, 0, "{:?}", after.counters());
}

#[test]
fn turntable_process_adopts_the_controller_counts_after_kill_9() {
    let group = TestGroup::new("turntable-restart");
    let tty = group.dir.path().join("turntable.tty");
    let limits = TurntableLimits::default();
    let cfg = StepperConfig { history_s: 30.0, ..StepperConfig::from_limits(&limits) };
    let stepper = SharedStepper::new(StepperModel::new(cfg, monotonic_ns()));
    let device = VirtualStepper::spawn(&tty, stepper.clone()).unwrap();
    let config = group.write_config(&format!("[turntable]\ndevice = {:?}\n", tty.display().to_string()));
    let scenario = tilt3d_tests::workspace_root().join("processes/sim/scenarios/rotating-table.toml");
    let spawn = |n: u32| {
        let log = group.dir.path().join(format!("turntable-{n}.log"));
        let mut cmd = Command::new(bin("tilt3d-turntable"));
        cmd.arg("--config").arg(&config).arg("--program").arg(&scenario);
        (ChildGuard::spawn_logged("tilt3d-turntable", &mut cmd, &log), log)
    };
    let ipc = Ipc::new("test_client", &group.ipc).unwrap();
    let states = ipc.consumer::<TurntableState>(services::TURNTABLE_STATE).unwrap();
    // Truth tolerance of motion_bins.rs (backlash + cross-process stamp
    // uncertainty), plus half the play a restarted estimate may be off.
    let tol = |rate: f64| 0.01 + rate.abs() * 0.0005 + HALF_PLAY_DEG;
    let check = |s: &TurntableState, what: &str, log: &Path| {
        let (pan, pitch) = stepper.angles_deg_at(s.stamp_ns);
        assert!(
            (pan - s.pan_deg).abs() <= tol(s.pan_rate_dps) && (pitch - s.pitch_deg).abs() <= tol(s.pitch_rate_dps),
            "{what}: {s:?} vs the table's ({pan}, {pitch})\n{}",
            read_log(log)
        );
    };

    let (mut first, log1) = spawn(1);
    let start = Instant::now();
    let mut life1: Vec<TurntableState> = Vec::new();
    // Run until the sweep is under way and the pan is well away from 0°.
    while !life1.last().is_some_and(|s| s.pan_deg.abs() > 30.0 && (s.pitch_deg + 30.0).abs() < 0.01) {
        life1.extend(collect_for(&states, 0.05));
        assert!(start.elapsed() < Duration::from_secs(20), "the sweep never got under way\n{}", read_log(&log1));
    }
    first.signal(9);
    first.wait_timeout(Duration::from_secs(5)).expect("tilt3d-turntable survived SIGKILL");
    life1.extend(collect_for(&states, 0.05));
    let last = *life1.last().unwrap();
    check(&last, "last state before the kill", &log1);
    // The controller runs out its queue and stops; nobody sends pulses.
    std::thread::sleep(Duration::from_millis(300));
    let (pan_stopped, _) = stepper.angles_deg_at(monotonic_ns());
    assert!((pan_stopped - last.pan_deg).abs() < 16.0 * 0.05 + 0.02, "table at {pan_stopped} after {last:?}");

    let spawned = Instant::now();
    let (mut second, log2) = spawn(2);
    let first_after = loop {
        let mut got = None;
        states
            .drain(|s| {
                if got.is_none() && s.stamp_ns > last.stamp_ns {
                    got = Some(*s);
                }
            })
            .unwrap();
        if let Some(s) = got {
            break s;
        }
        assert!(spawned.elapsed() < Duration::from_secs(5), "no state after the restart\n{}", read_log(&log2));
        std::thread::sleep(Duration::from_millis(2));
    };
    let reattach = spawned.elapsed();
    assert!(reattach <= Duration::from_secs(1), "first state {reattach:?} after the restart");
    check(&first_after, "first state after the restart", &log2);
    assert!(
        (first_after.pan_deg - pan_stopped).abs() <= 0.02 && first_after.pan_deg.abs() > 29.0,
        "the restarted controller does not start from the table's angle {pan_stopped}: {first_after:?}"
    );
    let life2 = collect_for(&states, 3.0);
    assert!(life2.len() >= 500, "{} states in 3 s after the restart", life2.len());
    let mut seen = vec![first_after];
    seen.extend(&life2);
    for s in &seen {
        check(s, "after the restart", &log2);
        assert_eq!(s.fault_bits & !turntable_faults::DEVICE_TIMEOUT, 0, "{s:?}");
        assert_ne!(s.flags & turntable_flags::PROGRAM_RUNNING, 0, "{s:?}");
    }
    assert_continuous(&seen, &limits, "after the restart");
    let pan_span = seen.iter().map(|s| s.pan_deg).fold(f64::MIN, f64::max)
        - seen.iter().map(|s| s.pan_deg).fold(f64::MAX, f64::min);
    assert!(pan_span > 20.0, "the sweep did not run on: pan moved {pan_span}° in 3 s");
    assert!(seen.iter().all(|s| (s.pitch_deg + 30.0).abs() < 0.02), "pitch left −30° after the restart");
    let log = read_log(&log2);
    assert!(log.contains("motion controller position adopted"), "{log}");

    second.signal(15);
    let status = second.wait_timeout(Duration::from_secs(5)).expect("tilt3d-turntable did not stop on SIGTERM");
    assert!(status.success(), "{status:?}");
    device.stop();
}
