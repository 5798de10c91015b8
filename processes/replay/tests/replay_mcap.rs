//! `tilt3d-replay FILE.mcap` on recordings built here: a robot driving over
//! a floor with a box while the table nods, recorded with the recorder's
//! library (`tilt3d_viz`, as `tilt3d-viz --record` does) from an emulation
//! of the mapper process loop (samples arriving with jitter and
//! queued in the state gate, a woken-late backlog, shed scans without a
//! tile, degraded scans marked in their verdicts). The replay must reproduce
//! every recorded tile and verdict; a live run that broke the feeding rule
//! (a stalled pose stream pushed straight in) must be reported as differing.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use bytemuck::Zeroable;
use tilt3d_config::RobotConfig;
use tilt3d_mapper::Mapper;
use tilt3d_mapper::frames::{WorldPose, robot_to_world, scan_plane_point, scanner_to_robot};
use tilt3d_mapper::state_gate::{StateGate, cut_pose};
use tilt3d_replay::mcap::{McapOptions, McapReplayReport, parse_recording, replay_mcap};
use tilt3d_shared_types::recording::{
    CONFIG_METADATA_NAME, CONFIG_METADATA_TOML_KEY, RAW_ENCODING, RAW_POSE_TOPIC, RAW_SCAN_TOPIC,
};
use tilt3d_shared_types::{
    FlatnessVerdict, GridTile, NO_ECHO_OUT_OF_RANGE, PoseStamped, ScanPacket, TurntableState, WIRE_VERSION, pose_flags,
    turntable_flags,
};
use tilt3d_viz::raw::RawWire;
use tilt3d_viz::{StampClock, VizChannels};

const SCAN_PERIOD_NS: u64 = 26_666_667;
const T0_NS: u64 = 5_000_000_000;
const SPEED_MPS: f64 = 0.25;

/// The world: the floor z = 0 and a 0.3 m box at x ∈ [1.6, 2.0], y ∈ [−0.3, 0.3].
fn cast(origin: nalgebra::Vector3<f64>, dir: nalgebra::Vector3<f64>) -> Option<f64> {
    let mut best: Option<f64> = None;
    let mut take = |t: f64| {
        if t > 1e-6 && best.is_none_or(|b| t < b) {
            best = Some(t);
        }
    };
    if dir.z < -1e-9 {
        take(-origin.z / dir.z);
    }
    // Slab test for the box.
    let (lo, hi) = ([1.6, -0.3, 0.0], [2.0, 0.3, 0.3]);
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for k in 0..3 {
        if dir[k].abs() < 1e-12 {
            if origin[k] < lo[k] || origin[k] > hi[k] {
                return best;
            }
            continue;
        }
        let (a, b) = ((lo[k] - origin[k]) / dir[k], (hi[k] - origin[k]) / dir[k]);
        t0 = t0.max(a.min(b));
        t1 = t1.min(a.max(b));
    }
    if t0 <= t1 {
        take(t0);
    }
    best
}

fn pitch_at(t_s: f64) -> (f64, f64) {
    // Triangle nod −40° ↔ −10° at 30 °/s.
    let period = 2.0;
    let ph = (t_s % period) / period;
    if ph < 0.5 { (-40.0 + 60.0 * ph, 30.0) } else { (-10.0 - 60.0 * (ph - 0.5), -30.0) }
}

fn table_at(k: u64) -> TurntableState {
    let stamp = T0_NS + k * 5_000_000;
    let (pitch, rate) = pitch_at((stamp - T0_NS) as f64 * 1e-9);
    TurntableState {
        seq: k,
        stamp_ns: stamp,
        pan_deg: 0.0,
        pitch_deg: pitch,
        pan_rate_dps: 0.0,
        pitch_rate_dps: rate,
        flags: turntable_flags::MOVING | turntable_flags::PROGRAM_RUNNING,
        fault_bits: 0,
    }
}

fn pose_at(k: u64) -> PoseStamped {
    let stamp = T0_NS + k * 10_000_000;
    PoseStamped {
        seq: k,
        stamp_ns: stamp,
        x_m: SPEED_MPS * (stamp - T0_NS) as f64 * 1e-9,
        linear_velocity_mps: SPEED_MPS,
        flags: pose_flags::VALID,
        ..PoseStamped::zeroed()
    }
}

