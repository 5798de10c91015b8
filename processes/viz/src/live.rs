//! The observer loop of `tilt3d-viz`: subscribes to the group's services
//! (read-only, like `tilt3d-status`), and logs everything to the channels.
//!
//! The WaitSet sleeps on the scan, tile and verdict listeners (the 200 Hz
//! turntable and 100 Hz pose streams are drained on those wake-ups, as the
//! mapper does, instead of waking 300 times a second), with a timeout so the
//! heartbeat and the shutdown check run when the group is quiet. The DAF
//! decisions for the point cloud come from a [`Mapper`] of its own run on
//! the same inputs (the mapper process publishes only tiles and verdicts),
//! fed through a [`StateGate`] as the mapper process feeds its own: the
//! mapping core is pure and deterministic, and the gate makes its result a
//! function of the samples' stamps, not of when they arrived, so it decides
//! what the mapper decided.
//!
//! Losses are counted, never silent: a gap in a stream's `seq` is messages
//! that left the subscriber's queue before viz drained it (safe overflow,
//! docs/iceoryx2-notes.md §1.7).

use std::time::{Duration, Instant};

use iceoryx2::prelude::CallbackProgression;
use iceoryx2::waitset::WaitSetRunResult;
use tilt3d_common::heartbeat::HeartbeatPublisher;
use tilt3d_common::ipc::{Ipc, IpcError};
pub use tilt3d_common::stats::SeqGaps;
use tilt3d_config::RobotConfig;
use tilt3d_mapper::Mapper;
use tilt3d_mapper::state_gate::StateGate;
use tilt3d_shared_types::{FlatnessVerdict, GridTile, PoseStamped, ScanPacket, TurntableState, services};

use crate::recording::VizChannels;

/// What the loop observed (heartbeat counters).
#[derive(Debug, Clone, Copy, Default)]
pub struct LiveCounters {
    pub scans: SeqGaps,
    pub table: SeqGaps,
    pub poses: SeqGaps,
    pub tiles: SeqGaps,
    pub verdicts: SeqGaps,
    pub wakeups: u64,
}

/// Runs until SIGINT/SIGTERM (or the WaitSet fails). `tick` is called after
/// every wake-up (e.g. to flush the recording).
pub fn run(
    cfg: &RobotConfig,
    channels: &mut VizChannels,
    mut tick: impl FnMut(&VizChannels),
    client_count: impl Fn() -> usize,
) -> Result<LiveCounters, IpcError> {
    let ipc = Ipc::new("viz", &cfg.ipc)?;
    let scans = ipc.consumer::<ScanPacket>(services::SCAN)?;
    let table = ipc.consumer::<TurntableState>(services::TURNTABLE_STATE)?;
    let poses = ipc.consumer::<PoseStamped>(services::POSE)?;
    let tiles = ipc.consumer::<GridTile>(services::MAP_TILE)?;
    let verdicts = ipc.consumer::<FlatnessVerdict>(services::FLATNESS)?;
    let mut heartbeat = HeartbeatPublisher::new(&ipc)?;
    let mut gate = StateGate::default();
    let mut mapper = match Mapper::new(cfg) {
        Ok(m) => Some(m),
        Err(e) => {
            tracing::error!(error = %e, "no mapping core for the point cloud: points are not drawn");
            None
        }
    };

    let waitset = ipc.waitset()?;
    let attach_err = |what: &str, e: &dyn std::fmt::Debug| IpcError::Service {
        service: what.to_string(),
        detail: format!("attaching to the WaitSet: {e:?}"),
    };
    let _g_scan = waitset.attach_notification(scans.listener()).map_err(|e| attach_err(services::SCAN, &e))?;
    let _g_tile = waitset.attach_notification(tiles.listener()).map_err(|e| attach_err(services::MAP_TILE, &e))?;
    let _g_verdict =
        waitset.attach_notification(verdicts.listener()).map_err(|e| attach_err(services::FLATNESS, &e))?;
    // Quiet group: the heartbeat still goes out, shutdown is still seen.
    let timeout = Duration::from_millis(cfg.ipc.heartbeat_ms.clamp(20, 500));

    let mut c = LiveCounters::default();
    let started = Instant::now();
    tracing::info!("viz observing the group");
    loop {
        // A signal that came before the node took over the handlers.
        if tilt3d_common::signals::termination_requested() {
            break;
        }
        let result = waitset.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout);
        match result {
            Ok(WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt) => break,
            Ok(_) => {}
            Err(e) => {
                tracing::error!(error = ?e, "waitset failed");
                break;
            }
        }
        c.wakeups += 1;
        for w in [scans.take_events(), tiles.take_events(), verdicts.take_events()] {
            if w.producer_dead {
                ipc.cleanup_dead_nodes();
            }
        }
        let _ = (table.take_events(), poses.take_events());

        // States first, as the mapper does: the gate then holds every sample a scan's bound covers.
        table.drain(|s| {
            c.table.see(s.seq);
            channels.log_turntable(s);
            if let Some(m) = mapper.as_mut() {
                gate.queue_turntable(m, s);
            }
        })?;
        poses.drain(|p| {
            c.poses.see(p.seq);
            channels.log_pose(p);
            if let Some(m) = mapper.as_mut() {
                gate.queue_pose(m, p);
            }
        })?;
        scans.drain(|s| {
            c.scans.see(s.seq);
            channels.log_scan(s);
            if let Some(m) = mapper.as_mut()
                && let Some(report) = gate.feed_scan(m, s)
            {
                channels.log_scan_report(report);
            }
        })?;
        tiles.drain(|t| {
            c.tiles.see(t.seq);
            channels.log_tile(t);
        })?;
        verdicts.drain(|v| {
            c.verdicts.see(v.seq);
            channels.log_verdict(v);
        })?;
        tick(channels);

        let k = channels.counters();
        heartbeat.tick(&[
            ("scans", k.scans),
            ("tiles", k.tiles),
            ("verdicts", k.verdicts),
            ("point_clouds", k.point_clouds),
            ("lost_scans", c.scans.lost),
            ("lost_table", c.table.lost),
            ("lost_poses", c.poses.lost),
            ("lost_tiles", c.tiles.lost),
            ("lost_verdicts", c.verdicts.lost),
            ("bad_scans", k.bad_scans),
            ("bad_poses", k.bad_poses),
            ("bad_table", k.bad_table_states),
            ("late_samples", gate.counters().late_samples),
            ("producer_restarts", c.scans.restarts + c.tiles.restarts),
            ("ws_clients", client_count() as u64),
            ("uptime_s", started.elapsed().as_secs()),
        ])?;
    }
    if let Some(m) = mapper.as_mut() {
        gate.release_all(m);
    }
    if let Some(m) = mapper.as_mut()
        && let Some(report) = m.flush()
    {
        channels.log_scan_report(report);
    }
    Ok(c)
}
