//! kill -9 of tilt3d-pose while the (virtual) base keeps driving: the
//! restarted process continues the dead reckoning from its state file plus
//! the base's readings since, within 1 s, and the poses stay on the truth —
//! no jump back to `--start` (issue "process group": the map must stay right).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tilt3d_common::clock::monotonic_ns;
use tilt3d_common::ipc::{Consumer, Ipc};
use tilt3d_shared_types::{PoseStamped, pose_flags, services};
use tilt3d_sim_devices::base::{BaseNoise, BaseSensorModel, VirtualBase};
use tilt3d_sim_devices::{BaseTruth, BaseTruthSample};
use tilt3d_tests::{ChildGuard, TestGroup, bin, collect_for, read_log};

const SPEED_MPS: f64 = 0.3;
const YAW_RATE_DPS: f64 = 6.0;

/// A left arc at constant speed and yaw rate from `epoch_ns` (truth frame:
/// at the origin, heading 0 at the epoch).
struct ArcDrive {
    epoch_ns: u64,
}

impl ArcDrive {
    /// (x, y, heading) in the truth frame at `stamp_ns`.
    fn at(&self, stamp_ns: u64) -> (f64, f64, f64) {
        let t = stamp_ns.saturating_sub(self.epoch_ns) as f64 * 1e-9;
        let w = YAW_RATE_DPS.to_radians();
        let r = SPEED_MPS / w;
        (r * (w * t).sin(), r * (1.0 - (w * t).cos()), YAW_RATE_DPS * t)
    }
}

impl BaseTruth for ArcDrive {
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
/// first sample was taken, at `t1_ns`.
struct WorldTruth<'a> {
    truth: &'a ArcDrive,
    start: (f64, f64, f64),
    t1_ns: f64,
}

impl<'a> WorldTruth<'a> {
    /// The frame of a run whose poses (after the first) are `poses`: on an
    /// arc the heading is linear in time, so each pose says when its run's
    /// first sample was taken; the median ignores the first stamps' mapping
    /// error (they are receive times until the device clock is learnt).
    fn fit(truth: &'a ArcDrive, start: (f64, f64, f64), poses: &[PoseStamped]) -> Self {
        let mut t1: Vec<f64> =
            poses.iter().map(|p| p.stamp_ns as f64 - (p.heading_deg - start.2) / YAW_RATE_DPS * 1e9).collect();
        t1.sort_by(f64::total_cmp);
        Self { truth, start, t1_ns: t1[t1.len() / 2] }
    }

    /// The true world position when the true heading is `p`'s, and when that
    /// was: errors are (distance from there, |p.stamp − then|). The first
    /// catches a pose off the path, the second one in the wrong place along
    /// it (e.g. back at the start).
    fn error(&self, p: &PoseStamped) -> (f64, f64) {
        let t_ns = self.t1_ns + (p.heading_deg - self.start.2) / YAW_RATE_DPS * 1e9;
        let (x1, y1, h1) = self.truth.at(self.t1_ns as u64);
        let (x, y, _) = self.truth.at(t_ns as u64);
        let (s, c) = (self.start.2 - h1).to_radians().sin_cos();
        let (dx, dy) = (x - x1, y - y1);
        let (wx, wy) = (self.start.0 + c * dx - s * dy, self.start.1 + s * dx + c * dy);
        ((p.x_m - wx).hypot(p.y_m - wy), (p.stamp_ns as f64 - t_ns).abs() * 1e-9)
    }
}

/// On the path within quantisation (0.1 mm, 0.001°), at the time of its
/// stamp within what a loaded machine's stamping allows.
fn assert_on_truth(world: &WorldTruth<'_>, p: &PoseStamped, when: &str, log: &Path) {
    let (e_m, e_s) = world.error(p);
    assert!(e_m < 0.005 && e_s < 0.05, "{when}: {p:?} is {e_m} m off the path, {e_s} s off in time\n{}", read_log(log));
}