fn scan_at(k: u64, mount: &tilt3d_config::MountConfig) -> ScanPacket {
    let mut s = ScanPacket::zeroed();
    s.seq = k;
    s.first_beam_stamp_ns = T0_NS + 30_000_000 + k * SCAN_PERIOD_NS;
    s.last_beam_stamp_ns = s.first_beam_stamp_ns + 19_962_963;
    s.host_receive_stamp_ns = s.last_beam_stamp_ns + 15_000_000;
    s.publish_stamp_ns = s.host_receive_stamp_ns + 100_000;
    s.start_angle_cdeg = -9000;
    s.resolution_cdeg = 50;
    s.field_of_view_deg = 180;
    s.value_count = 361;
    s.interlace = 2;
    s.unit = 0;
    for j in 0..361 {
        let t = s.beam_stamp_ns(j);
        let t_s = (t - T0_NS) as f64 * 1e-9;
        let (pitch, _) = pitch_at(t_s);
        let table = scanner_to_robot(mount, 0.0, pitch.to_radians());
        let world = robot_to_world(&WorldPose {
            x_m: SPEED_MPS * t_s,
            y_m: 0.0,
            z_m: 0.0,
            heading_rad: 0.0,
            pitch_rad: 0.0,
            roll_rad: 0.0,
        })
        .unwrap();
        let sw = world.compose(&table);
        let o = sw.apply(&nalgebra::Vector3::zeros());
        let d = sw.apply(&scan_plane_point(1.0, s.beam_angle_deg(j).to_radians())) - o;
        s.ranges[j] = match cast(o, d) {
            Some(r) if r < 80.0 => (r * 100.0).round() as u16,
            _ => NO_ECHO_OUT_OF_RANGE,
        };
    }
    s
}

/// How the emulated live run departs from a clean one.
#[derive(Clone, Copy, Default)]
struct Live {
    /// Push samples straight into the mapper on arrival (the feeding before
    /// the state gate) instead of through the gate.
    ungated: bool,
    /// The pose stream stalls: poses in [1.0 s, 1.3 s) arrive 300 ms late.
    pose_stall: bool,
}

/// The recording, and what the emulation did.
struct Emulated {
    path: PathBuf,
    shed: usize,
    degraded: usize,
    fed: usize,
}

