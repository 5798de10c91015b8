//! A recording written through the library (no IPC: what replay does) and
//! read back with the `mcap` crate: every channel, the metadata records, the
//! raw bytes exactly as given, and a file that is finished (summary, footer).

use std::collections::BTreeMap;

use bytemuck::Zeroable;
use tilt3d_config::RobotConfig;
use tilt3d_shared_types::recording::{CONFIG_METADATA_NAME, CONFIG_METADATA_TOML_KEY, RAW_SCAN_TOPIC};
use tilt3d_shared_types::{
    ELEVATION_UNKNOWN, FlatnessVerdict, GridTile, PoseStamped, RangeUnit, ScanPacket, TurntableState, pose_flags,
};
use tilt3d_viz::recording::{CLOCK_METADATA_NAME, CLOCK_METADATA_OFFSET_KEY};
use tilt3d_viz::{RecordOptions, Recording, StampClock, VizChannels, topics};

fn scan(seq: u64) -> ScanPacket {
    let mut s = ScanPacket::zeroed();
    s.seq = seq;
    s.first_beam_stamp_ns = 1_000_000_000 + seq * 40_000_000;
    s.last_beam_stamp_ns = s.first_beam_stamp_ns + 13_000_000;
    s.host_receive_stamp_ns = s.last_beam_stamp_ns + 15_000_000;
    s.start_angle_cdeg = -5000;
    s.resolution_cdeg = 100;
    s.field_of_view_deg = 100;
    s.value_count = 101;
    s.interlace = 1;
    s.unit = RangeUnit::Centimetre as u8;
    for j in 0..101 {
        s.ranges[j] = 150 + seq as u16;
    }
    s
}

fn write(path: &std::path::Path, compress: bool) -> RobotConfig {
    let cfg = RobotConfig::default();
    let ctx = foxglove::Context::new();
    let clock = StampClock { unix_minus_monotonic_ns: 1_000_000_000_000_000_000 };
    let rec = Recording::create(
        path,
        &ctx,
        "[mount]\nd0_m = 0.6\n",
        clock,
        &RecordOptions { compress, ..Default::default() },
    )
    .unwrap();
    let mut ch = VizChannels::new(&ctx, &cfg, clock).unwrap();
    for k in 0..40u64 {
        let mut st = TurntableState::zeroed();
        st.seq = k;
        st.stamp_ns = 1_000_000_000 + k * 5_000_000;
        st.pitch_deg = -20.0;
        ch.log_turntable(&st);
        let mut p = PoseStamped::zeroed();
        p.seq = k;
        p.stamp_ns = st.stamp_ns;
        p.flags = pose_flags::VALID | pose_flags::STATIONARY;
        if k == 7 {
            p.heading_deg = f64::NAN;
        }
        ch.log_pose(&p);
    }
    for seq in 0..3 {
        ch.log_scan(&scan(seq));
    }
    let mut bad = scan(3);
    bad.unit = 9;
    ch.log_scan(&bad);
    let mut t = GridTile::zeroed();
    t.seq = 1;
    t.stamp_ns = 1_200_000_000;
    t.elevation_steps.fill(ELEVATION_UNKNOWN);
    t.elevation_steps[0] = 3;
    ch.log_tile(&t);
    let mut v = FlatnessVerdict::zeroed();
    v.seq = 1;
    v.stamp_ns = 1_200_000_001;
    v.known_cells = 10;
    ch.log_verdict(&v);
    let k = ch.counters();
    assert_eq!((k.scans, k.bad_scans, k.poses, k.bad_poses, k.tiles, k.verdicts), (4, 1, 40, 1, 1, 1));
    drop(ch);
    rec.finish().unwrap();
    cfg
}

/// One message as read back: schema name and encoding, message encoding, log time, bytes.
struct Msg {
    schema: String,
    schema_encoding: String,
    encoding: String,
    log_time: u64,
    data: Vec<u8>,
}