fn valid(ps: &[PoseStamped]) -> Vec<PoseStamped> {
    ps.iter().filter(|p| p.flags & pose_flags::VALID != 0).copied().collect()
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

/// tilt3d-pose from `--start 1,2,90`, logging to `pose-<n>.log`.
fn spawn_pose(group: &TestGroup, config: &Path, n: u32) -> (ChildGuard, PathBuf) {
    let log = group.dir.path().join(format!("pose-{n}.log"));
    let mut cmd = Command::new(bin("tilt3d-pose"));
    cmd.arg("--config").arg(config).arg("--start").arg("1,2,90");
    (ChildGuard::spawn_logged("tilt3d-pose", &mut cmd, &log), log)
}

#[test]
fn pose_process_resumes_dead_reckoning_after_kill_9() {
    let group = TestGroup::new("pose-restart");
    let tty = group.dir.path().join("base.tty");
    let epoch = monotonic_ns();
    let truth = Arc::new(ArcDrive { epoch_ns: epoch });
    let base =
        VirtualBase::spawn(&tty, truth.clone(), BaseSensorModel::with_seed(BaseNoise::default(), 1, epoch), 100.0)
            .unwrap();
    let config = group.write_config(&format!("[pose]\ndevice = {:?}\n", tty.display().to_string()));
    // The default `pose.state_path` is relative: beside the config file.
    let state_path = group.dir.path().join("tilt3d-pose.state");
    let start = (1.0, 2.0, 90.0);
    let spawn = |n: u32| spawn_pose(&group, &config, n);
    let ipc = Ipc::new("test_client", &group.ipc).unwrap();
    let poses = ipc.consumer::<PoseStamped>(services::POSE).unwrap();

    // First life: 3 s of driving.
    let (mut first, log1) = spawn(1);
    let p1 = first_valid_after(&poses, 0, Duration::from_secs(10))
        .unwrap_or_else(|| panic!("no valid pose:\n{}", read_log(&log1)));
    assert_eq!((p1.x_m, p1.y_m, p1.heading_deg), start, "the first pose is --start");
    let life1 = valid(&collect_for(&poses, 3.0));
    assert!(life1.len() >= 270, "{} valid poses in 3 s", life1.len());
    let world = WorldTruth::fit(&truth, start, &life1);
    for p in &life1 {
        assert_on_truth(&world, p, "before the kill", &log1);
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
        .unwrap_or_else(|| panic!("no pose after the restart:\n{}", read_log(&log2)));
    let reattach = spawned.elapsed();
    assert!(reattach <= Duration::from_secs(1), "first pose {reattach:?} after the restart");
    assert_on_truth(&world, &p2, "first pose after the restart", &log2);
    let moved = (p2.x_m - start.0).hypot(p2.y_m - start.1);
    assert!(moved > 0.9, "only {moved} m from --start: the pose went back to the start");
    assert!(
        p2.position_sigma_m >= last_before.position_sigma_m && p2.heading_sigma_deg >= last_before.heading_sigma_deg,
        "the uncertainty started over: {p2:?} after {last_before:?}"
    );
    let life2 = valid(&collect_for(&poses, 2.0));
    assert!(life2.len() >= 180, "{} valid poses in 2 s after the restart", life2.len());
    for p in &life2 {
        assert_on_truth(&world, p, "after the restart", &log2);
    }
    for w in life2.windows(2) {
        assert!(w[1].stamp_ns >= w[0].stamp_ns, "stamps went back: {w:?}");
    }
    let log = read_log(&log2);
    assert!(log.contains("resuming dead reckoning from the state file"), "{log}");
    assert!(log.contains("the base's readings continued across the gap"), "{log}");

    // A corrupt state file: a logged fresh start at --start, not a crash.
    second.signal(9);
    second.wait_timeout(Duration::from_secs(5)).expect("tilt3d-pose survived SIGKILL");
    std::fs::write(&state_path, b"format = tilt3d-pose-state/1\nx_m = 1\x00\xff").unwrap();
    let mut last2 = *life2.last().unwrap();
    poses.drain(|p| last2 = if p.flags & pose_flags::VALID != 0 { *p } else { last2 }).unwrap();
    let (mut third, log3) = spawn(3);
    let p3 = first_valid_after(&poses, last2.stamp_ns, Duration::from_secs(5))
        .unwrap_or_else(|| panic!("no pose after a corrupt state file:\n{}", read_log(&log3)));
    assert_eq!((p3.x_m, p3.y_m, p3.heading_deg), start, "a refused state file starts at --start");
    let log = read_log(&log3);
    assert!(log.contains("state file refused") && log.contains("tilt3d-pose.state"), "{log}");
    collect_for(&poses, 0.5);
    third.signal(15);
    let status = third.wait_timeout(Duration::from_secs(5)).expect("tilt3d-pose did not stop on SIGTERM");
    assert!(status.success(), "{status:?}\n{log}");
    let saved = tilt3d_pose::state_file::load(&state_path).unwrap().expect("state written at exit");
    assert!(saved.x_m != start.0 || saved.y_m != start.1, "the state file was replaced by the new run's");
    base.stop();
}

#[test]
fn pose_keeps_the_saved_pose_when_the_base_rebooted_meanwhile() {
    let group = TestGroup::new("pose-base-reboot");
    let tty = group.dir.path().join("base.tty");
    let epoch = monotonic_ns();
    let truth = Arc::new(ArcDrive { epoch_ns: epoch });
    let spawn_base = || {
        // A base powered up now: clock, odometry and gyro from 0.
        VirtualBase::spawn(
            &tty,
            truth.clone(),
            BaseSensorModel::with_seed(BaseNoise::default(), 1, monotonic_ns()),
            100.0,
        )
        .unwrap()
    };
    let base = spawn_base();
    let config = group.write_config(&format!("[pose]\ndevice = {:?}\n", tty.display().to_string()));
    let state_path = group.dir.path().join("tilt3d-pose.state");
    let spawn = |n: u32| spawn_pose(&group, &config, n);
    let ipc = Ipc::new("test_client", &group.ipc).unwrap();
    let poses = ipc.consumer::<PoseStamped>(services::POSE).unwrap();

    let (mut first, log1) = spawn(1);
    first_valid_after(&poses, 0, Duration::from_secs(10))
        .unwrap_or_else(|| panic!("no valid pose:\n{}", read_log(&log1)));
    collect_for(&poses, 1.5);
    first.signal(9);
    first.wait_timeout(Duration::from_secs(5)).expect("tilt3d-pose survived SIGKILL");
    poses.drain(|_| {}).unwrap();
    // The base reboots while nobody listens.
    base.stop();
    std::thread::sleep(Duration::from_millis(300));
    let base = spawn_base();
    let saved = tilt3d_pose::state_file::load(&state_path).unwrap().expect("a state file");
    assert!((saved.x_m - 1.0).hypot(saved.y_m - 2.0) > 0.3, "saved pose {saved:?} is still at the start");

    let (mut second, log2) = spawn(2);
    let p2 = first_valid_after(&poses, saved.stamp_ns, Duration::from_secs(5))
        .unwrap_or_else(|| panic!("no pose after the restart:\n{}", read_log(&log2)));
    // Motion between the last save and the reboot is lost (logged); the
    // pose is the saved one, not --start.
    assert_eq!((p2.x_m, p2.y_m, p2.heading_deg), (saved.x_m, saved.y_m, saved.heading_deg), "{saved:?}");
    let life2 = valid(&collect_for(&poses, 1.5));
    let last = life2.last().unwrap();
    let dt = (last.stamp_ns - p2.stamp_ns) as f64 * 1e-9;
    // From there on it follows the base's new zeros: the arc's speed and turn rate.
    let moved = (last.x_m - p2.x_m).hypot(last.y_m - p2.y_m);
    assert!((moved - SPEED_MPS * dt).abs() < 0.01, "moved {moved} m in {dt} s");
    assert!(((last.heading_deg - p2.heading_deg) - YAW_RATE_DPS * dt).abs() < 0.1, "{p2:?} -> {last:?}");
    let log = read_log(&log2);
    assert!(log.contains("resumed at the saved pose as the new origin") && log.contains("clock went back"), "{log}");
    second.signal(15);
    second.wait_timeout(Duration::from_secs(5)).expect("tilt3d-pose did not stop on SIGTERM");
    base.stop();
}
