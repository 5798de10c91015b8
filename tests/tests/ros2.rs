//! The bridge's ROS 2 node against ROS 2 tools nobody here wrote
//! (tests/zenoh/ros2_client.py): `pamoja-ros2` builds the rmw_zenoh keys,
//! `eclipse-zenoh` subscribes to them, `rosbags` computes the RIHS01 hashes
//! and deserialises every payload with its ROS 2 Jazzy type store, and
//! `zenoh-ros2-sdk` lists the graph from the liveliness tokens and
//! subscribes to `~/costmap` as a node would. The costmap they read must be
//! the robot's own map export, cell for cell, in the same frame and
//! resolution.

use std::net::TcpListener;
use std::process::Command;
use std::time::Duration;

use tilt3d_mapper::grid::height_steps;
use tilt3d_mapper::read_map_export;
use tilt3d_ros2::cost::{LETHAL, Traversability, UNKNOWN};
use tilt3d_ros2::graph;
use tilt3d_shared_types::TILE_CELLS;
use tilt3d_tests::{ChildGuard, bin, read_log, short_course_launch_plan, tile_from_export, workspace_root};

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn topic<'a>(c: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    &c["topics"][name]
}

#[test]
fn ros2_tools_find_the_node_and_read_the_map_the_robot_exports() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let (out, log) = (dir.path().join("ros2_client.json"), dir.path().join("ros2_client.log"));
    // The client retries until the bridge listens, so it can start first.
    let mut client = ChildGuard::spawn_logged(
        "ros2_client.py",
        Command::new("python3")
            .arg(workspace_root().join("tests/zenoh/ros2_client.py"))
            .args(["--connect", &endpoint, "--out"])
            .arg(&out)
            .env("ZENOH_ROS2_SDK_CACHE", dir.path().join("sdk-cache")),
        &log,
    );
    let plan = short_course_launch_plan(
        dir.path(),
        10.0,
        &format!(
            "[viz]\nenabled = true\nrecord = true\nserver = false\n[bridge]\nenabled = true\n[extra_args]\n\
             bridge = [\"--robot-id\", \"sim-a\", \"--listen\", \"{endpoint}\", \"--ros2\"]\n"
        ),
    );
    let mut launcher = ChildGuard::spawn(
        "tilt3d-launch",
        Command::new(bin("tilt3d-launch")).arg(&plan).stdout(std::process::Stdio::null()).env("RUST_LOG", "warn"),
    );
    let status = launcher.wait_timeout(Duration::from_secs(90)).expect("launcher did not finish within 90 s");
    let run_dir = dir.path().join("out/obstacle-course");
    assert!(status.success(), "launcher failed: {status}\nbridge log:\n{}", read_log(&run_dir.join("logs/bridge.log")));
    std::thread::sleep(Duration::from_millis(300));
    client.signal(15);
    let st = client.wait_timeout(Duration::from_secs(30)).expect("the client did not stop on SIGTERM");
    assert!(st.success(), "the ROS 2 client failed: {st}\n{}", read_log(&log));
    let c: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();

    // Every topic arrived on the key pamoja built, every payload deserialised
    // by rosbags, every sample with rmw_zenoh's attachment.
    let mut gids = Vec::new();
    for (name, at_least) in [("costmap", 30), ("elevation", 5), ("front_strip", 200), ("tf", 200), ("scan", 30)] {
        let t = topic(&c, name);
        let n = t["count"].as_u64().unwrap();
        assert!(n >= at_least, "{name}: {n} messages (≥ {at_least})");
        assert_eq!(t["error_count"], 0, "{name}: {}", t["errors"]);
        assert_eq!(t["seq_increasing"], true, "{name}: attachment sequence numbers increase");
        let g = t["gids"].as_array().unwrap();
        assert_eq!(g.len(), 1, "{name}: one publisher gid");
        gids.push(g[0].as_str().unwrap().to_string());
    }
    gids.sort();
    gids.dedup();
    assert_eq!(gids.len(), 5, "each publisher its own gid");

    // The type hashes: ours = rosbags' Jazzy store = zenoh-ros2-sdk from .msg files.
    for ty in [graph::OCCUPANCY_GRID, graph::LASER_SCAN, graph::TF_MESSAGE, graph::FRONT_STRIP] {
        assert_eq!(c["hashes_rosbags"][ty.name], ty.hash, "{} (rosbags)", ty.name);
        assert_eq!(c["hashes_sdk"][ty.name], ty.hash, "{} (zenoh-ros2-sdk)", ty.name);
    }

    // The graph as `ros2 topic list` / `ros2 topic info -v` would print it.
    let d = &c["discovery"];
    let topics: Vec<(String, String)> = d["topics"]
        .as_array()
        .expect("discovery ran")
        .iter()
        .map(|t| (t[0].as_str().unwrap().to_string(), t[1][0].as_str().unwrap().to_string()))
        .collect();
    for (t, ty) in [
        ("/tilt3d/costmap", "nav_msgs/msg/OccupancyGrid"),
        ("/tilt3d/elevation", "nav_msgs/msg/OccupancyGrid"),
        ("/tilt3d/front_strip", "tilt3d_msgs/msg/FrontStrip"),
        ("/tilt3d/scan", "sensor_msgs/msg/LaserScan"),
        ("/tf", "tf2_msgs/msg/TFMessage"),
    ] {
        assert!(topics.contains(&(t.to_string(), ty.to_string())), "{t} [{ty}] not listed: {topics:?}");
    }
    let publishers = d["costmap_publishers"].as_array().unwrap();
    assert_eq!(publishers.len(), 1, "{publishers:?}");
    assert_eq!(publishers[0]["node"], "tilt3d");
    assert_eq!(publishers[0]["hash"], graph::OCCUPANCY_GRID.hash);
    assert!(d["nodes"].as_array().unwrap().contains(&serde_json::json!(["%", "tilt3d"])), "{}", d["nodes"]);
    // zenoh-ros2-sdk's own subscriber, from the hash it computed itself.
    assert!(c["sdk_costmaps"].as_u64().unwrap() >= 20, "zenoh-ros2-sdk got {} costmaps", c["sdk_costmaps"]);
    assert_eq!(c["sdk_costmap_shapes"], serde_json::json!([[100, 100]]));

    // TF: the chain of Eq. 1–6 with the mount the processes ran with.
    let robot = tilt3d_config::RobotConfig::load(&run_dir.join("robot.toml")).expect("the run's robot.toml");
    let frames: Vec<(String, String)> = c["tf_frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p[0].as_str().unwrap().into(), p[1].as_str().unwrap().into()))
        .collect();
    let want: Vec<(String, String)> =
        [("base_link", "turntable"), ("map", "odom"), ("odom", "base_link"), ("turntable", "laser")]
            .iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect();
    assert_eq!(frames, want);
    let tf = c["last_tf"].as_array().unwrap();
    let by_child =
        |child: &str| tf.iter().find(|t| t["child"] == child).unwrap_or_else(|| panic!("no {child} in {tf:?}"));
    let f = |v: &serde_json::Value, i: usize| v[i].as_f64().unwrap();
    assert!((f(&by_child("turntable")["t"], 2) - robot.mount.d0_m).abs() < 1e-9, "d₀");
    let laser = &by_child("laser")["t"];
    assert!((f(laser, 0) - robot.mount.d2_m).abs() < 1e-9 && (f(laser, 2) - robot.mount.d1_m).abs() < 1e-9, "d₂, d₁");
    // The course's table holds the pitch at −45°: Rot(y, +45°) (Eq. 2's −γ_p).
    let q = &by_child("turntable")["q"];
    assert!((f(q, 1) - (22.5f64).to_radians().sin()).abs() < 0.01, "pitch quaternion {q}");

    let scan = &c["last_scan"];
    assert_eq!(scan["frame"], "laser");
    assert_eq!(scan["n"], 361);
    assert!((scan["angle_min"].as_f64().unwrap() + std::f64::consts::FRAC_PI_2).abs() < 1e-6);
    assert!((scan["increment"].as_f64().unwrap() - 0.5f64.to_radians()).abs() < 1e-6);
    assert!(scan["finite"].as_u64().unwrap() > 300, "{scan}");

    // The last costmap (the bridge flushes the run's last tile) against the
    // mapper's export: the same cells, frame and resolution.
    let cm = &c["last_costmap"];
    assert_eq!(cm["frame"], "map");
    assert_eq!((cm["width"].as_u64(), cm["height"].as_u64()), (Some(100), Some(100)));
    let cell = robot.grid.cell_m;
    assert!((cm["resolution"].as_f64().unwrap() - cell).abs() < 1e-6);
    let origin = cm["origin"].as_array().unwrap();
    let m0 = (origin[0].as_f64().unwrap() / cell).round() as i64;
    let n0 = (origin[1].as_f64().unwrap() / cell).round() as i64;
    let export = read_map_export(&run_dir.join("map")).expect("the mapper's export");
    let data: Vec<i64> = cm["data"].as_array().unwrap().iter().map(|v| v.as_i64().unwrap()).collect();
    assert_eq!(data.len(), TILE_CELLS * TILE_CELLS);
    // The export's window as a tile, costed by the same rules: what the
    // costmap must say of each cell if the transport, the layout (row y,
    // column x) and the frame are right.
    let tile = tile_from_export(&export, m0, n0, robot.grid.height_step_m);
    let mut expected = vec![0i8; TILE_CELLS * TILE_CELLS];
    Traversability::new(&robot.bridge.ros2.traversability, cell, robot.grid.height_step_m)
        .costmap(&tile, &mut expected);
    let (mut same, mut class_same, mut lethal, mut unknown, mut graded) = (0, 0, 0, 0, 0);
    let class = |v: i64| {
        if v == i64::from(LETHAL) {
            2
        } else if v == i64::from(UNKNOWN) {
            0
        } else {
            1
        }
    };
    for b in 0..TILE_CELLS {
        for a in 0..TILE_CELLS {
            let got = data[b * TILE_CELLS + a];
            let want = i64::from(expected[a * TILE_CELLS + b]);
            same += usize::from(got == want);
            class_same += usize::from(class(got) == class(want));
            match got {
                100 => lethal += 1,
                -1 => unknown += 1,
                1..=99 => graded += 1,
                _ => {}
            }
        }
    }
    let n = (TILE_CELLS * TILE_CELLS) as f64;
    assert!(class_same as f64 / n >= 0.99, "{:.2} % of cells of the export's class", class_same as f64 / n * 100.0);
    // The tile and the export agree on ≥ 99 % of cells (bridge.rs); where
    // they do, so must the costs.
    assert!(same as f64 / n >= 0.99, "{:.2} % of cells of the export's cost", same as f64 / n * 100.0);
    assert!(
        lethal > 50 && unknown > 50 && graded + (data.iter().filter(|v| **v == 0).count()) > 2000,
        "{lethal} {unknown} {graded}"
    );

    // The elevation layer: 50 + height in 2 cm steps.
    let el: Vec<i64> = c["last_elevation"]["data"].as_array().unwrap().iter().map(|v| v.as_i64().unwrap()).collect();
    let (mut ok, mut known) = (0, 0);
    let eo = c["last_elevation"]["origin"].as_array().unwrap();
    let (em0, en0) = ((eo[0].as_f64().unwrap() / cell).round() as i64, (eo[1].as_f64().unwrap() / cell).round() as i64);
    for b in 0..TILE_CELLS {
        for a in 0..TILE_CELLS {
            let v = el[b * TILE_CELLS + a];
            if let Some(z) = export.elevation_at(em0 + a as i64, en0 + b as i64) {
                known += 1;
                let want = (50 + i64::from(height_steps(f64::from(z), robot.grid.height_step_m))).clamp(0, 100);
                ok += usize::from((v - want).abs() <= 1);
            }
        }
    }
    // The elevation layer goes out at 1 Hz: its last message may be up to a
    // second older than the export.
    assert!(known > 2000 && ok as f64 / known as f64 >= 0.9, "{ok} of {known} elevation cells as exported");

    // Hostile ROS-side input changed nothing the robot does: the costmap kept
    // its rate through the flood of queries and malformed tokens.
    let h = &c["hostile"];
    assert_eq!(h["queries"], 2000, "{h}");
    assert!(h["costmaps_during_and_after"].as_u64().unwrap() >= 4, "{h}");
    // A subscriber with a QoS DDS would call incompatible still gets the costmap.
    assert!(h["odd_qos_costmaps"].as_u64().unwrap() >= 3, "{h}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("summary.json")).unwrap()).unwrap();
    let bridge = &summary["bridge"];
    assert_eq!(bridge["ros2_refused"], 0, "{bridge}");
    assert_eq!(bridge["dropped_link"], 0, "{bridge}");
    // Nothing lost on loopback: from the first sample the client saw, every
    // sequence number arrived; and the bridge counted what it sent.
    let published = bridge["ros2_published"].as_u64().unwrap();
    let mut last_seqs = 0;
    for t in ["costmap", "elevation", "front_strip", "tf", "scan"] {
        let t = topic(&c, t);
        let (first, last) = (t["first_seq"].as_u64().unwrap(), t["last_seq"].as_u64().unwrap());
        assert_eq!(t["count"].as_u64().unwrap(), last - first + 1, "gaps in {t}");
        last_seqs += last;
    }
    // The heartbeat's count is from its last 500 ms tick; the last sequence
    // numbers include the half second after it and the final flush.
    assert!(last_seqs >= published && last_seqs <= published + 60, "client {last_seqs}, bridge {published}");
    // The run's recording as a rosbag2 bag: rosbags reads every message of
    // every topic, one message per recorded sample, and the bag's last
    // costmap is the one the live subscriber got last.
    let recording = run_dir.join("run.mcap");
    let rec = tilt3d_replay::mcap::read_recording(&recording).expect("the run's recording");
    let bag = dir.path().join("bag");
    let st =
        Command::new(bin("tilt3d-replay")).arg(&recording).arg("--rosbag2").arg(&bag).arg("--quiet").status().unwrap();
    assert!(st.success(), "tilt3d-replay --rosbag2 failed");
    let report = dir.path().join("bag.json");
    let st = Command::new("python3")
        .arg(workspace_root().join("tests/zenoh/rosbag_check.py"))
        .arg(&bag)
        .arg(&report)
        .status()
        .unwrap();
    assert!(st.success(), "rosbags could not read the bag");
    let b: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(b["error_count"], 0, "{}", b["errors"]);
    assert_eq!(b["stamps_near_log_times"], true);
    for (t, n) in [
        ("/tilt3d/costmap", rec.tiles.len()),
        ("/tilt3d/elevation", rec.tiles.len()),
        ("/tilt3d/front_strip", rec.verdicts.len()),
        ("/tilt3d/scan", rec.scans.len()),
        ("/tf", rec.poses.len()),
    ] {
        assert!(n > 0, "{t}: nothing recorded");
        assert_eq!(b["counts"][t].as_u64(), Some(n as u64), "{t}: {}", b["counts"]);
    }
    for conn in b["connections"].as_array().unwrap() {
        let ty = [graph::OCCUPANCY_GRID, graph::LASER_SCAN, graph::TF_MESSAGE, graph::FRONT_STRIP]
            .into_iter()
            .find(|t| t.name == conn["type"])
            .unwrap_or_else(|| panic!("unexpected type {conn}"));
        assert_eq!(conn["digest"], ty.hash, "{conn}");
    }
    assert_eq!(b["last_costmap"]["data"], cm["data"], "the bag's last costmap is the live one");
    let lat = &c["costmap_latency_ms"];
    assert!(lat["p99"].as_f64().unwrap() < 250.0, "costmap latency {lat}");
    eprintln!("costmap latency tile → Python: {lat}; bytes {:?}", c["topics"]);
}
