//! The turntable controller closed over the stepper model in simulated time:
//! the offline path the simulator runs (no I/O, no wall clock).

use tilt3d_config::{TurntableLimits, TurntableSegment};
use tilt3d_shared_types::{TurntableCommand, TurntableCommandKind, turntable_faults, turntable_flags};
use tilt3d_sim_devices::TurntableTruth;
use tilt3d_sim_devices::stepper::{SharedStepper, StepperConfig, StepperModel};
use tilt3d_turntable::{ControllerSettings, TurntableController};

const TICK_NS: u64 = 5_000_000;

fn settings() -> ControllerSettings {
    ControllerSettings { tick_ns: TICK_NS, lost_after_ns: 200_000_000, reconnect_every_ns: 500_000_000 }
}

fn nod() -> Vec<TurntableSegment> {
    vec![TurntableSegment::Nod {
        pan_deg: 0.0,
        pitch_min_deg: -40.0,
        pitch_max_deg: 10.0,
        duration_s: 30.0,
        speed_dps: None,
    }]
}

#[test]
fn nod_program_bookkeeping_tracks_the_true_table() {
    let limits = TurntableLimits::default();
    let stepper = SharedStepper::new(StepperModel::new(StepperConfig::from_limits(&limits), 0));
    let mut ctl = TurntableController::new(settings(), limits, nod(), true, stepper.clone()).unwrap();
    let (mut lo, mut hi) = (f64::MAX, f64::MIN);
    let mut worst = 0.0f64;
    let mut last_stamp = 0;
    for k in 1..=6000u64 {
        let s = ctl.step(k * TICK_NS);
        assert!(s.stamp_ns >= last_stamp, "stamps go back at tick {k}");
        last_stamp = s.stamp_ns;
        let (pan, pitch) = stepper.angles_deg_at(s.stamp_ns);
        worst = worst.max((pitch - s.pitch_deg).abs()).max((pan - s.pan_deg).abs());
        lo = lo.min(pitch);
        hi = hi.max(pitch);
        assert_eq!(s.fault_bits, 0, "tick {k}: {s:?}");
        assert_ne!(s.flags & turntable_flags::PROGRAM_RUNNING, 0);
        assert!(s.pitch_rate_dps.abs() <= 8.0 + 1e-9, "{s:?}");
    }
    // The bookkeeping models the play: within a pulse of the truth, and
    // certainly within the 0.01° backlash.
    assert!(worst <= 0.0015, "bookkeeping off by {worst}°");
    // The nod reached both ends (the table sits within half the play of them).
    assert!((lo + 40.0).abs() <= 0.0051 && (hi - 10.0).abs() <= 0.0051, "pitch range [{lo}, {hi}]");
    let c = ctl.counters();
    assert_eq!((c.resyncs, c.device_refusals, c.timeouts), (0, 0, 0), "{c:?}");
}

#[test]
fn hold_settles_and_move_refusals_leave_the_table_alone() {
    let limits = TurntableLimits::default();
    let stepper = SharedStepper::new(StepperModel::new(StepperConfig::from_limits(&limits), 0));
    let hold = vec![TurntableSegment::Hold { pan_deg: 30.0, pitch_deg: -45.0, duration_s: 1.0 }];
    let mut ctl = TurntableController::new(settings(), limits, hold, true, stepper.clone()).unwrap();
    let mut t = 0;
    for _ in 0..1400 {
        t += TICK_NS;
        ctl.step(t);
    }
    let s = ctl.step(t + TICK_NS);
    assert_ne!(s.flags & turntable_flags::SETTLED, 0, "{s:?}");
    assert_eq!(s.flags & turntable_flags::MOVING, 0, "{s:?}");
    assert!((s.pan_deg - 30.0).abs() <= 0.0051 && (s.pitch_deg + 45.0).abs() <= 0.0051, "{s:?}");
    let over = TurntableCommand {
        kind: TurntableCommandKind::MoveTo as u32,
        _reserved: 0,
        pan_deg: 0.0,
        pitch_deg: 0.0,
        pan_speed_dps: 30.0,
        pitch_speed_dps: 0.0,
    };
    let r = ctl.handle_command(&over);
    assert_eq!(r.accepted, 0);
    assert_eq!(r.reason(), "pan speed 30 deg/s exceeds the maximum 16 deg/s");
    let out = TurntableCommand { pitch_deg: 20.0, pan_speed_dps: 0.0, ..over };
    assert_eq!(ctl.handle_command(&out).reason(), "pitch 20° is outside the pitch limits [-50, 15]");
    t += 2 * TICK_NS;
    for _ in 0..200 {
        t += TICK_NS;
        ctl.step(t);
    }
    let (pan, pitch) = stepper.angles_deg_at(t);
    assert!((pan - 30.0).abs() <= 0.0051 && (pitch + 45.0).abs() <= 0.0051);
    // A valid move is executed.
    let ok = TurntableCommand { pan_deg: -10.0, pitch_deg: 5.0, pan_speed_dps: 0.0, ..over };
    assert_eq!(ctl.handle_command(&ok).accepted, 1);
    // 50° of pitch at 8°/s: 6.35 s.
    for _ in 0..1400 {
        t += TICK_NS;
        ctl.step(t);
    }
    let (pan, pitch) = stepper.angles_deg_at(t);
    assert!((pan + 10.0).abs() <= 0.0051 && (pitch - 5.0).abs() <= 0.0051, "({pan}, {pitch})");
}

#[test]
fn limit_switch_stops_the_table_and_is_reported() {
    // Switches closer than the configured limits: the controller's plan runs
    // into them, the device cuts the pulses, the state reports PAN_LIMIT and
    // the bookkeeping adopts the real counts instead of running away.
    let limits = TurntableLimits::default();
    let cfg = StepperConfig { pan_switch_deg: (-20.0, 20.0), ..StepperConfig::from_limits(&limits) };
    let stepper = SharedStepper::new(StepperModel::new(cfg, 0));
    let hold = vec![TurntableSegment::Hold { pan_deg: 40.0, pitch_deg: 0.0, duration_s: 1.0 }];
    let mut ctl = TurntableController::new(settings(), limits, hold, true, stepper.clone()).unwrap();
    let mut s = ctl.step(TICK_NS);
    for k in 2..=800u64 {
        s = ctl.step(k * TICK_NS);
    }
    assert_ne!(s.fault_bits & turntable_faults::PAN_LIMIT, 0, "{s:?}");
    let (pan, _) = stepper.angles_deg_at(s.stamp_ns);
    assert!(pan <= 20.0 && pan > 19.9, "table at {pan}");
    assert!((s.pan_deg - pan).abs() <= 0.0015, "bookkeeping {} vs table {pan}", s.pan_deg);
    assert!(ctl.counters().resyncs > 0);
}
