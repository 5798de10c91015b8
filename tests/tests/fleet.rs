//! Two simulated robots and the fleet server over Zenoh on loopback TCP:
//! two launched groups (each its own iceoryx2 root and prefix, each with its
//! bridge) connect to `tilt3d-fleet` in router mode. One robot's map frame
//! is the site's, the other's is turned a quarter and moved 30 m; the
//! merged map must hold both robots' obstacles where their site transforms
//! put them. One bridge is SIGKILLed mid-run: the fleet marks that robot
//! silent, then back when the launcher has restarted it. Meanwhile a hostile
//! client floods the tile keys with bad samples; each is counted by reason.

use std::net::{TcpListener, TcpStream};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use tilt3d_mapper::{MapExport, read_map_export};
use tilt3d_sim::Scenario;
use tilt3d_tests::{ChildGuard, bin, children_of, read_log, short_course_launch_plan, workspace_root};

/// Robot B's map frame in the site: x_m, y_m, heading_deg.
const SITE_B: [f64; 3] = [30.0, 6.0, 90.0];
const COURSE_S: f64 = 20.0;

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn launch(dir: &Path, robot: &str, endpoint: &str) -> ChildGuard {
    std::fs::create_dir_all(dir).unwrap();
    let plan = short_course_launch_plan(
        dir,
        COURSE_S,
        &format!(
            "[viz]\nenabled = false\n[bridge]\nenabled = true\n[extra_args]\n\
             bridge = [\"--robot-id\", \"{robot}\", \"--connect\", \"{endpoint}\"]\n\
             [restart]\nmin_backoff_ms = 2500\nmax_backoff_ms = 5000\n"
        ),
    );
    ChildGuard::spawn(
        robot,
        Command::new(bin("tilt3d-launch")).arg(&plan).stdout(std::process::Stdio::null()).env("RUST_LOG", "warn"),
    )
}

fn python(args: &[&str], log: &Path) -> std::process::ExitStatus {
    let f = std::fs::File::create(log).unwrap();
    Command::new("python3")
        .arg(workspace_root().join("tests/zenoh/fleet_client.py"))
        .args(args)
        .stderr(f)
        .status()
        .unwrap()
}

/// The site transform as the fleet applies it (`SiteTransform::to_site`).
fn to_site(site: [f64; 3], x: f64, y: f64) -> (f64, f64) {
    let (s, c) = site[2].to_radians().sin_cos();
    (site[0] + c * x - s * y, site[1] + s * x + c * y)
}

/// Cells with obstacle memory ≥ 1 within `r` metres (a square) of (x, y).
fn obstacles_near(map: &MapExport, x: f64, y: f64, r: f64) -> usize {
    let c = map.meta.cell_m;
    let mut n = 0;
    for m in ((x - r) / c).floor() as i64..=((x + r) / c).floor() as i64 {
        for k in ((y - r) / c).floor() as i64..=((y + r) / c).floor() as i64 {
            let (a, b) = (m - map.meta.m0, k - map.meta.n0);
            if a >= 0 && b >= 0 && (a as usize) < map.rows && (b as usize) < map.cols {
                n += usize::from(map.obstacle[a as usize * map.cols + b as usize] >= 1);
            }
        }
    }
    n
}