/// Emulates the mapper process loop (node.rs) over `scans_n` scans and
/// records its inputs and outputs into `path` as the recorder does (in
/// arrival order, through `tilt3d_viz`).
fn emulate(path: &Path, scans_n: u64, live: Live, cfg: &RobotConfig) -> Emulated {
    let duration_ns = scans_n * SCAN_PERIOD_NS + 100_000_000;
    let tables: Vec<TurntableState> = (0..duration_ns / 5_000_000).map(table_at).collect();
    let poses: Vec<PoseStamped> = (0..duration_ns / 10_000_000).map(pose_at).collect();
    let scans: Vec<ScanPacket> = (0..scans_n).map(|k| scan_at(k, &cfg.mount)).collect();
    // Arrival = stamp + a deterministic jitter of 0.2 .. 9 ms.
    let mut lcg = 0x2545_f491_4f6c_dd1du64;
    let mut jitter = move || {
        lcg = lcg.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        200_000 + (lcg >> 33) % 8_800_000
    };
    #[derive(Clone, Copy)]
    enum Ev {
        Table(usize),
        Pose(usize),
        Scan(usize),
    }
    let mut events: Vec<(u64, u8, Ev)> = Vec::new();
    for (i, t) in tables.iter().enumerate() {
        events.push((t.stamp_ns + jitter(), 0, Ev::Table(i)));
    }
    for (i, p) in poses.iter().enumerate() {
        let late = live.pose_stall && (T0_NS + 1_000_000_000..T0_NS + 1_300_000_000).contains(&p.stamp_ns);
        let at = if late { T0_NS + 1_300_000_000 + 1_000 * i as u64 } else { p.stamp_ns + jitter() };
        events.push((at, 0, Ev::Pose(i)));
    }
    for (i, s) in scans.iter().enumerate() {
        // Every 20th wake-up is 40 ms late: two scans in one batch.
        let late = if i % 20 == 7 { 40_000_000 } else { 0 };
        events.push((s.publish_stamp_ns + 300_000 + late, 1, Ev::Scan(i)));
    }
    events.sort_by_key(|e| (e.0, e.1));
    // Per stream, arrival follows the stream order (one publisher each).
    let mut mapper = Mapper::new(cfg).unwrap();
    let mut gate = StateGate::default();
    let ctx = foxglove::Context::new();
    let clock = StampClock { unix_minus_monotonic_ns: 1_700_000_000_000_000_000 };
    let file = tilt3d_viz::Recording::create(path, &ctx, &cfg.to_toml(), clock, &Default::default()).unwrap();
    let mut w = VizChannels::new(&ctx, cfg, clock).unwrap();
    let (mut tile_seq, mut verdict_seq) = (0u64, 0u64);
    let mut tile: Box<GridTile> = Box::new(GridTile::zeroed());
    let (mut shed, mut degraded, mut fed) = (0, 0, 0);
    let mut pending_scans: Vec<usize> = Vec::new();
    let mut k = 0;
    while k < events.len() {
        let wake = events[k].0;
        // Everything that arrived by this instant is drained together.
        while k < events.len() && events[k].0 <= wake {
            match events[k].2 {
                Ev::Table(i) => {
                    w.log_turntable(&tables[i]);
                    if live.ungated {
                        let _ = mapper.push_turntable(&tables[i]);
                    } else {
                        gate.queue_turntable(&mut mapper, &tables[i]);
                    }
                }
                Ev::Pose(i) => {
                    w.log_pose(&poses[i]);
                    if live.ungated {
                        let _ = mapper.push_pose(&poses[i]);
                    } else {
                        gate.queue_pose(&mut mapper, &poses[i]);
                    }
                }
                Ev::Scan(i) => {
                    w.log_scan(&scans[i]);
                    pending_scans.push(i);
                }
            }
            k += 1;
        }
        for i in pending_scans.drain(..) {
            let s = &scans[i];
            // Shed under overload: the loop skips it, no tile.
            if i % 31 == 17 {
                shed += 1;
                continue;
            }
            // Overload from scan 40 to 49: the loop degrades the mapper.
            let deg = (40..50).contains(&i);
            mapper.set_degraded(deg);
            degraded += usize::from(deg);
            let report = if live.ungated { mapper.process_scan(s) } else { gate.feed_scan(&mut mapper, s) };
            let mapped = report.map(|r| r.last_beam_stamp_ns);
            if let Some(r) = report {
                w.log_scan_report(r);
            }
            let cut = cut_pose(&mapper, mapped);
            fed += 1;
            // Published every scan (node.rs), with content once a pose exists.
            if let Some(p) = &cut {
                mapper.fill_local_tile_at(p, &mut tile);
            }
            tile.seq = tile_seq;
            tile.stamp_ns = wake + 1_000_000;
            tile.scan_seq = s.seq;
            tile.scan_receive_stamp_ns = s.host_receive_stamp_ns;
            w.log_tile(&tile);
            tile_seq += 1;
            let mut v: FlatnessVerdict = match &cut {
                Some(p) => mapper.front_strip_verdict_at(p),
                None => mapper.front_strip_verdict(),
            };
            v.seq = verdict_seq;
            v.stamp_ns = wake + 1_000_000;
            v.scan_seq = s.seq;
            v.scan_receive_stamp_ns = s.host_receive_stamp_ns;
            w.log_verdict(&v);
            verdict_seq += 1;
        }
    }
    file.finish().unwrap();
    Emulated { path: path.to_path_buf(), shed, degraded, fed }
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn replay(path: &Path, out: &Path, opts: &McapOptions) -> McapReplayReport {
    replay_mcap(path, out, opts, &mut |_| {}).unwrap().1
}

fn json(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("replay.json")).unwrap()).unwrap()
}

const SCANS: u64 = 120;

