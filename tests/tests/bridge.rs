//! `tilt3d-bridge` against a client nobody here wrote: Eclipse Zenoh's own
//! Python binding (`eclipse-zenoh`, tests/zenoh/robot_client.py) listens
//! like an operator's laptop, the launched group's bridge connects to it, and
//! what the client decodes with the README's byte layouts must be the map the
//! robot itself exported. Then commands, good and bad, through the bridge.

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use tilt3d_mapper::read_map_export;
use tilt3d_tests::{ChildGuard, bin, read_log, short_course_launch_plan, workspace_root};

const ROBOT: &str = "sim-a";

/// A loopback port nobody listens on now (the client takes it a moment later).
fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

struct ClientRun {
    client: serde_json::Value,
    summary: serde_json::Value,
    run_dir: PathBuf,
}

/// Starts the Python client listening on a fresh port, runs the launcher on
/// the short course with the bridge connecting to it, then stops the client.
fn run_with_client(dir: &Path, client_args: &[&str], bridge_extra: &str) -> ClientRun {
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let (out, ready, log) = (dir.join("client.json"), dir.join("client.ready"), dir.join("client.log"));
    let mut client = ChildGuard::spawn_logged(
        "robot_client.py",
        Command::new("python3")
            .arg(workspace_root().join("tests/zenoh/robot_client.py"))
            .args(["--listen", &endpoint, "--robot", ROBOT, "--out"])
            .arg(&out)
            .arg("--ready")
            .arg(&ready)
            .args(client_args),
        &log,
    );
    let t0 = Instant::now();
    while !ready.exists() {
        assert!(client.child.try_wait().unwrap().is_none(), "the Zenoh client exited:\n{}", read_log(&log));
        assert!(t0.elapsed() < Duration::from_secs(30), "the Zenoh client did not start:\n{}", read_log(&log));
        std::thread::sleep(Duration::from_millis(50));
    }
    let plan = short_course_launch_plan(
        dir,
        10.0,
        &format!(
            "[viz]\nenabled = false\n[bridge]\nenabled = true\n[extra_args]\n\
             bridge = [\"--robot-id\", \"{ROBOT}\", \"--connect\", \"{endpoint}\"{bridge_extra}]\n"
        ),
    );
    let mut launcher = ChildGuard::spawn(
        "tilt3d-launch",
        Command::new(bin("tilt3d-launch")).arg(&plan).stdout(std::process::Stdio::null()).env("RUST_LOG", "warn"),
    );
    let status = launcher.wait_timeout(Duration::from_secs(90)).expect("launcher did not finish within 90 s");
    let run_dir = dir.join("out/obstacle-course");
    let bridge_log = read_log(&run_dir.join("logs/bridge.log"));
    assert!(status.success(), "launcher failed: {status}\nbridge log:\n{bridge_log}");
    // Samples still in flight on loopback arrive well within this.
    std::thread::sleep(Duration::from_millis(500));
    client.signal(15);
    let st = client.wait_timeout(Duration::from_secs(20)).expect("the client did not stop on SIGTERM");
    assert!(st.success(), "the Zenoh client failed: {st}\n{}", read_log(&log));
    let client: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("summary.json")).unwrap()).unwrap();
    ClientRun { client, summary, run_dir }
}

fn taken(client: &serde_json::Value, stream: &str) -> u64 {
    client["taken"][format!("tilt3d/{ROBOT}/{stream}")].as_u64().unwrap_or(0)
}

