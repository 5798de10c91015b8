//! The robot's real serial backends against the virtual devices on real
//! ptys: the turntable controller drives the virtual stepper through a nod
//! program, the pose backend dead-reckons the virtual base's stream.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use tilt3d_common::clock::{monotonic_ns, sleep_until_ns};
use tilt3d_config::{TurntableLimits, TurntableSegment};
use tilt3d_pose::{BaseDevice, DeadReckoner, DeadReckoningSettings, PoseEstimator, SerialBase, StartPose};
use tilt3d_shared_types::{TurntableState, pose_flags, turntable_faults};
use tilt3d_sim_devices::base::{BaseNoise, BaseSensorModel, VirtualBase};
use tilt3d_sim_devices::stepper::{SharedStepper, StepperConfig, StepperModel, VirtualStepper};
use tilt3d_sim_devices::{BaseTruth, BaseTruthSample, TurntableTruth};
use tilt3d_turntable::{ControllerSettings, SerialMotionController, TurntableController, protocol};

const TICK_NS: u64 = 5_000_000;

fn tty(dir: &tempfile::TempDir, name: &str) -> PathBuf {
    dir.path().join(name)
}

struct Rig {
    _dir: tempfile::TempDir,
    device: VirtualStepper,
    stepper: SharedStepper,
    ctl: TurntableController<SerialMotionController>,
    next_ns: u64,
}

impl Rig {
    fn new(program: Vec<TurntableSegment>) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let path = tty(&dir, "turntable");
        let limits = TurntableLimits::default();
        let stepper = SharedStepper::new(StepperModel::new(StepperConfig::from_limits(&limits), monotonic_ns()));
        let device = VirtualStepper::spawn(&path, stepper.clone()).unwrap();
        let port = SerialMotionController::open(&path, protocol::DEFAULT_BAUD, Duration::from_millis(50)).unwrap();
        let settings =
            ControllerSettings { tick_ns: TICK_NS, lost_after_ns: 300_000_000, reconnect_every_ns: 50_000_000 };
        let ctl = TurntableController::new(settings, limits, program, true, port).unwrap();
        Self { _dir: dir, device, stepper, ctl, next_ns: monotonic_ns() }
    }

    /// One real-time tick at 200 Hz.
    fn step(&mut self) -> TurntableState {
        self.next_ns += TICK_NS;
        sleep_until_ns(self.next_ns);
        self.ctl.step(monotonic_ns())
    }

    /// |bookkeeping − truth| at the state's own stamp, degrees.
    fn error_deg(&self, s: &TurntableState) -> f64 {
        let (pan, pitch) = self.stepper.angles_deg_at(s.stamp_ns);
        (pan - s.pan_deg).abs().max((pitch - s.pitch_deg).abs())
    }
}

#[test]
fn serial_controller_follows_a_nod_on_the_virtual_stepper() {
    let nod = TurntableSegment::Nod {
        pan_deg: 2.0,
        pitch_min_deg: -20.0,
        pitch_max_deg: 5.0,
        duration_s: 60.0,
        speed_dps: None,
    };
    let mut rig = Rig::new(vec![nod]);
    let start = monotonic_ns();
    let (mut lo, mut hi) = (f64::MAX, f64::MIN);
    let mut worst = 0.0f64;
    let mut states = 0u64;
    let mut prev_stamp = 0;
    // 25° at 8°/s ≈ 3.2 s per leg: 8 s is up, down and up again.
    while monotonic_ns() - start < 8_000_000_000 {
        let s = rig.step();
        if !rig.ctl.synced() {
            continue;
        }
        states += 1;
        // A loaded machine may miss the odd acknowledgement (DEVICE_TIMEOUT
        // for that tick); losing the controller is a failure.
        assert_eq!(s.fault_bits & !turntable_faults::DEVICE_TIMEOUT, 0, "{s:?}");
        assert!(s.stamp_ns >= prev_stamp);
        prev_stamp = s.stamp_ns;
        worst = worst.max(rig.error_deg(&s));
        let (_, pitch) = rig.stepper.angles_deg_at(s.stamp_ns);
        lo = lo.min(pitch);
        hi = hi.max(pitch);
    }
    // Bookkeeping against the true (backlash-affected) table: within the
    // 0.01° play, at the instant each state claims.
    assert!(worst <= 0.01, "bookkeeping off by {worst}°");
    assert!(lo <= -19.99 && hi >= 4.99, "nod covered only [{lo}, {hi}]");
    assert!(lo >= -20.006 && hi <= 5.006, "nod went past its ends: [{lo}, {hi}]; {:?}", rig.ctl.counters());
    // ≥ 200 Hz states (a loaded machine may miss the odd tick).
    assert!(states as f64 >= 0.9 * 8.0 * 200.0, "only {states} states in 8 s");
    let c = rig.ctl.counters();
    // A starved machine may make the odd ack late (and the tick after it
    // find the queue full); more than 1 % is a fault.
    assert!(c.timeouts * 100 <= c.ticks, "more than 1 % of acks late: {c:?}");
    assert!(c.device_refusals * 100 <= c.ticks, "more than 1 % of ticks refused: {c:?}");
    assert_eq!(rig.stepper.lock().counters().rx_errors, 0);
    rig.device.stop();
}