#[test]
fn replay_reproduces_the_recorded_map_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = RobotConfig::default();
    let live = emulate(&dir.path().join("run.mcap"), SCANS, Live::default(), &cfg);
    assert!(live.shed >= 3 && live.degraded >= 5, "the emulation sheds {} and degrades {}", live.shed, live.degraded);
    let file = live.path.clone();
    let out = dir.path().join("out");
    let r = replay(&file, &out, &McapOptions::default());
    let c = &r.comparison;
    assert_eq!(r.scans_recorded, SCANS as usize);
    assert_eq!(r.scans_fed, live.fed, "the scans the live loop fed, no more");
    assert_eq!(r.scans_not_mapped_live, live.shed);
    assert_eq!(r.degraded_scans, live.degraded);
    assert_eq!(c.tiles_compared, live.fed);
    assert_eq!(c.verdicts_compared, live.fed);
    assert_eq!(c.differing_cells, 0, "{c:?}");
    assert_eq!(c.verdicts_differing, 0, "{c:?}");
    assert!(r.matches_recording(), "{c:?}");
    assert!(r.not_exact_because.is_empty(), "{:?}", r.not_exact_because);
    // The map is not empty: the floor and the box are in it.
    let export = tilt3d_mapper::read_map_export(&out).unwrap();
    let obstacles = export.obstacle.iter().filter(|&&o| o >= 1).count();
    let free = export.obstacle.iter().filter(|&&o| o == 0).count();
    assert!(obstacles > 10 && free > 500, "obstacle {obstacles}, free {free}");
    let j = json(&out);
    assert_eq!(j["matches_recording"], true);
    assert_eq!(j["comparison"]["differing_cells"], 0);
    assert_eq!(j["scans_not_mapped_live"], live.shed);
    for f in ["map.png", "replay.mcap", "elevation.npy", "obstacle.npy", "meta.json"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
}

#[test]
fn two_replays_write_identical_files_and_the_replay_mcap_replays_to_itself() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = RobotConfig::default();
    let file = emulate(&dir.path().join("run.mcap"), 80, Live::default(), &cfg).path;
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    replay(&file, &a, &McapOptions::default());
    replay(&file, &b, &McapOptions::default());
    let mut files: Vec<PathBuf> = tilt3d_mapper::export::export_files(&a).into();
    files.extend(
        ["beams_seq.npy", "beams_range_cm.npy", "beams_decision.npy", "robot_path.npy", "replay.mcap"]
            .map(|f| a.join(f)),
    );
    for f in &files {
        let name = f.file_name().unwrap();
        let (x, y) = (std::fs::read(f).unwrap(), std::fs::read(b.join(name)).unwrap());
        assert!(x == y, "{} differs between two replays", name.to_string_lossy());
    }
    // replay.mcap holds the scans fed, the states and the replay's tiles:
    // replaying it reproduces it.
    let again =
        replay(&a.join("replay.mcap"), &dir.path().join("c"), &McapOptions { no_mcap: true, ..Default::default() });
    assert!(again.matches_recording(), "{:?}", again.comparison);
    assert_eq!(again.scans_not_mapped_live, 0);
    let first = tilt3d_mapper::read_map_export(&a).unwrap();
    let second = tilt3d_mapper::read_map_export(&dir.path().join("c")).unwrap();
    assert_eq!(first.obstacle, second.obstacle);
}

#[test]
fn a_live_run_that_broke_the_feeding_rule_is_reported_as_differing() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = RobotConfig::default();
    let file = emulate(&dir.path().join("run.mcap"), SCANS, Live { ungated: true, pose_stall: true }, &cfg).path;
    let r = replay(&file, &dir.path().join("out"), &McapOptions::default());
    let c = &r.comparison;
    assert!(!r.matches_recording(), "{c:?}");
    assert!(c.differing_cells > 0, "{c:?}");
    assert!(c.first_difference_scan_seq.is_some());
    assert_eq!(json(&dir.path().join("out"))["matches_recording"], false);
}

