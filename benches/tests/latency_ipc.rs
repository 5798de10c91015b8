//! The latency harness's subscription against real iceoryx2 services of an
//! isolated group: a stand-in scanner and mapper publish with the group's
//! QoS (the project's Producer), the bench collects. Asserts counts and the
//! DAF ordering, never timings.

use std::time::{Duration, Instant};

use tilt3d_bench::latency::collector::StageCollector;
use tilt3d_bench::latency::{CollectEnd, GroupSubscription, Tick};
use tilt3d_common::clock::monotonic_ns;
use tilt3d_common::ipc::Ipc;
use tilt3d_config::IpcConfig;
use tilt3d_shared_types::{FlatnessVerdict, GridTile, ScanPacket, services};

const SCANS: u64 = 30;

/// Scans every 10 ms; after scan k the tile and verdict of scan k−1, as
/// the mapper's one-scan DAF delay makes them.
fn stand_in_group(cfg: IpcConfig) {
    let ipc = Ipc::new("stand-in", &cfg).unwrap();
    let mut scans = ipc.producer::<ScanPacket>(services::SCAN).unwrap();
    let mut tiles = ipc.producer::<GridTile>(services::MAP_TILE).unwrap();
    let mut verdicts = ipc.producer::<FlatnessVerdict>(services::FLATNESS).unwrap();
    let mut prev_recv = None;
    for seq in 1..=SCANS {
        let recv = monotonic_ns();
        scans
            .publish_with(|p| {
                p.seq = seq;
                p.host_receive_stamp_ns = recv;
                p.publish_stamp_ns = monotonic_ns();
            })
            .unwrap();
        if let Some(prev) = prev_recv {
            tiles
                .publish_with(|t| {
                    t.scan_seq = seq - 1;
                    t.scan_receive_stamp_ns = prev;
                    t.stamp_ns = monotonic_ns();
                })
                .unwrap();
            verdicts
                .publish_with(|v| {
                    v.scan_seq = seq - 1;
                    v.scan_receive_stamp_ns = prev;
                    v.stamp_ns = monotonic_ns();
                })
                .unwrap();
        }
        prev_recv = Some(recv);
        std::thread::sleep(Duration::from_millis(10));
    }
    // Stay until the bench had time to drain (ports die with the node).
    std::thread::sleep(Duration::from_millis(300));
}

#[test]
fn subscription_collects_every_stage_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = IpcConfig {
        root_path: dir.path().join("iox2"),
        prefix: format!("{}test{}_", tilt3d_bench::RUN_PREFIX, std::process::id()),
        ..IpcConfig::default()
    };
    std::fs::create_dir_all(&cfg.root_path).unwrap();
    let ipc = Ipc::new("bench", &cfg).unwrap();
    // Subscribed before the producers exist: nothing is missed.
    let sub = GroupSubscription::new(&ipc).unwrap();
    let group = std::thread::spawn({
        let cfg = cfg.clone();
        move || stand_in_group(cfg)
    });
    let mut c = StageCollector::new(40_000_000, 5_000_000, 0);
    let end = sub
        .collect(&ipc, &mut c, Instant::now() + Duration::from_secs(20), |c| {
            if c.counts().scans == SCANS && c.counts().verdicts > 0 && c.counts().tiles > 0 {
                Tick::Stop("all scans in".into())
            } else {
                Tick::Continue
            }
        })
        .unwrap();
    group.join().unwrap();
    drop(sub);
    drop(ipc);
    tilt3d_bench::remove_run_shm(&cfg.prefix);
    assert_eq!(end, CollectEnd::Stopped("all scans in".into()));
    let n = c.counts();
    // the scan queue holds the scan history (32): none lost, none late
    assert_eq!(n.scans, SCANS);
    assert_eq!(n.lost_scans, 0);
    assert_eq!(n.bad_stamps, 0);
    // every tile's next scan was published before it, so it is always known
    assert_eq!(n.without_daf_successor, 0);
    let stages = c.stages();
    let count = |name: &str| stages.iter().find(|s| s.name == name).unwrap().summary.count;
    assert_eq!(count("scanner"), SCANS);
    assert_eq!(count("ipc_hop_scan"), SCANS);
    assert_eq!(count("cycle_period"), SCANS - 1);
    assert_eq!(count("mapper_tile"), n.tiles);
    assert_eq!(count("daf_delay"), n.tiles);
    assert_eq!(count("mapper_verdict"), n.verdicts);
}