#[test]
fn controller_survives_garbage_and_a_vanishing_port() {
    let sweep = TurntableSegment::Sweep {
        pitch_deg: 0.0,
        pan_min_deg: -10.0,
        pan_max_deg: 10.0,
        duration_s: 60.0,
        speed_dps: None,
    };
    let mut rig = Rig::new(vec![sweep]);
    for _ in 0..200 {
        rig.step();
    }
    // Line noise before acks: the decoder resynchronises, nothing is lost.
    for _ in 0..20 {
        rig.device.device().inject_garbage(40);
        let s = rig.step();
        assert_eq!(s.fault_bits & turntable_faults::DEVICE_LOST, 0);
    }
    for _ in 0..20 {
        rig.step();
    }
    assert!(rig.ctl.device().decode_stats().garbage_bytes > 0);
    let s = rig.step();
    assert!(rig.error_deg(&s) <= 0.01, "after garbage: {}", rig.error_deg(&s));

    // The port vanishes: DEVICE_LOST, angles frozen; it comes back: recovery.
    rig.device.device().disappear();
    let mut lost = None;
    for _ in 0..100 {
        let s = rig.step();
        if s.fault_bits & turntable_faults::DEVICE_LOST != 0 {
            lost = Some(s);
            break;
        }
    }
    let lost = lost.expect("DEVICE_LOST never reported");
    let frozen = rig.step();
    assert_eq!((frozen.pan_deg, frozen.stamp_ns), (lost.pan_deg, lost.stamp_ns));
    rig.device.device().reappear();
    let mut back = None;
    for _ in 0..400 {
        let s = rig.step();
        if s.fault_bits == 0 && rig.ctl.synced() && s.stamp_ns > lost.stamp_ns {
            back = Some(s);
            break;
        }
    }
    back.expect("controller did not recover after the port reappeared");
    for _ in 0..100 {
        let s = rig.step();
        assert_eq!(s.fault_bits & !turntable_faults::DEVICE_TIMEOUT, 0, "{s:?}");
        assert!(rig.error_deg(&s) <= 0.01, "after reconnect: {}", rig.error_deg(&s));
    }
    assert!(rig.ctl.counters().reconnects >= 1);
    rig.device.stop();
}

/// A robot driving a straight line at 30° from CLOCK_MONOTONIC `epoch_ns`.
struct StraightLine {
    epoch_ns: u64,
    speed_mps: f64,
    heading_deg: f64,
}

impl BaseTruth for StraightLine {
    fn sample_at(&self, stamp_ns: u64) -> BaseTruthSample {
        let t = stamp_ns.saturating_sub(self.epoch_ns) as f64 * 1e-9;
        let d = self.speed_mps * t;
        let (s, c) = self.heading_deg.to_radians().sin_cos();
        BaseTruthSample {
            distance_m: d,
            x_m: d * c,
            y_m: d * s,
            heading_deg: self.heading_deg,
            speed_mps: self.speed_mps,
            ..Default::default()
        }
    }
}