#[test]
fn other_parameters_are_compared_but_not_expected_to_match() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = RobotConfig::default();
    let file = emulate(&dir.path().join("run.mcap"), 80, Live::default(), &cfg).path;
    let mut other = cfg.clone();
    other.grid.height_step_m *= 2.0;
    let r = replay(&file, &dir.path().join("out"), &McapOptions { config: Some(other), no_mcap: false });
    assert!(!r.recorded_parameters);
    assert!(r.not_exact_because.iter().any(|w| w.contains("--config")), "{:?}", r.not_exact_because);
    assert!(r.comparison.tiles_compared > 0);
    assert_eq!(json(&dir.path().join("out"))["exact_expected"], false);
    // The same parameters given explicitly count as the recorded ones.
    let same = replay(&file, &dir.path().join("same"), &McapOptions { config: Some(cfg), no_mcap: true });
    assert!(same.recorded_parameters && same.matches_recording());
}

fn contract_writer() -> ::mcap::Writer<std::io::Cursor<Vec<u8>>> {
    ::mcap::WriteOptions::new().compression(None).create(std::io::Cursor::new(Vec::new())).unwrap()
}

#[test]
fn a_channel_of_another_wire_version_is_refused_naming_topic_and_schema() {
    let other = format!("tilt3d.ScanPacket.v{}", WIRE_VERSION + 1);
    assert_ne!(other, ScanPacket::schema_name());
    let mut w = contract_writer();
    let schema = w.add_schema(&other, RAW_ENCODING, b"").unwrap();
    let ch = w.add_channel(schema, RAW_SCAN_TOPIC, RAW_ENCODING, &BTreeMap::new()).unwrap();
    let s = ScanPacket::zeroed();
    let h = ::mcap::records::MessageHeader { channel_id: ch, sequence: 0, log_time: 1, publish_time: 1 };
    w.write_to_known_channel(&h, bytemuck::bytes_of(&s)).unwrap();
    w.finish().unwrap();
    let bytes = w.into_inner().into_inner();
    let e = parse_recording(&bytes, "old.mcap").unwrap_err().to_string();
    assert!(e.contains("old.mcap") && e.contains(RAW_SCAN_TOPIC) && e.contains(&other), "{e}");
    assert!(e.contains(ScanPacket::schema_name()), "{e}");
    // A raw topic in another encoding is refused too.
    let mut w = contract_writer();
    let schema = w.add_schema(PoseStamped::schema_name(), "protobuf", b"").unwrap();
    w.add_channel(schema, RAW_POSE_TOPIC, "protobuf", &BTreeMap::new()).unwrap();
    w.finish().unwrap();
    let e = parse_recording(&w.into_inner().into_inner(), "enc.mcap").unwrap_err().to_string();
    assert!(e.contains(RAW_POSE_TOPIC) && e.contains("protobuf"), "{e}");
}

#[test]
fn wrong_size_messages_are_counted_and_the_rest_replays() {
    let cfg = RobotConfig::default();
    let dir = tempfile::tempdir().unwrap();
    let good = std::fs::read(emulate(&dir.path().join("good.mcap"), 40, Live::default(), &cfg).path).unwrap();
    let rec = parse_recording(&good, "good").unwrap();
    assert!(rec.other_messages > 0, "the Foxglove channels are there and skipped");
    // Rebuild the recording with short messages on two raw channels.
    let mut w = contract_writer();
    let meta = BTreeMap::from([(CONFIG_METADATA_TOML_KEY.to_string(), cfg.to_toml())]);
    w.write_metadata(&::mcap::records::Metadata { name: CONFIG_METADATA_NAME.into(), metadata: meta }).unwrap();
    let mut ids = BTreeMap::new();
    for (topic, name) in [(RAW_SCAN_TOPIC, ScanPacket::schema_name()), (RAW_POSE_TOPIC, PoseStamped::schema_name())] {
        let s = w.add_schema(name, RAW_ENCODING, b"").unwrap();
        ids.insert(topic, w.add_channel(s, topic, RAW_ENCODING, &BTreeMap::new()).unwrap());
    }
    let mut seq = 0;
    let mut put = |w: &mut ::mcap::Writer<_>, topic: &str, data: &[u8]| {
        let h = ::mcap::records::MessageHeader { channel_id: ids[topic], sequence: seq, log_time: 0, publish_time: 0 };
        seq += 1;
        w.write_to_known_channel(&h, data).unwrap();
    };
    for p in &rec.poses {
        put(&mut w, RAW_POSE_TOPIC, bytemuck::bytes_of(p));
    }
    put(&mut w, RAW_POSE_TOPIC, &[0u8; 100]);
    for s in &rec.scans {
        put(&mut w, RAW_SCAN_TOPIC, bytemuck::bytes_of(s));
    }
    put(&mut w, RAW_SCAN_TOPIC, &bytemuck::bytes_of(&rec.scans[0])[..863]);
    put(&mut w, RAW_SCAN_TOPIC, &[0u8; 1000]);
    w.finish().unwrap();
    let bytes = w.into_inner().into_inner();
    let back = parse_recording(&bytes, "short").unwrap();
    assert_eq!(back.wrong_size.get(RAW_SCAN_TOPIC), Some(&2));
    assert_eq!(back.wrong_size.get(RAW_POSE_TOPIC), Some(&1));
    assert_eq!(back.scans.len(), rec.scans.len());
    assert_eq!(back.poses, rec.poses);
    let file = write(dir.path(), "short.mcap", &bytes);
    let r = replay(&file, &dir.path().join("out"), &McapOptions::default());
    assert_eq!(r.wrong_size_messages, 3);
    assert_eq!(r.scans_fed, rec.scans.len(), "no tiles: every scan is fed");
    assert!(r.not_exact_because.iter().any(|w| w.contains("wrong size")), "{:?}", r.not_exact_because);
    assert_eq!(json(&dir.path().join("out"))["recording"]["wrong_size_messages"][RAW_SCAN_TOPIC], 2);
}