fn read(path: &std::path::Path) -> (BTreeMap<String, Vec<Msg>>, Vec<mcap::records::Metadata>) {
    let bytes = std::fs::read(path).unwrap();
    let mut by_topic: BTreeMap<String, Vec<Msg>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap();
        by_topic.entry(m.channel.topic.clone()).or_default().push(Msg {
            schema: schema.name.clone(),
            schema_encoding: schema.encoding.clone(),
            encoding: m.channel.message_encoding.clone(),
            log_time: m.log_time,
            data: m.data.to_vec(),
        });
    }
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a finished file has a summary");
    let metadata = summary.metadata_indexes.iter().map(|idx| mcap::read::metadata(&bytes, idx).unwrap()).collect();
    (by_topic, metadata)
}

#[test]
fn every_channel_and_the_metadata_round_trip() {
    for compress in [true, false] {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/run.mcap");
        write(&path, compress);
        let (by_topic, metadata) = read(&path);
        let n = |t: &str| by_topic.get(t).map_or(0, Vec::len);
        assert_eq!(n(RAW_SCAN_TOPIC), 4, "every scan raw, the bad one too");
        assert_eq!(n(topics::SCAN), 3, "the scan with a bad unit is not drawn");
        assert_eq!(n("/tilt3d/raw/turntable_state"), 40);
        assert_eq!(n("/tilt3d/raw/pose"), 40);
        assert_eq!(n(topics::TF), 40 + 39, "table transforms, and every pose but the NaN one");
        assert_eq!((n(topics::ELEVATION), n(topics::OBSTACLE), n(topics::FLATNESS)), (1, 1, 1));
        assert_eq!((n("/tilt3d/raw/map_tile"), n("/tilt3d/raw/flatness")), (1, 1));

        // Raw bytes exactly as given, with the wire schema.
        let raw = &by_topic[RAW_SCAN_TOPIC];
        for (i, m) in raw.iter().take(3).enumerate() {
            assert_eq!(&m.data[..], bytemuck::bytes_of(&scan(i as u64)));
            assert_eq!(m.schema, <ScanPacket as tilt3d_viz::raw::RawWire>::schema_name());
            assert_eq!(m.schema_encoding, "tilt3d-repr-c");
            assert_eq!(m.encoding, "tilt3d-repr-c");
            // Log time = receive stamp + the clock offset.
            assert_eq!(m.log_time, scan(i as u64).host_receive_stamp_ns + 1_000_000_000_000_000_000);
        }
        let ls = &by_topic[topics::SCAN][0];
        assert_eq!(ls.schema, "foxglove.LaserScan");
        assert_eq!(ls.encoding, "protobuf");
        let verdict: serde_json::Value = serde_json::from_slice(&by_topic[topics::FLATNESS][0].data).unwrap();
        assert_eq!(verdict["known_cells"], 10);

        let meta: BTreeMap<_, _> = metadata.iter().map(|m| (m.name.as_str(), &m.metadata)).collect();
        assert_eq!(meta[CONFIG_METADATA_NAME][CONFIG_METADATA_TOML_KEY], "[mount]\nd0_m = 0.6\n");
        assert_eq!(meta[CLOCK_METADATA_NAME][CLOCK_METADATA_OFFSET_KEY], "1000000000000000000");
    }
}

#[test]
fn an_unwritable_path_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let blocker = dir.path().join("file");
    std::fs::write(&blocker, "x").unwrap();
    let ctx = foxglove::Context::new();
    let err =
        match Recording::create(&blocker.join("run.mcap"), &ctx, "", StampClock::IDENTITY, &RecordOptions::default()) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("a path below a file cannot be created"),
        };
    assert!(err.contains("run.mcap") || err.contains("file"), "{err}");
}

#[test]
fn a_port_in_use_is_named() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port();
    let ctx = foxglove::Context::new();
    let err = match tilt3d_viz::LiveServer::start(&ctx, "127.0.0.1", port) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("port {port} is taken"),
    };
    assert!(err.contains(&format!("127.0.0.1:{port}")), "{err}");
}
