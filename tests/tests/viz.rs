//! `tilt3d-viz` in the real group, checked from outside.
//!
//! The launcher runs the group on a shortened obstacle course with the viz
//! server on a port of this test's own (parallel tests run other groups).
//! While it runs, Foxglove's own WebSocket client (`@foxglove/ws-protocol`,
//! tests/viz/ws_client.mjs) subscribes to the elevation grid and must receive
//! grids. After the launcher stopped the group (SIGTERM to viz: the MCAP must
//! be finished cleanly), the recording is read back (1) with the `mcap` Rust
//! crate, every channel checked for plausible data, and (2) by
//! tests/viz/check_mcap.py with the Python `mcap`, `mcap-protobuf-support` and
//! `foxglove-schemas-protobuf` packages. The Node and Python checks skip with
//! a printed reason only when their tools are missing and `CI` is unset; in
//! CI they must run (.ci/run installs them).

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use tilt3d_shared_types::recording::{
    CONFIG_METADATA_NAME, CONFIG_METADATA_TOML_KEY, RAW_ENCODING, RAW_FLATNESS_TOPIC, RAW_MAP_TILE_TOPIC,
    RAW_POSE_TOPIC, RAW_SCAN_TOPIC, RAW_TURNTABLE_STATE_TOPIC,
};
use tilt3d_shared_types::{GridTile, PoseStamped, ScanPacket, TurntableState};
use tilt3d_tests::{ChildGuard, bin, short_course_launch_plan, workspace_root};
use tilt3d_viz::raw::{RawWire, decode};
use tilt3d_viz::topics;

/// Scenario seconds of the shortened obstacle course.
const DURATION_S: f64 = 12.0;

fn in_ci() -> bool {
    std::env::var_os("CI").is_some_and(|v| !v.is_empty() && v != "false" && v != "0")
}

/// `None` = run the check; `Some(reason)` = skip it (only outside CI).
fn tool_missing(what: &str, probe: &mut Command) -> Option<String> {
    let ok = probe.stdout(Stdio::null()).stderr(Stdio::null()).status().is_ok_and(|s| s.success());
    if ok {
        return None;
    }
    assert!(!in_ci(), "{what} is missing in CI: .ci/run must install it");
    Some(format!("{what} is missing (install: see .ci/run); skipping this check outside CI"))
}

fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind 127.0.0.1:0");
    l.local_addr().expect("local addr").port()
}

/// One message as read back by the Rust `mcap` crate.
struct Msg {
    schema: String,
    schema_encoding: String,
    encoding: String,
    data: Vec<u8>,
}

/// Messages by topic.
type ByTopic = BTreeMap<String, Vec<Msg>>;
/// Metadata records by name: key → value.
type MetadataRecords = BTreeMap<String, BTreeMap<String, String>>;

fn read_mcap(path: &Path) -> (ByTopic, MetadataRecords) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let summary = mcap::Summary::read(&bytes)
        .expect("readable summary")
        .expect("the recording has a summary: viz finished it cleanly on SIGTERM");
    let mut by_topic = ByTopic::new();
    for m in mcap::MessageStream::new(&bytes).expect("MCAP magic") {
        let m = m.expect("every message decodes (chunks, CRCs)");
        let (schema, schema_encoding) =
            m.channel.schema.as_ref().map(|s| (s.name.clone(), s.encoding.clone())).unwrap_or_default();
        by_topic.entry(m.channel.topic.clone()).or_default().push(Msg {
            schema,
            schema_encoding,
            encoding: m.channel.message_encoding.clone(),
            data: m.data.to_vec(),
        });
    }
    let mut meta = BTreeMap::new();
    for idx in &summary.metadata_indexes {
        let m = mcap::read::metadata(&bytes, idx).expect("metadata record");
        meta.insert(m.name.clone(), m.metadata.clone());
    }
    (by_topic, meta)
}

fn raw_of<T: RawWire>(by_topic: &ByTopic) -> Vec<T> {
    let msgs = by_topic.get(T::TOPIC).unwrap_or_else(|| panic!("no channel {}", T::TOPIC));
    for m in msgs.iter().take(1) {
        assert_eq!(m.schema, T::schema_name(), "{}: schema name = iceoryx2 type name", T::TOPIC);
        assert_eq!((m.schema_encoding.as_str(), m.encoding.as_str()), (RAW_ENCODING, RAW_ENCODING));
    }
    msgs.iter()
        .map(|m| decode::<T>(&m.data).unwrap_or_else(|| panic!("{}: {} bytes", T::TOPIC, m.data.len())))
        .collect()
}