#[test]
fn an_outside_zenoh_client_reads_the_map_the_robot_exports() {
    let dir = tempfile::tempdir().unwrap();
    let run = run_with_client(dir.path(), &[], "");
    let c = &run.client;
    assert_eq!(c["refused"], serde_json::json!({}), "the client refused samples: {}", c["refusals"]);

    // Rates: the defaults of [bridge.rates] over a 10 s course (+ start
    // delay and extra time), as latest-value limits.
    let (tiles, verdicts, poses) = (taken(c, "map/tile"), taken(c, "map/flatness"), taken(c, "pose"));
    assert!((40..=80).contains(&tiles), "tiles at 5 Hz over ~13 s: {tiles}");
    assert!(verdicts >= 200, "verdicts at ≤ 25 Hz: {verdicts}");
    assert!(poses >= 80, "poses at 10 Hz: {poses}");
    let bridge = &run.summary["bridge"];
    let forwarded = bridge["forwarded_tile"].as_u64().expect("the bridge's heartbeat in the summary");
    assert!(tiles >= forwarded && tiles <= forwarded + 5, "client {tiles} tiles, bridge forwarded {forwarded}");
    assert!(bridge["dropped_rate_tile"].as_u64().unwrap() > tiles, "the 5 Hz limit held back most tiles: {bridge}");
    assert_eq!(bridge["dropped_link"].as_u64(), Some(0), "{bridge}");

    // The last tile the client decoded is the robot's map around it at the
    // end: every known cell as the mapper's own export has it.
    let tile = &c["last_tile"];
    let (m0, n0) = (tile["origin_m"].as_i64().unwrap(), tile["origin_n"].as_i64().unwrap());
    let export = read_map_export(&run.run_dir.join("map")).expect("the mapper's export");
    let cells = tile["cells"].as_array().unwrap();
    assert!(cells.len() > 2000, "the last tile knows {} cells", cells.len());
    let mut same = 0usize;
    for cell in cells {
        let v: Vec<i64> = cell.as_array().unwrap().iter().map(|x| x.as_i64().unwrap()).collect();
        let (m, n, steps, obstacle) = (m0 + v[0], n0 + v[1], v[2], v[3]);
        let (a, b) = ((m - export.meta.m0) as usize, (n - export.meta.n0) as usize);
        let exported_obstacle = export.obstacle[a * export.cols + b] as i64;
        // 2 cm steps of the exported height (Eq. 8), rounded.
        let elevation_ok = match export.elevation_at(m, n) {
            Some(z) => steps != i64::from(i16::MIN) && ((z / 0.02).round() as i64 - steps).abs() <= 1,
            None => steps == i64::from(i16::MIN),
        };
        same += usize::from(elevation_ok && exported_obstacle == obstacle);
    }
    let agree = same as f64 / cells.len() as f64;
    assert!(agree >= 0.99, "{:.2} % of the tile's cells agree with the export", agree * 100.0);

    // The verdicts: in order, from the same cycles as the tiles, and the
    // last one of the run (a latest-value limit never ends on a stale one).
    let v = c["verdicts"].as_array().unwrap();
    let seqs: Vec<u64> = v.iter().map(|x| x["seq"].as_u64().unwrap()).collect();
    assert!(seqs.windows(2).all(|w| w[0] < w[1]), "verdicts in order");
    assert_eq!(v.last().unwrap()["scan_seq"], tile["scan_seq"], "the last verdict and tile are of the same scan");
    assert!(v.iter().all(|x| x["state"].as_u64().unwrap() <= 2));

    // Heartbeats of every robot process came across, counters readable.
    for role in ["scanner", "turntable", "pose", "mapper", "bridge"] {
        assert!(c["heartbeats"][role]["counters"].is_object(), "no {role} heartbeat: {}", c["heartbeats"]);
    }
    assert!(c["last_pose"]["x_m"].as_f64().is_some());
}

#[test]
fn commands_through_zenoh_meet_the_controllers_limits_and_bad_queries_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    // Commands are off by default (bridge.commands); --commands turns them on.
    let run = run_with_client(dir.path(), &["--commands"], ", \"--commands\"");
    let c = &run.client["commands"];
    assert!(c.is_object(), "the client sent no commands: {}", run.client);
    assert_eq!(c["move_to"], serde_json::json!(["ok", 1, ""]), "{c}");
    assert_eq!(c["run_program"], serde_json::json!(["ok", 1, ""]), "{c}");
    // The controller's own refusals come back as replies.
    for (name, says) in [("out_of_limits", "pan"), ("unknown_kind", "kind")] {
        assert_eq!(c[name][0], "ok", "{name}: {c}");
        assert_eq!(c[name][1], 0, "{name} refused: {c}");
        let reason = c[name][2].as_str().unwrap();
        assert!(reason.to_lowercase().contains(says), "{name}: {reason:?}");
    }
    // The bridge's refusals are error replies naming what was wrong.
    for (name, says) in [
        ("wrong_size", "39 bytes"),
        ("wrong_version", "v1"),
        ("wrong_type", "GridTile"),
        ("no_encoding", "encoding"),
        ("garbage", "text/plain"),
    ] {
        assert_eq!(c[name][0], "err", "{name}: {c}");
        let text = c[name][1].as_str().unwrap();
        assert!(text.contains(says), "{name}: {text:?} should name {says:?}");
    }
    let flood = &c["flood"];
    let n = |k: &str| flood[k].as_u64().unwrap();
    assert_eq!(n("accepted"), 0, "no random command moved the table: {flood}");
    assert_eq!(n("err") + n("refused") + n("none"), 300, "{flood}");
    let bridge = &run.summary["bridge"];
    assert_eq!(bridge["commands_served"].as_u64(), Some(2), "{bridge}");
    assert_eq!(bridge["commands_refused"].as_u64(), Some(2 + n("refused")), "{bridge}");
    assert!(bridge["commands_bad"].as_u64().unwrap() >= 5 + n("err"), "{bridge}");
    // And the group went on mapping through it all.
    let scans = run.summary["mapper_stats"]["scans_processed"].as_u64().unwrap_or(0);
    assert!(scans > 200, "the mapper processed {scans} scans");
}
