//! Record the real group, replay the recording: the launcher runs the group
//! on a shortened obstacle course with `tilt3d-viz` recording (no live
//! server), then `tilt3d-replay run.mcap` re-runs the mapping core on the
//! recorded raw scans, poses and turntable states and compares its map with
//! the tiles the live mapper published. With the recorded parameters the
//! replay must reproduce every tile cell and every verdict exactly, unless
//! the live mapper itself counted a state sample that arrived after the scan
//! that needed it (mapper_stats.json `late_state_samples_needed`: the one
//! departure from the feeding rule a recording cannot show); then the
//! measured difference is printed and only its reporting is checked.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use tilt3d_tests::{ChildGuard, bin, short_course_launch_plan};

/// Scenario seconds of the shortened obstacle course.
const DURATION_S: f64 = 10.0;

fn write_plan(dir: &Path, extra: &str) -> std::path::PathBuf {
    short_course_launch_plan(dir, DURATION_S, &format!("[viz]\nserver = false\n{extra}"))
}

fn replay(mcap: &Path, out: &Path, extra: &[&str]) -> (serde_json::Value, f64) {
    let t0 = Instant::now();
    let o = Command::new(bin("tilt3d-replay"))
        .arg(mcap)
        .arg("--out")
        .arg(out)
        .arg("--quiet")
        .args(extra)
        .env("RUST_LOG", "warn")
        .output()
        .expect("run tilt3d-replay");
    let took = t0.elapsed().as_secs_f64();
    assert!(o.status.success(), "tilt3d-replay failed: {}", String::from_utf8_lossy(&o.stderr));
    let j = serde_json::from_str(&std::fs::read_to_string(out.join("replay.json")).unwrap()).unwrap();
    (j, took)
}

/// Runs the group with `extra` launch-file TOML, replays its recording and
/// checks the comparison; returns replay.json.
fn record_and_replay(extra: &str) -> serde_json::Value {
    let dir = tempfile::tempdir().unwrap();
    let plan = write_plan(dir.path(), extra);
    let mut launcher = ChildGuard::spawn(
        "tilt3d-launch",
        Command::new(bin("tilt3d-launch")).arg(&plan).stdout(Stdio::null()).env("RUST_LOG", "warn"),
    );
    let status = launcher.wait_timeout(Duration::from_secs(90)).expect("launcher did not finish within 90 s");
    assert!(status.success(), "launcher failed: {status}");
    let run_dir = dir.path().join("out").join("obstacle-course");
    let mcap = run_dir.join("run.mcap");
    assert!(mcap.is_file(), "no recording at {}", mcap.display());

    let out = dir.path().join("replay");
    let (j, took_s) = replay(&mcap, &out, &[]);
    let c = &j["comparison"];
    let fed = j["scans_fed"].as_u64().unwrap();
    println!(
        "replay: {fed} scans in {took_s:.2} s (process, incl. reading and writing), {}",
        serde_json::to_string(&j["comparison"]).unwrap()
    );
    println!("not exact because: {}", j["not_exact_because"]);
    let stats: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("map/mapper_stats.json")).unwrap()).unwrap();
    println!("live mapper stats: {stats}");
    // ~25 scans/s over the scenario: the recording has the run.
    assert!(fed as f64 >= 20.0 * DURATION_S, "{fed} scans fed");
    assert!(c["tiles_compared"].as_u64().unwrap() as f64 >= 0.95 * fed as f64, "{c}");
    assert_eq!(j["recorded_parameters"], true);
    assert_eq!(j["not_exact_because"], serde_json::json!([]), "the recording is complete");
    let late_needed = stats["late_state_samples_needed"].as_u64().expect("mapper_stats.json has the gate counters");
    if late_needed == 0 {
        assert_eq!(c["differing_cells"], 0, "{c}");
        assert_eq!(c["tile_origin_differences"], 0, "{c}");
        assert_eq!(c["verdicts_differing"], 0, "{c}");
        assert_eq!(j["matches_recording"], true, "{j}");
    } else {
        println!(
            "NOT CHECKED FOR EXACTNESS: the live mapper mapped {late_needed} time(s) without a state sample that \
             arrived late; measured: {c}"
        );
        assert_eq!(
            j["matches_recording"].as_bool(),
            Some(c["differing_cells"] == 0 && c["verdicts_differing"] == 0 && c["tile_origin_differences"] == 0)
        );
    }
    // The final exports (after the last scan's flush): the live mapper's
    // and the replay's, cell by cell.
    let live = tilt3d_mapper::read_map_export(&run_dir.join("map")).unwrap();
    let replayed = tilt3d_mapper::read_map_export(&out).unwrap();
    let known = replayed.obstacle.iter().filter(|&&o| o >= 0).count();
    assert!(known > 5000, "the replay mapped only {known} cells");
    let same_cells = (live.meta.m0, live.meta.n0, live.rows, live.cols)
        == (replayed.meta.m0, replayed.meta.n0, replayed.rows, replayed.cols)
        && live.obstacle == replayed.obstacle
        && live.elevation_m.iter().zip(&replayed.elevation_m).all(|(a, b)| a.to_bits() == b.to_bits());
    println!("final export identical to the live one: {same_cells}");
    if late_needed == 0 {
        assert!(same_cells, "the replay's final map export differs from the live mapper's");
    }
    j
}

#[test]
fn a_recorded_run_replays_to_the_recorded_map_exactly() {
    let j = record_and_replay("");
    // A busy machine may overrun now and then: those scans are re-run degraded.
    println!("unloaded run: {} scans degraded live", j["degraded_scans"]);
}

#[test]
fn an_overloaded_run_replays_exactly_with_its_degraded_and_shed_scans() {
    // 45 ms per scan: over the 20 ms budget and over the 40 ms cycle, so
    // the mapper degrades and sheds scans; the recording shows both (no
    // tile for a shed scan, `degraded` in each verdict) and the replay
    // re-applies them.
    let j = record_and_replay("[extra_args]\nmapper = [\"--inject-delay-ms\", \"45\"]");
    assert!(j["degraded_scans"].as_u64().unwrap() > 0, "never degraded: {j}");
    println!("overloaded run: {} scans shed live and not fed", j["scans_not_mapped_live"]);
}
