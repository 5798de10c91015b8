//! kill -9 of tilt3d-pose while the (virtual) base keeps driving: the
//! restarted process continues the dead reckoning from its state file plus
//! the base's readings since, within 1 s, and the poses stay on the truth —
//! no jump back to `--start` (issue "process group": the map must stay right).

use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use tilt3d_common::clock::monotonic_ns;
use tilt3d_common::ipc::{Consumer, Ipc};
use tilt3d_shared_types::{PoseStamped, pose_flags, services};
use tilt3d_sim_devices::base::{BaseNoise, BaseSensorModel, VirtualBase};
use tilt3d_sim_devices::{BaseTruth, BaseTruthSample};
use tilt3d_tests::{ChildGuard, TestGroup, bin};

const SPEED_MPS: f64 = 0.3;
const YAW_RATE_DPS: f64 = 6.0;

/// A left arc at constant speed and yaw rate from `epoch_ns` (truth frame:
/// at the origin, heading 0 at the epoch).
struct Arc_ {
    epoch_ns: u64,
}

impl Arc_ {
    /// (x, y, heading) in the truth frame at `stamp_ns`.
    fn at(&self, stamp_ns: u64) -> (f64, f64, f64) {
        let t = stamp_ns.saturating_sub(self.epoch_ns) as f64 * 1e-9;
        let w = YAW_RATE_DPS.to_radians();
        let r = SPEED_MPS / w;
        (r * (w * t).sin(), r * (1.0 - (w * t).cos()), YAW_RATE_DPS * t)
    }
}

impl BaseTruth for Arc_ {
    fn sample_at(&self, stamp_ns: u64) -> BaseTruthSample {
        let (x_m, y_m, heading_deg) = self.at(stamp_ns);
        let t = stamp_ns.saturating_sub(self.epoch_ns) as f64 * 1e-9;
        BaseTruthSample {
            distance_m: SPEED_MPS * t,
            x_m,
            y_m,
            heading_deg,
            speed_mps: SPEED_MPS,
            yaw_rate_dps: YAW_RATE_DPS,
            ..Default::default()
        }
    }
}

/// The truth in the pose process's world frame: `--start` is where the
/// first sample was taken (at `t1_ns`).
struct WorldTruth<'a> {
    truth: &'a Arc_,
    start: (f64, f64, f64),
    t1_ns: u64,
}

impl WorldTruth<'_> {
    fn at(&self, stamp_ns: u64) -> (f64, f64, f64) {
        let (x1, y1, h1) = self.truth.at(self.t1_ns);
        let (x, y, h) = self.truth.at(stamp_ns);
        let rot = (self.start.2 - h1).to_radians();
        let (s, c) = rot.sin_cos();
        let (dx, dy) = (x - x1, y - y1);
        (self.start.0 + c * dx - s * dy, self.start.1 + s * dx + c * dy, self.start.2 + h - h1)
    }

    /// Position and heading error of `p`.
    fn error(&self, p: &PoseStamped) -> (f64, f64) {
        let (x, y, h) = self.at(p.stamp_ns);
        ((p.x_m - x).hypot(p.y_m - y), (p.heading_deg - h).abs())
    }
}

fn valid(ps: &[PoseStamped]) -> Vec<PoseStamped> {
    ps.iter().filter(|p| p.flags & pose_flags::VALID != 0).copied().collect()
}

fn collect(consumer: &Consumer<PoseStamped>, secs: f64) -> Vec<PoseStamped> {
    let end = Instant::now() + Duration::from_secs_f64(secs);
    let mut out = Vec::new();
    while Instant::now() < end {
        consumer.drain(|s| out.push(*s)).unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }
    out
}