#[test]
fn a_truncated_or_corrupt_file_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let good = std::fs::read(emulate(&dir.path().join("good.mcap"), 20, Live::default(), &RobotConfig::default()).path)
        .unwrap();
    let mut bad = good.clone();
    bad[0] ^= 0xff;
    let e = parse_recording(&bad, "bad.mcap").unwrap_err().to_string();
    assert!(e.contains("bad.mcap") && e.contains("truncated or corrupt"), "{e}");
    let e = parse_recording(&good[..40], "stub.mcap").unwrap_err().to_string();
    assert!(e.contains("stub.mcap") && e.contains("truncated or corrupt"), "{e}");
    let missing = dir.path().join("missing.mcap");
    let e =
        replay_mcap(&missing, &dir.path().join("o2"), &McapOptions::default(), &mut |_| {}).unwrap_err().to_string();
    assert!(e.contains("missing.mcap"), "{e}");
}

#[test]
fn a_recording_cut_off_by_a_power_cut_replays_up_to_its_last_complete_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let good = std::fs::read(emulate(&dir.path().join("good.mcap"), 20, Live::default(), &RobotConfig::default()).path)
        .unwrap();
    let whole = parse_recording(&good, "good.mcap").unwrap();
    assert_eq!(whole.truncated_at, None);
    for cut in [good.len() - 1, good.len() * 3 / 4, good.len() / 2] {
        let short = write(dir.path(), "short.mcap", &good[..cut]);
        match replay_mcap(&short, &dir.path().join(format!("o{cut}")), &McapOptions::default(), &mut |_| {}) {
            Ok((summary, report)) => {
                assert!(summary.scans > 0 && summary.scans <= whole.scans.len(), "cut at {cut}");
                assert!(
                    report.not_exact_because.iter().any(|w| w.contains("cut off")),
                    "cut at {cut}: the replay says the recording is cut off: {:?}",
                    report.not_exact_because
                );
            }
            // Cut before the chunk with the scans ended: nothing to replay, said clearly.
            Err(e) if cut != good.len() - 1 => assert!(e.to_string().contains("short.mcap"), "{e}"),
            Err(e) => panic!("one byte short must still replay: {e}"),
        }
    }
}

