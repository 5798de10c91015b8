//! The whole process group on the simulator, as the README's main command
//! runs it: the simulator online (virtual LMS291, turntable controller and
//! base on ptys) and the four robot processes over iceoryx2, started by the
//! real launcher. The map it exports is scored against the world like the
//! offline run's.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use tilt3d_mapper::{BeamLog, read_map_export};
use tilt3d_sim::Scenario;
use tilt3d_sim::metrics::{Metrics, RunCounts, TruthLog, score};
use tilt3d_sim::world::World;
use tilt3d_tests::{ChildGuard, bin, children_of, workspace_root};

struct Run {
    summary: serde_json::Value,
    metrics: Metrics,
}

fn launch_file(dir: &Path, scenario: &Path, extra: &str) -> PathBuf {
    let root = workspace_root();
    let p = dir.join("launch.toml");
    std::fs::write(
        &p,
        format!(
            "scenario = {:?}\nrobot_config = {:?}\nout_dir = {:?}\nextra_time_s = 1.5\nstart_delay_s = 2.0\n\
             status_period_ms = 500\n{extra}\n[restart]\nmin_backoff_ms = 100\nmax_backoff_ms = 400\n",
            scenario.display().to_string(),
            root.join("deploy/sim/robot-sim.toml").display().to_string(),
            dir.join("out").display().to_string(),
        ),
    )
    .unwrap();
    p
}

fn obstacle_course() -> PathBuf {
    workspace_root().join("processes/sim/scenarios/obstacle-course.toml")
}

/// Runs the launcher on obstacle-course; `kills` are (seconds after start,
/// process command-name prefix) to SIGKILL while it runs.
fn run_group(kills: &[(f64, &str)]) -> Run {
    run_group_with(&obstacle_course(), "", kills)
}

fn run_group_with(scenario: &Path, extra: &str, kills: &[(f64, &str)]) -> Run {
    let dir = tempfile::tempdir().unwrap();
    let plan = launch_file(dir.path(), scenario, extra);
    let mut launcher = ChildGuard::spawn(
        "tilt3d-launch",
        Command::new(bin("tilt3d-launch")).arg(&plan).stdout(std::process::Stdio::null()).env("RUST_LOG", "warn"),
    );
    let start = Instant::now();
    for &(at_s, name) in kills {
        while start.elapsed() < Duration::from_secs_f64(at_s) {
            std::thread::sleep(Duration::from_millis(50));
        }
        let victims: Vec<u32> = children_of(launcher.pid() as u32)
            .into_iter()
            .filter(|(_, c)| c.starts_with(name))
            .map(|(p, _)| p)
            .collect();
        assert_eq!(victims.len(), 1, "one {name} process under the launcher, found {victims:?}");
        let _ = Command::new("kill").arg("-9").arg(victims[0].to_string()).status();
    }
    let status = launcher.wait_timeout(Duration::from_secs(90)).expect("launcher did not finish within 90 s");
    assert!(status.success(), "launcher failed: {status}");

    let name = Scenario::load(scenario).unwrap().name;
    let run_dir = dir.path().join("out").join(&name);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("summary.json")).unwrap()).unwrap();
    assert!(run_dir.join("map.png").exists(), "the run ends with a map picture");
    let export = read_map_export(&run_dir.join("map")).expect("map export");
    let scenario = Scenario::load(scenario).unwrap();
    let world = World::from_scenario(&scenario);
    let metrics = score(&scenario, &world, &BeamLog::new(), &TruthLog::default(), &export, RunCounts::default());
    Run { summary, metrics }
}

fn assert_obstacles_found(m: &Metrics) {
    for o in &m.objects {
        if o.must_be_marked {
            assert!(o.marked, "{} {} ({} cm) not marked: {:?}", o.kind, o.index, o.height_cm, m.objects);
        } else if o.height_cm < 4.0 {
            assert!(!o.marked, "{} {} ({} cm) must not be an obstacle: {:?}", o.kind, o.index, o.height_cm, m.objects);
        }
    }
    let false_rate = m.false_obstacle_rate_open_floor.expect("open floor was mapped");
    assert!(false_rate < 0.005, "false obstacles on open floor: {:.3} %", false_rate * 100.0);
}

fn mapper_processed(s: &serde_json::Value) -> u64 {
    s["mapper_stats"]["scans_processed"].as_u64().expect("mapper_stats.scans_processed")
}

#[test]
fn the_group_maps_the_obstacle_course_like_the_offline_run() {
    let run = run_group(&[]);
    assert_obstacles_found(&run.metrics);
    // 32 s at 25 Hz; a loaded CI machine may lose a few cycles.
    let processed = mapper_processed(&run.summary);
    assert!(processed >= 700, "only {processed} scans mapped: {}", run.summary);
    for p in ["scanner", "turntable", "pose", "mapper"] {
        assert_eq!(run.summary["restarts"][p], 0, "{p} restarted in an undisturbed run: {}", run.summary);
    }
    assert!(run.summary["verdicts_received"].as_u64().unwrap_or(0) > 100, "{}", run.summary);
}

#[test]
fn every_process_killed_mid_run_is_restarted_and_the_map_is_still_right() {
    // Scenario time 0 is at ~2 s; the robot passes the obstacles between
    // ~8 s (2 m) and ~26 s (6 m).
    let run = run_group(&[
        (7.0, "tilt3d-scanner"),
        (11.0, "tilt3d-turntabl"),
        (15.0, "tilt3d-pose"),
        (19.0, "tilt3d-mapper"),
    ]);
    for p in ["scanner", "turntable", "pose", "mapper"] {
        assert!(run.summary["restarts"][p].as_u64().unwrap_or(0) >= 1, "{p} was not restarted: {}", run.summary);
    }
    assert_obstacles_found(&run.metrics);
    // The restarted mapper replays the scanner's history and resumes from its
    // checkpoint; only the few cycles each restart takes may be missing.
    let processed = mapper_processed(&run.summary);
    assert!(processed >= 600, "only {processed} scans mapped after the restarts: {}", run.summary);
}

#[test]
fn an_overloaded_mapper_degrades_and_still_delivers_a_verdict_every_cycle() {
    // Every scan takes 25 ms more than it should: over the 20 ms budget,
    // still inside the 40 ms cycle. Ten seconds of the obstacle course.
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(obstacle_course()).unwrap().replace("duration_s = 32.0", "duration_s = 10.0");
    assert!(text.contains("duration_s = 10.0"), "the bundled scenario changed: fix this test's edit");
    let scenario = dir.path().join("overload.toml");
    std::fs::write(&scenario, text).unwrap();
    let run = run_group_with(&scenario, "[extra_args]\nmapper = [\"--inject-delay-ms\", \"25\"]", &[]);
    let stats = &run.summary["mapper_stats"];
    let processed = stats["scans_processed"].as_u64().unwrap();
    assert!(stats["overruns"].as_u64().unwrap() >= processed / 2, "overruns not counted: {stats}");
    assert!(stats["degraded_scans"].as_u64().unwrap() > 0, "never degraded: {stats}");
    // One verdict per scan processed, none skipped.
    let verdicts = run.summary["verdicts_received"].as_u64().unwrap();
    assert!(processed >= 250, "only {processed} scans in 13.5 s: the mapper fell behind: {stats}");
    assert!(verdicts + 5 >= processed, "{verdicts} verdicts for {processed} scans");
    assert_eq!(run.summary["mapper"]["overruns"].as_u64().map(|o| o > 0), Some(true), "heartbeat reports overruns");
}