/// Sequence numbers go up by one (a producer restart would start over: none here).
fn assert_seq_increasing(topic: &str, seqs: &[u64]) -> u64 {
    let mut gaps = 0;
    for w in seqs.windows(2) {
        assert!(w[1] > w[0], "{topic}: seq {} after {}", w[1], w[0]);
        gaps += w[1] - w[0] - 1;
    }
    gaps
}

fn check_with_rust(path: &Path, plan_robot_toml: &str) -> BTreeMap<String, usize> {
    let (by_topic, meta) = read_mcap(path);
    let counts: BTreeMap<String, usize> = by_topic.iter().map(|(t, m)| (t.clone(), m.len())).collect();
    for t in [
        topics::SCAN,
        topics::POINTS,
        topics::ELEVATION,
        topics::OBSTACLE,
        topics::TF,
        topics::FLATNESS,
        RAW_SCAN_TOPIC,
        RAW_TURNTABLE_STATE_TOPIC,
        RAW_POSE_TOPIC,
        RAW_MAP_TILE_TOPIC,
        RAW_FLATNESS_TOPIC,
    ] {
        assert!(counts.get(t).copied().unwrap_or(0) > 0, "no messages on {t}: {counts:?}");
    }

    // Every scan of the run, in order: ≈ 25 Hz over the scenario (plus the
    // start delay and extra time, in which the scanner already/still runs).
    let scans: Vec<ScanPacket> = raw_of(&by_topic);
    let seqs: Vec<u64> = scans.iter().map(|s| s.seq).collect();
    let gaps = assert_seq_increasing(RAW_SCAN_TOPIC, &seqs);
    assert!(gaps <= 2, "viz lost {gaps} scans");
    let expected = 25.0 * DURATION_S;
    assert!(
        (scans.len() as f64) >= 0.9 * expected && (scans.len() as f64) <= 25.0 * (DURATION_S + 5.0),
        "{} scans for a {DURATION_S} s scenario",
        scans.len()
    );
    for s in &scans {
        assert!(matches!(s.value_count, 101 | 181 | 361 | 401), "scan {} has {} beams", s.seq, s.value_count);
        assert!(s.first_beam_stamp_ns <= s.last_beam_stamp_ns && s.last_beam_stamp_ns <= s.host_receive_stamp_ns);
    }
    assert_eq!(counts[topics::SCAN], scans.len(), "one LaserScan per raw scan");

    let table: Vec<TurntableState> = raw_of(&by_topic);
    assert_seq_increasing(RAW_TURNTABLE_STATE_TOPIC, &table.iter().map(|s| s.seq).collect::<Vec<_>>());
    // ≥ 200 Hz table states, ≥ 100 Hz poses (shared-types docs).
    assert!(table.len() as f64 >= 150.0 * DURATION_S, "{} turntable states", table.len());
    let poses: Vec<PoseStamped> = raw_of(&by_topic);
    assert_seq_increasing(RAW_POSE_TOPIC, &poses.iter().map(|p| p.seq).collect::<Vec<_>>());
    assert!(poses.len() as f64 >= 75.0 * DURATION_S, "{} poses", poses.len());
    // The robot drives the course: it got somewhere.
    let travelled = poses.last().map(|p| p.x_m).unwrap_or(0.0) - poses[0].x_m;
    assert!(travelled.abs() > 0.5, "the robot moved {travelled} m");

    let tiles: Vec<GridTile> = raw_of(&by_topic);
    assert_seq_increasing(RAW_MAP_TILE_TOPIC, &tiles.iter().map(|t| t.seq).collect::<Vec<_>>());
    let last = tiles.last().unwrap();
    let known = last.elevation_steps.iter().filter(|&&e| e != tilt3d_shared_types::ELEVATION_UNKNOWN).count();
    assert!(known > 500, "the last tile knows only {known} cells");
    assert_eq!(counts[topics::ELEVATION], tiles.len(), "one elevation grid per tile");
    assert_eq!(counts[topics::OBSTACLE], tiles.len(), "one obstacle grid per tile");
    assert_eq!(counts[topics::FLATNESS], counts[RAW_FLATNESS_TOPIC], "one JSON verdict per raw verdict");
    for m in &by_topic[topics::ELEVATION] {
        assert_eq!(m.schema, "foxglove.Grid");
        // foxglove.Grid field 4 (column_count, fixed32): tag 0x25, then 100 little-endian.
        assert!(m.data.windows(5).any(|w| w == [0x25, 100, 0, 0, 0]), "grid without 100 columns");
        assert!(m.data.len() > 40_000, "grid of {} bytes: 100 × 100 float32 cells expected", m.data.len());
    }
    for (t, schema) in [
        (topics::SCAN, "foxglove.LaserScan"),
        (topics::POINTS, "foxglove.PointCloud"),
        (topics::TF, "foxglove.FrameTransforms"),
    ] {
        assert_eq!(by_topic[t][0].schema, schema);
        assert_eq!(by_topic[t][0].encoding, "protobuf");
    }
    let v: serde_json::Value = serde_json::from_slice(&by_topic[topics::FLATNESS][0].data).expect("JSON verdict");
    assert!(["free", "obstacle", "unknown"].contains(&v["state"].as_str().unwrap_or("")), "{v}");

    let robot = &meta[CONFIG_METADATA_NAME][CONFIG_METADATA_TOML_KEY];
    assert_eq!(robot, plan_robot_toml, "the recording holds the robot TOML the processes ran with");
    counts
}