#[test]
fn pose_backend_reproduces_a_straight_path_from_the_virtual_base() {
    let dir = tempfile::tempdir().unwrap();
    let path = tty(&dir, "base");
    let epoch = monotonic_ns();
    let truth = Arc::new(StraightLine { epoch_ns: epoch, speed_mps: 0.25, heading_deg: 30.0 });
    let model = BaseSensorModel::with_seed(BaseNoise::default(), 1, epoch);
    let device = VirtualBase::spawn(&path, truth.clone(), model, 100.0).unwrap();
    let mut base = SerialBase::open(&path, tilt3d_pose::protocol::DEFAULT_BAUD).unwrap();
    let mut est = PoseEstimator::new(DeadReckoner::new(
        DeadReckoningSettings::default(),
        StartPose { heading_deg: 30.0, ..Default::default() },
    ));
    let mut poses = Vec::new();
    while monotonic_ns() - epoch < 3_000_000_000 {
        if let Some(t) = base.next_sample(Duration::from_millis(50)).unwrap() {
            poses.push(est.on_sample(&t).unwrap());
        }
    }
    // Compare the path between a pose taken once the clock mapping has seen
    // a second of samples and the last one, each against the truth at its stamp.
    let reference = poses[poses.len() / 2];
    let last = *poses.last().unwrap();
    let (t0, at) = (truth.sample_at(reference.stamp_ns), truth.sample_at(last.stamp_ns));
    let (dx, dy) = (at.x_m - t0.x_m, at.y_m - t0.y_m);
    let (px, py) = (last.x_m - reference.x_m, last.y_m - reference.y_m);
    // Clock mapping and 0.1 mm odometry steps: well under a millimetre.
    assert!((px - dx).abs() < 1e-3 && (py - dy).abs() < 1e-3, "path ({px}, {py}) vs truth ({dx}, {dy})");
    // Heading 30° throughout: the whole path lies on the 30° line from the start.
    assert!((last.y_m - last.x_m * 30f64.to_radians().tan()).abs() < 1e-6, "{last:?}");
    assert!(dx > 0.25, "robot barely moved: {dx}");
    assert!((last.linear_velocity_mps - 0.25).abs() < 0.01, "{last:?}");
    assert_ne!(last.flags & pose_flags::VALID, 0);
    // The 100 Hz stream (a starved device thread may skip a period), every
    // sample the device sent received and used.
    assert!(poses.len() >= 200, "{} poses in 3 s", poses.len());
    let c = est.reckoner().counters();
    assert_eq!((c.rejected(), c.seq_gaps), (0, 0), "{c:?}");
    assert!(poses.windows(2).all(|w| w[1].stamp_ns > w[0].stamp_ns));
    device.stop();
}

#[test]
fn pose_backend_rides_through_garbage_and_a_base_that_goes_away() {
    let dir = tempfile::tempdir().unwrap();
    let path = tty(&dir, "base");
    let epoch = monotonic_ns();
    let truth = Arc::new(StraightLine { epoch_ns: epoch, speed_mps: 0.2, heading_deg: 0.0 });
    let noise = BaseNoise { odometry_scale: 0.01, gyro_drift_dps: 0.0, tilt_sigma_deg: 0.0 };
    let device = VirtualBase::spawn(&path, truth.clone(), BaseSensorModel::with_seed(noise, 3, epoch), 100.0).unwrap();
    let mut base = SerialBase::open(&path, tilt3d_pose::protocol::DEFAULT_BAUD).unwrap();
    let mut est = PoseEstimator::new(DeadReckoner::new(DeadReckoningSettings::default(), StartPose::default()));
    let run = |base: &mut SerialBase, ms: u64, est: &mut PoseEstimator| -> Result<usize, tilt3d_pose::BaseError> {
        let end = monotonic_ns() + ms * 1_000_000;
        let mut n = 0;
        while monotonic_ns() < end {
            if let Some(t) = base.next_sample(Duration::from_millis(20))? {
                est.on_sample(&t).unwrap();
                n += 1;
            }
        }
        Ok(n)
    };
    run(&mut base, 500, &mut est).unwrap();
    // The reference is a pose taken once the clock mapping has seen half a
    // second of samples: the very first sample's stamp can be off by the
    // line's latency (a few ms, i.e. a millimetre at 0.2 m/s), which would
    // blur the 1 % scale error this test looks for.
    let reference = est.current(true);
    for _ in 0..10 {
        device.device().inject_garbage(60);
        std::thread::sleep(Duration::from_millis(30));
    }
    run(&mut base, 300, &mut est).unwrap();
    assert!(base.decode_stats().garbage_bytes + base.decode_stats().dropped() > 0);
    device.device().disappear();
    let gone = (0..50).any(|_| run(&mut base, 20, &mut est).is_err());
    assert!(gone, "the base's hang-up was not noticed");
    std::thread::sleep(Duration::from_millis(300));
    device.device().reappear();
    let mut reopened = false;
    for _ in 0..100 {
        if base.reconnect().is_ok() {
            reopened = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(reopened, "could not reopen the base after it reappeared");
    assert!(run(&mut base, 500, &mut est).unwrap() >= 40);
    // The base kept its counters (a cable pull, not a restart): the path
    // travelled while it was away is in the first sample after it, and the
    // odometry scale error of 1 % shows in the result.
    let p = est.current(true);
    let truth_x = truth.sample_at(p.stamp_ns).x_m - truth.sample_at(reference.stamp_ns).x_m;
    let travelled_x = p.x_m - reference.x_m;
    assert!(truth_x > 0.2, "{p:?}");
    assert!((travelled_x / truth_x - 1.01).abs() < 0.002, "x {travelled_x} vs truth {truth_x}");
    device.stop();
}
