//! The wire types cross a real process boundary through iceoryx2 intact,
//! and a build with another wire format is refused with a clear error.

use std::process::Command;
use std::time::{Duration, Instant};

use iceoryx2::prelude::ZeroCopySend;
use tilt3d_common::ipc::{Ipc, IpcError};
use tilt3d_config::IpcConfig;
use tilt3d_shared_types::services;
use tilt3d_shared_types::*;
use tilt3d_tests::{ChildGuard, TestGroup};

const CHILD_ENV: &str = "TILT3D_WIRE_CHILD";

fn scan(k: u64) -> ScanPacket {
    let mut p = ScanPacket::zeroed();
    p.seq = k;
    p.first_beam_stamp_ns = 1_000 + k;
    p.last_beam_stamp_ns = 2_000 + k;
    p.host_receive_stamp_ns = 3_000 + k;
    p.start_angle_cdeg = -9000;
    p.resolution_cdeg = 50;
    p.field_of_view_deg = 180;
    p.value_count = 361;
    p.interlace = 2;
    p.telegram_status = 0x10;
    for (j, r) in p.ranges.iter_mut().take(361).enumerate() {
        *r = (j as u16).wrapping_mul(7).wrapping_add(k as u16) % 8192;
    }
    p
}

fn turntable(k: u64) -> TurntableState {
    TurntableState {
        seq: k,
        stamp_ns: 10 + k,
        pan_deg: -12.5 + k as f64,
        pitch_deg: -45.0,
        pan_rate_dps: 16.0,
        pitch_rate_dps: -8.0,
        flags: turntable_flags::MOVING,
        fault_bits: 0,
    }
}

fn pose(k: u64) -> PoseStamped {
    PoseStamped {
        seq: k,
        stamp_ns: 20 + k,
        x_m: 1.25 * k as f64,
        y_m: -0.5,
        z_m: 0.01,
        heading_deg: 33.0,
        pitch_deg: 1.5,
        roll_deg: -0.75,
        linear_velocity_mps: 0.25,
        angular_velocity_dps: 2.0,
        position_sigma_m: 0.02,
        heading_sigma_deg: 0.1,
        flags: pose_flags::VALID,
        _reserved: 0,
    }
}

fn tile_fill(k: u64, t: &mut GridTile) {
    t.seq = k;
    t.stamp_ns = 30 + k;
    t.scan_seq = k;
    t.origin_m = -50;
    t.origin_n = 17;
    for (i, e) in t.elevation_steps.iter_mut().enumerate() {
        *e = if i % 97 == 0 { ELEVATION_UNKNOWN } else { (i as i16 % 300) - 150 };
    }
    for (i, o) in t.obstacle.iter_mut().enumerate() {
        *o = (i % 11) as i8 - 1;
    }
}

fn child_ipc() -> IpcConfig {
    IpcConfig {
        root_path: std::env::var("TILT3D_WIRE_ROOT").expect("root").into(),
        prefix: std::env::var("TILT3D_WIRE_PREFIX").expect("prefix"),
        ..IpcConfig::default()
    }
}

/// Runs only as the child of `wire_types_cross_a_process_boundary_intact`.
#[test]
#[ignore = "child half of wire_types_cross_a_process_boundary_intact"]
fn wire_child_publisher() {
    if std::env::var(CHILD_ENV).is_err() {
        return;
    }
    let ipc = Ipc::new("wire-child", &child_ipc()).unwrap();
    let mut scans = ipc.producer::<ScanPacket>(services::SCAN).unwrap();
    let mut tts = ipc.producer::<TurntableState>(services::TURNTABLE_STATE).unwrap();
    let mut poses = ipc.producer::<PoseStamped>(services::POSE).unwrap();
    let mut tiles = ipc.producer::<GridTile>(services::MAP_TILE).unwrap();
    let start = Instant::now();
    let mut k = 0;
    // Publish until the parent has had its fill (it kills us), at most 20 s.
    while start.elapsed() < Duration::from_secs(20) {
        scans.publish(&scan(k)).unwrap();
        tts.publish(&turntable(k)).unwrap();
        poses.publish(&pose(k)).unwrap();
        tiles.publish_with(|t| tile_fill(k, t)).unwrap();
        k += 1;
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn wire_types_cross_a_process_boundary_intact() {
    let group = TestGroup::new("wire");
    let ipc = Ipc::new("wire-parent", &group.ipc).unwrap();
    let scans = ipc.consumer::<ScanPacket>(services::SCAN).unwrap();
    let tts = ipc.consumer::<TurntableState>(services::TURNTABLE_STATE).unwrap();
    let poses = ipc.consumer::<PoseStamped>(services::POSE).unwrap();
    let tiles = ipc.consumer::<GridTile>(services::MAP_TILE).unwrap();

    let mut child = ChildGuard::spawn(
        "wire child",
        Command::new(std::env::current_exe().unwrap())
            .args(["--exact", "wire_child_publisher", "--ignored", "--nocapture"])
            .env(CHILD_ENV, "1")
            .env("TILT3D_WIRE_ROOT", &group.ipc.root_path)
            .env("TILT3D_WIRE_PREFIX", &group.ipc.prefix),
    );

    let (mut n_scan, mut n_tt, mut n_pose, mut n_tile) = (0, 0, 0, 0);
    let deadline = Instant::now() + Duration::from_secs(15);
    let mut expected_tile = Box::new(<GridTile as bytemuck::Zeroable>::zeroed());
    while Instant::now() < deadline && (n_scan < 5 || n_tt < 5 || n_pose < 5 || n_tile < 3) {
        scans
            .drain(|p| {
                assert_eq!(*p, scan(p.seq), "scan {} altered in transit", p.seq);
                n_scan += 1;
            })
            .unwrap();
        tts.drain(|s| {
            assert_eq!(*s, turntable(s.seq));
            n_tt += 1;
        })
        .unwrap();
        poses
            .drain(|s| {
                assert_eq!(*s, pose(s.seq));
                n_pose += 1;
            })
            .unwrap();
        tiles
            .drain(|t| {
                *expected_tile = <GridTile as bytemuck::Zeroable>::zeroed();
                tile_fill(t.seq, &mut expected_tile);
                assert!(*t == *expected_tile, "tile {} altered in transit", t.seq);
                n_tile += 1;
            })
            .unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    child.signal(9);
    let _ = child.wait_timeout(Duration::from_secs(5));
    assert!(n_scan >= 5 && n_tt >= 5 && n_pose >= 5 && n_tile >= 3, "received {n_scan} {n_tt} {n_pose} {n_tile}");
}

/// Same size and alignment as `ScanPacket` but an older wire version: what
/// a process built from an older commit would open the service with.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("tilt3d.ScanPacket.v0")]
struct ScanPacketV0 {
    words: [u64; 108],
}

#[test]
fn a_different_wire_version_is_refused_with_a_clear_error() {
    assert_eq!(std::mem::size_of::<ScanPacketV0>(), std::mem::size_of::<ScanPacket>());
    let group = TestGroup::new("wirever");
    let new = Ipc::new("scanner", &group.ipc).unwrap();
    let _producer = new.producer::<ScanPacket>(services::SCAN).unwrap();
    let old = Ipc::new("mapper-old", &group.ipc).unwrap();
    let err = match old.consumer::<ScanPacketV0>(services::SCAN) {
        Ok(_) => panic!("an old wire format connected silently"),
        Err(e) => e,
    };
    assert!(matches!(err, IpcError::WireMismatch { .. }), "{err:?}");
    let msg = err.to_string();
    assert!(msg.contains("tilt3d/scan") && msg.contains("different wire format"), "{msg}");
}