/// Waits up to `timeout` for a valid pose stamped after `after_ns`.
fn first_valid_after(consumer: &Consumer<PoseStamped>, after_ns: u64, timeout: Duration) -> Option<PoseStamped> {
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        let mut found = None;
        consumer
            .drain(|p| {
                if found.is_none() && p.flags & pose_flags::VALID != 0 && p.stamp_ns > after_ns {
                    found = Some(*p);
                }
            })
            .unwrap();
        if found.is_some() {
            return found;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    None
}

fn log_of(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_default()
}

#[test]
fn pose_process_resumes_dead_reckoning_after_kill_9() {
    let group = TestGroup::new("pose-restart");
    let tty = group.dir.path().join("base.tty");
    let epoch = monotonic_ns();
    let truth = Arc::new(Arc_ { epoch_ns: epoch });
    let base = VirtualBase::spawn(
        &tty,
        truth.clone(),
        BaseSensorModel::with_seed(BaseNoise::default(), 1, epoch),
        100.0,
    )
    .unwrap();
    let config = group.write_config(&format!("[pose]\ndevice = {:?}\n", tty.display().to_string()));
    // The default `pose.state_path` is relative: beside the config file.
    let state_path = group.dir.path().join("tilt3d-pose.state");
    let start = (1.0, 2.0, 90.0);
    let spawn = |n: u32| {
        let log = group.dir.path().join(format!("pose-{n}.log"));
        let child = ChildGuard::spawn(
            "tilt3d-pose",
            Command::new(bin("tilt3d-pose"))
                .arg("--config")
                .arg(&config)
                .arg("--start")
                .arg("1,2,90")
                .stderr(Stdio::from(std::fs::File::create(&log).unwrap())),
        );
        (child, log)
    };
    let ipc = Ipc::new("test_client", &group.ipc).unwrap();
    let poses = ipc.consumer::<PoseStamped>(services::POSE).unwrap();

    // First life: 3 s of driving.
    let (mut first, log1) = spawn(1);
    let p1 = first_valid_after(&poses, 0, Duration::from_secs(10)).unwrap_or_else(|| panic!("no valid pose:\n{}", log_of(&log1)));
    assert_eq!((p1.x_m, p1.y_m, p1.heading_deg), start, "the first pose is --start");
    let world = WorldTruth { truth: &truth, start, t1_ns: p1.stamp_ns };
    let life1 = valid(&collect(&poses, 3.0));
    assert!(life1.len() >= 270, "{} valid poses in 3 s", life1.len());
    // The frame is anchored on the first pose's stamp (its receive time, a
    // few ms late): 1 cm and 0.1° cover that.
    for p in &life1 {
        let (e, eh) = world.error(p);
        assert!(e < 0.01 && eh < 0.1, "before the kill: {p:?} off the truth by {e} m, {eh}°");
    }
    assert!(state_path.exists(), "no state file at {}", state_path.display());

    first.signal(9);
    first.wait_timeout(Duration::from_secs(5)).expect("tilt3d-pose survived SIGKILL");
    let mut last_before = *life1.last().unwrap();
    poses.drain(|p| last_before = if p.flags & pose_flags::VALID != 0 { *p } else { last_before }).unwrap();
    // The base keeps driving while nobody listens: 0.15 m and 3°.
    std::thread::sleep(Duration::from_millis(500));

    // Second life: it must continue, not start over at (1, 2).
    let spawned = Instant::now();
    let (mut second, log2) = spawn(2);
    let p2 = first_valid_after(&poses, last_before.stamp_ns, Duration::from_secs(5))
        .unwrap_or_else(|| panic!("no pose after the restart:\n{}", log_of(&log2)));
    let reattach = spawned.elapsed();
    assert!(reattach <= Duration::from_secs(1), "first pose {reattach:?} after the restart");
    let gap_s = (p2.stamp_ns - last_before.stamp_ns) as f64 * 1e-9;
    let (e, eh) = world.error(&p2);
    assert!(
        e < 0.01 && eh < 0.1,
        "first pose after the restart {p2:?} is {e} m / {eh}° off the truth (gap {gap_s} s)\n{}",
        log_of(&log2)
    );
    let moved = (p2.x_m - start.0).hypot(p2.y_m - start.1);
    assert!(moved > 0.9, "only {moved} m from --start: the pose went back to the start");
    assert!(
        p2.position_sigma_m >= last_before.position_sigma_m && p2.heading_sigma_deg >= last_before.heading_sigma_deg,
        "the uncertainty started over: {p2:?} after {last_before:?}"
    );
    let life2 = valid(&collect(&poses, 2.0));
    assert!(life2.len() >= 180, "{} valid poses in 2 s after the restart", life2.len());
    for p in &life2 {
        let (e, eh) = world.error(p);
        assert!(e < 0.01 && eh < 0.1, "after the restart: {p:?} off the truth by {e} m, {eh}°");
    }
    for w in life2.windows(2) {
        assert!(w[1].stamp_ns > w[0].stamp_ns, "stamps went back: {w:?}");
    }
    let log = log_of(&log2);
    assert!(log.contains("resuming dead reckoning from the state file"), "{log}");
    assert!(log.contains("the base's readings continued across the gap"), "{log}");

    // A corrupt state file: a logged fresh start at --start, not a crash.
    second.signal(9);
    second.wait_timeout(Duration::from_secs(5)).expect("tilt3d-pose survived SIGKILL");
    std::fs::write(&state_path, b"format = tilt3d-pose-state/1\nx_m = 1\x00\xff").unwrap();
    let last2 = *life2.last().unwrap();
    let (mut third, log3) = spawn(3);
    let p3 = first_valid_after(&poses, last2.stamp_ns, Duration::from_secs(5))
        .unwrap_or_else(|| panic!("no pose after a corrupt state file:\n{}", log_of(&log3)));
    assert_eq!((p3.x_m, p3.y_m, p3.heading_deg), start, "a refused state file starts at --start");
    let log = log_of(&log3);
    assert!(log.contains("state file refused") && log.contains("tilt3d-pose.state"), "{log}");
    collect(&poses, 0.5);
    third.signal(15);
    let status = third.wait_timeout(Duration::from_secs(5)).expect("tilt3d-pose did not stop on SIGTERM");
    assert!(status.success(), "{status:?}\n{log}");
    let saved = tilt3d_pose::state_file::load(&state_path).unwrap().expect("state written at exit");
    assert!(saved.x_m != start.0 || saved.y_m != start.1, "the state file was replaced by the new run's");
    base.stop();
}