#[test]
fn two_robots_merge_into_one_site_map_and_a_killed_bridge_is_seen_silent_then_back() {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let view_port = free_port();
    let out = dir.path().join("fleet-out");
    let config = dir.path().join("fleet.toml");
    std::fs::write(
        &config,
        format!(
            "out_dir = {:?}\nexport_period_s = 5.0\nsilent_after_s = 1.0\nview_bind = \"127.0.0.1:{view_port}\"\n\
             [zenoh]\nmode = \"router\"\n\
             listen = [\"{endpoint}\"]\n[[robot]]\nid = \"sim-a\"\nsite = [0.0, 0.0, 0.0]\n\
             [[robot]]\nid = \"sim-b\"\nsite = {SITE_B:?}\n",
            out.display().to_string()
        ),
    )
    .unwrap();
    let fleet_log = dir.path().join("fleet.log");
    let mut fleet = ChildGuard::spawn_logged(
        "tilt3d-fleet",
        Command::new(bin("tilt3d-fleet")).arg(&config).arg("--same-host"),
        &fleet_log,
    );
    let t0 = Instant::now();
    while TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(fleet.child.try_wait().unwrap().is_none(), "tilt3d-fleet exited:\n{}", read_log(&fleet_log));
        assert!(t0.elapsed() < Duration::from_secs(20), "tilt3d-fleet does not listen:\n{}", read_log(&fleet_log));
        std::thread::sleep(Duration::from_millis(50));
    }

    let (dir_a, dir_b) = (dir.path().join("a"), dir.path().join("b"));
    let mut robot_a = launch(&dir_a, "sim-a", &endpoint);
    let mut robot_b = launch(&dir_b, "sim-b", &endpoint);
    let start = Instant::now();

    // Foxglove's own WebSocket client sees robot B's tiles in the fleet view.
    std::thread::sleep(Duration::from_secs(3));
    let view = Command::new("node")
        .arg(workspace_root().join("tests/viz/ws_client.mjs"))
        .args([&format!("ws://127.0.0.1:{view_port}"), "/fleet/sim-b/elevation", "5", "20"])
        .output()
        .expect("node (tests/run-all.sh installs it)");
    assert!(
        view.status.success(),
        "the fleet view: {}{}",
        String::from_utf8_lossy(&view.stdout),
        String::from_utf8_lossy(&view.stderr)
    );

    // A hostile client while the robots map.
    while start.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let sent_path = dir.path().join("sent.json");
    let st = python(
        &["hostile", "--connect", &endpoint, "--robot", "sim-a", "--out", sent_path.to_str().unwrap()],
        &dir.path().join("hostile.log"),
    );
    assert!(st.success(), "hostile client: {}", read_log(&dir.path().join("hostile.log")));

    // Robot A's bridge dies mid-run; its launcher restarts it after 2.5 s.
    while start.elapsed() < Duration::from_secs(9) {
        std::thread::sleep(Duration::from_millis(50));
    }
    let victims: Vec<u32> = children_of(robot_a.pid() as u32)
        .into_iter()
        .filter(|(_, c)| c.starts_with("tilt3d-bridge"))
        .map(|(p, _)| p)
        .collect();
    assert_eq!(victims.len(), 1, "one bridge under robot A's launcher: {victims:?}");
    let _ = Command::new("kill").arg("-9").arg(victims[0].to_string()).status();

    for (name, l) in [("sim-a", &mut robot_a), ("sim-b", &mut robot_b)] {
        let st = l.wait_timeout(Duration::from_secs(90)).unwrap_or_else(|| panic!("{name} did not finish"));
        assert!(st.success(), "{name}'s launcher failed: {st}");
    }

    // Robot B's course, as the fleet should have placed it.
    let scenario = Scenario::load(&workspace_root().join("processes/sim/scenarios/obstacle-course.toml")).unwrap();
    let got_path = dir.path().join("got.json");
    let (bx, by) = to_site(SITE_B, 3.0, 0.0);
    let region = format!("{},{},{},{}", bx - 2.0, by - 2.0, bx + 2.0, by + 2.0);
    let st = python(
        &["query", "--connect", &endpoint, "--region", &region, "--out", got_path.to_str().unwrap()],
        &dir.path().join("query.log"),
    );
    assert!(st.success(), "query client: {}", read_log(&dir.path().join("query.log")));

    fleet.signal(15);
    let st = fleet
        .wait_timeout(Duration::from_secs(30))
        .unwrap_or_else(|| panic!("tilt3d-fleet did not stop on SIGTERM:\n{}", read_log(&fleet_log)));
    assert!(st.success(), "tilt3d-fleet failed: {st}\n{}", read_log(&fleet_log));

    // Silent, then back: robot A only, and in that order.
    let robots: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("robots.json")).unwrap()).unwrap();
    let events = |id: &str| -> Vec<(f64, String)> {
        robots["history"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|e| e[1] == id)
            .map(|e| (e[0].as_f64().unwrap(), e[2].as_str().map(String::from).unwrap_or_else(|| e[2].to_string())))
            .collect()
    };
    let (a, b) = (events("sim-a"), events("sim-b"));
    eprintln!("fleet: robot A {a:?}\nrobot B {b:?}\nrefused {}\nrobots {}", robots["refused"], robots["robots"]);
    let _ = std::fs::copy(out.join("map.png"), std::env::temp_dir().join("tilt3d-fleet-test-map.png"));
    let names = |v: &[(f64, String)]| v.iter().map(|(_, e)| e.clone()).collect::<Vec<_>>();
    let back_at = a.iter().find(|(_, e)| e == "back").map(|(t, _)| *t).unwrap_or_else(|| panic!("{:?}", names(&a)));
    assert_eq!(&names(&a)[..3], ["joined", "silent", "back"], "robot A: {a:?}");
    assert!(
        b.iter().all(|(t, e)| e != "silent" || *t > back_at),
        "robot B was never cut off while A was: {b:?} (A back at {back_at:.1} s)"
    );

    // Every bad sample counted, by reason; nothing else refused.
    let sent: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&sent_path).unwrap()).unwrap();
    for reason in ["wrong_size", "wrong_version", "wrong_type", "not_ours", "unknown_robot"] {
        assert_eq!(robots["refused"][reason], sent[reason], "{reason}: {}", robots["refused"]);
    }

    // Both courses' obstacles where the transforms put them, and not where
    // a wrong transform would.
    let map = read_map_export(&out.join("map")).expect("the fleet's export");
    assert!(out.join("map.png").exists(), "the fleet draws its map");
    let reach_x = 0.25 * COURSE_S - 0.3;
    let wrong_b = [SITE_B[0], SITE_B[1], -SITE_B[2]];
    let mut checked = 0;
    for o in scenario.boxes.iter().filter(|o| o.size[2] >= 0.05 && o.center[0] <= reach_x) {
        let r = 0.5 * o.size[0].max(o.size[1]) + 0.06;
        let (x, y) = (o.center[0], o.center[1]);
        assert!(obstacles_near(&map, x, y, r) > 0, "robot A's box at ({x}, {y}) is not in the site map");
        let (sx, sy) = to_site(SITE_B, x, y);
        assert!(obstacles_near(&map, sx, sy, r) > 0, "robot B's box at ({x}, {y}) is not at site ({sx:.2}, {sy:.2})");
        let (wx, wy) = to_site(wrong_b, x, y);
        assert_eq!(obstacles_near(&map, wx, wy, r), 0, "an obstacle where a wrong transform would put B's box");
        checked += 1;
    }
    assert!(checked >= 2, "the course's boxes within reach: {checked}");

    // The region query decodes to tiles of the site map with B's obstacles.
    let got: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&got_path).unwrap()).unwrap();
    assert_eq!(got["encoding"], "application/octet-stream;tilt3d.GridTile.v2", "{got}");
    let tiles = got["tiles"].as_array().unwrap();
    assert!(!tiles.is_empty() && tiles.len() <= 9, "a 4 m square spans 4 to 9 tiles of 3 m: {}", tiles.len());
    let obstacle_cells: usize = tiles.iter().map(|t| t["obstacles"].as_array().unwrap().len()).sum();
    assert!(obstacle_cells > 0, "robot B's obstacles in the queried region");
    for t in tiles {
        let (m0, n0) = (t["origin_m"].as_i64().unwrap(), t["origin_n"].as_i64().unwrap());
        for c in t["obstacles"].as_array().unwrap() {
            let (m, n) = (m0 + c[0].as_i64().unwrap(), n0 + c[1].as_i64().unwrap());
            let (a, b) = ((m - map.meta.m0) as usize, (n - map.meta.n0) as usize);
            assert!(map.obstacle[a * map.cols + b] >= 1, "queried obstacle ({m}, {n}) is in the export too");
        }
    }
    let bad = got["bad_region"][1].as_str().unwrap_or("");
    assert!(bad.contains("at most"), "an oversized region is refused, saying why: {}", got["bad_region"]);
}