#[test]
fn flipped_bytes_are_refused_or_read_never_abort_and_never_pass_a_bad_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let good = std::fs::read(emulate(&dir.path().join("good.mcap"), 20, Live::default(), &RobotConfig::default()).path)
        .unwrap();
    let whole = parse_recording(&good, "good.mcap").unwrap();
    // A deterministic spread of damage: 16 bytes mid-file, and 8 random bytes
    // in 40 files (the aborts came from sizes read out of such bytes).
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let mut cases: Vec<Vec<u8>> = Vec::new();
    let mut mid = good.clone();
    for b in &mut mid[good.len() / 2..good.len() / 2 + 16] {
        *b ^= 0xA5;
    }
    cases.push(mid);
    for _ in 0..40 {
        let mut c = good.clone();
        for _ in 0..8 {
            let i = (next() % c.len() as u64) as usize;
            c[i] ^= 1 << (next() % 8);
        }
        cases.push(c);
    }
    for (k, c) in cases.iter().enumerate() {
        // Either a clear refusal or a recording whose every scan is one the
        // good file holds: damaged chunks fail their CRC before use.
        if let Ok(r) = parse_recording(c, "flipped.mcap") {
            for s in &r.scans {
                assert!(whole.scans.contains(s), "case {k}: a scan the recording never held was read");
            }
        }
    }
}

#[test]
fn a_recording_without_its_configuration_needs_config() {
    let mut w = contract_writer();
    let schema = w.add_schema(ScanPacket::schema_name(), RAW_ENCODING, b"").unwrap();
    let ch = w.add_channel(schema, RAW_SCAN_TOPIC, RAW_ENCODING, &BTreeMap::new()).unwrap();
    let h = ::mcap::records::MessageHeader { channel_id: ch, sequence: 0, log_time: 1, publish_time: 1 };
    w.write_to_known_channel(&h, bytemuck::bytes_of(&scan_at(0, &RobotConfig::default().mount))).unwrap();
    w.finish().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let file = write(dir.path(), "nocfg.mcap", &w.into_inner().into_inner());
    let e = replay_mcap(&file, &dir.path().join("o"), &McapOptions::default(), &mut |_| {}).unwrap_err().to_string();
    assert!(e.contains("nocfg.mcap") && e.contains("--config"), "{e}");
}

#[test]
fn the_cli_replays_a_positional_recording_into_file_dot_replay() {
    let dir = tempfile::tempdir().unwrap();
    let file = emulate(&dir.path().join("run.mcap"), 60, Live::default(), &RobotConfig::default()).path;
    let st =
        std::process::Command::new(env!("CARGO_BIN_EXE_tilt3d-replay")).arg(&file).arg("--quiet").status().unwrap();
    assert!(st.success());
    let out = dir.path().join("run.replay");
    assert_eq!(json(&out)["matches_recording"], true);
    assert!(out.join("map.png").is_file());
    // --mcap is the same input; a corrupt one fails with a non-zero status.
    let bad = write(dir.path(), "bad.mcap", b"not an mcap");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_tilt3d-replay"))
        .args(["--quiet", "--mcap"])
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("bad.mcap"));
}

#[test]
fn a_string_length_beyond_its_record_is_refused_before_anything_is_reserved() {
    // Found by the mcap fuzz target: a Header record whose profile string
    // claims 2 GiB made the parser reserve it (an abort under a memory limit).
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz/regressions/mcap");
    let mut n = 0;
    for f in std::fs::read_dir(&dir).unwrap() {
        let bytes = std::fs::read(f.unwrap().path()).unwrap();
        let _ = parse_recording(&bytes, "oom.mcap");
        n += 1;
    }
    assert!(n > 0, "the regression inputs are in {}", dir.display());
    // A Schema record whose name claims more bytes than the record holds
    // (outside chunks, so no chunk CRC stands before the length check).
    let mut w = ::mcap::WriteOptions::new().use_chunks(false).create(std::io::Cursor::new(Vec::new())).unwrap();
    w.add_schema(ScanPacket::schema_name(), RAW_ENCODING, b"").unwrap();
    w.finish().unwrap();
    let good = w.into_inner().into_inner();
    let at =
        good.windows(ScanPacket::schema_name().len()).position(|x| x == ScanPacket::schema_name().as_bytes()).unwrap();
    let mut bad = good.clone();
    bad[at - 4..at].copy_from_slice(&0x7FFF_FFFFu32.to_le_bytes());
    let e = parse_recording(&bad, "long.mcap").unwrap_err().to_string();
    assert!(e.contains("long.mcap") && e.contains("exceeds the record"), "{e}");
}