#[test]
fn the_group_is_viewed_live_and_recorded_and_outside_readers_agree() {
    let root = workspace_root();
    let node_check = tool_missing(
        "node with tests/viz/node_modules (npm ci --prefix tests/viz)",
        Command::new("node")
            .arg("-e")
            .arg("require('@foxglove/ws-protocol'); require('ws')")
            .current_dir(root.join("tests/viz")),
    );
    let py_check = tool_missing(
        "python3 with mcap, mcap-protobuf-support, foxglove-schemas-protobuf",
        Command::new("python3").arg("-c").arg("import mcap, mcap_protobuf, foxglove_schemas_protobuf"),
    );

    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let plan = short_course_launch_plan(dir.path(), DURATION_S, &format!("[viz]\nbind = \"127.0.0.1:{port}\""));
    let mut launcher = ChildGuard::spawn(
        "tilt3d-launch",
        Command::new(bin("tilt3d-launch")).arg(&plan).stdout(Stdio::null()).env("RUST_LOG", "warn"),
    );

    // (3) Live: once the group runs (start delay 2 s), Foxglove's client must
    // get elevation grids from the server.
    let ws = match &node_check {
        Some(reason) => {
            println!("SKIPPED live WebSocket check: {reason}");
            None
        }
        None => {
            // The client retries until viz listens, then needs 10 grids
            // within 30 s of the launch (the group maps for ~14 s).
            let out = Command::new("node")
                .arg(root.join("tests/viz/ws_client.mjs"))
                .arg(format!("ws://127.0.0.1:{port}"))
                .arg(topics::ELEVATION)
                .arg("10")
                .arg("30")
                .current_dir(root.join("tests/viz"))
                .output()
                .expect("run node");
            Some(out)
        }
    };

    let status = launcher.wait_timeout(Duration::from_secs(90)).expect("launcher did not finish within 90 s");
    assert!(status.success(), "launcher failed: {status}");
    if let Some(out) = ws {
        let stdout = String::from_utf8_lossy(&out.stdout);
        println!("ws client: {stdout}");
        assert!(
            out.status.success(),
            "the Foxglove client got no elevation grids: {stdout} {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let seen: serde_json::Value = serde_json::from_str(stdout.trim()).expect("client JSON line");
        assert_eq!(seen["schemaName"], "foxglove.Grid", "{seen}");
        assert!(seen["valid"].as_u64().unwrap_or(0) >= 10, "{seen}");
        for t in [topics::SCAN, topics::POINTS, topics::TF, RAW_SCAN_TOPIC] {
            assert!(
                seen["advertised"].as_array().is_some_and(|a| a.iter().any(|x| x == t)),
                "{t} not advertised: {seen}"
            );
        }
    }

    let run_dir = dir.path().join("out").join("obstacle-course");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("summary.json")).unwrap()).unwrap();
    let mcap_path = run_dir.join("run.mcap");
    assert_eq!(summary["recording"].as_str(), Some(mcap_path.to_str().unwrap()), "{summary}");
    let robot_toml = std::fs::read_to_string(run_dir.join("robot.toml")).unwrap();

    // (1) The Rust mcap crate.
    let counts = check_with_rust(&mcap_path, &robot_toml);
    let bytes = std::fs::metadata(&mcap_path).unwrap().len();
    println!("recording {} ({bytes} bytes): {counts:?}", mcap_path.display());

    // (2) Python: the mcap package with the protobuf decoders.
    match &py_check {
        Some(reason) => println!("SKIPPED Python MCAP check: {reason}"),
        None => {
            let out = Command::new("python3")
                .arg(root.join("tests/viz/check_mcap.py"))
                .arg(&mcap_path)
                .arg("--duration-s")
                .arg(format!("{DURATION_S}"))
                .output()
                .expect("run python3");
            let stdout = String::from_utf8_lossy(&out.stdout);
            println!("check_mcap.py: {stdout}");
            assert!(out.status.success(), "check_mcap.py failed: {stdout}\n{}", String::from_utf8_lossy(&out.stderr));
        }
    }
}
