//! The mapper's IPC loop. One wake-up per scan: the WaitSet sleeps on the
//! scan listener (with a deadline of `ipc.deadline_ms`); when it fires, the
//! turntable and pose samples the scan needs are already queued, so they are
//! drained first, then every queued scan in order.
//!
//! Replayable: the samples go through a [`StateGate`], which hands each scan
//! exactly the samples stamped up to its last beam, and forgetting runs on
//! the scans' stamps (inside the mapping core), so the map is a function of
//! the scans fed and the samples recorded, not of arrival timing
//! (`tilt3d-replay FILE.mcap` feeds a recording the same way). What still
//! depends on timing is counted: degraded mode (in each verdict), shed
//! scans (no tile for them), and the gate's late / early samples
//! (mapper_stats.json).

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use iceoryx2::prelude::CallbackProgression;
use tilt3d_common::clock::{monotonic_ns, thread_cpu_ns};
use tilt3d_common::config::RobotConfig;
use tilt3d_common::heartbeat::HeartbeatPublisher;
use tilt3d_common::ipc::Ipc;
use tilt3d_common::stats::{LatencyHistogram, LatencySummary};
use tilt3d_mapper::edge_filter::RejectReason;
use tilt3d_mapper::state_gate::{GateCounters, StateGate, cut_pose, cycle_verdict, fill_cycle_tile};
use tilt3d_mapper::{BeamLog, Mapper};
use tilt3d_shared_types::{FlatnessVerdict, GridTile, PoseStamped, ScanPacket, TurntableState, services};

use crate::resume::{self, ResumePoint};

pub struct Options {
    pub beam_log_scans: usize,
    pub fresh: bool,
    pub inject_delay: Duration,
}

/// Scans kept when the mapper has fallen behind: older ones are shed
/// (counted) so the map and the verdict stay current. The replay of the
/// scanner's history after a restart is exempt: those scans are the ones
/// the map is missing.
const MAX_BACKLOG_SCANS: usize = 3;

/// Overload policy (issue 7): a scan whose processing exceeds the cycle
/// budget switches the mapper to degraded mode (far-cell smoothing deferred,
/// the front strip always computed) until a scan fits in half the budget.
/// If even that falls behind, the backlog beyond [`MAX_BACKLOG_SCANS`] is
/// shed. Every overrun and shed scan is counted in the heartbeat.
struct Overload {
    budget_ns: u64,
    overruns: u64,
}

impl Overload {
    fn after_scan(&mut self, mapper: &mut Mapper, took_ns: u64, backlog: usize) {
        if took_ns > self.budget_ns || backlog > 1 {
            if took_ns > self.budget_ns {
                self.overruns += 1;
            }
            if !mapper.is_degraded() {
                tracing::warn!(
                    took_ms = took_ns as f64 * 1e-6,
                    backlog,
                    "cycle overrun: degrading (far-cell smoothing deferred)"
                );
            }
            mapper.set_degraded(true);
        } else if mapper.is_degraded() && took_ns < self.budget_ns / 2 {
            tracing::info!("load back within budget: full smoothing again");
            mapper.set_degraded(false);
        }
    }
}

pub fn run(cfg: &RobotConfig, opts: Options) -> Result<()> {
    let ipc = Ipc::new("mapper", &cfg.ipc)?;
    let scans = ipc.consumer::<ScanPacket>(services::SCAN)?;
    let table = ipc.consumer::<TurntableState>(services::TURNTABLE_STATE)?;
    let poses = ipc.consumer::<PoseStamped>(services::POSE)?;
    let mut tiles = ipc.producer::<GridTile>(services::MAP_TILE)?;
    let mut verdicts = ipc.producer::<FlatnessVerdict>(services::FLATNESS)?;
    let mut heartbeat = HeartbeatPublisher::new(&ipc)?;

    let mut mapper = Mapper::new(cfg)?;
    let ckpt_path = cfg.mapper.checkpoint_path.clone();
    let resume_at = if opts.fresh {
        ResumePoint::default()
    } else {
        resume::resume(&mut mapper, &ckpt_path, cfg.mapper.on_incompatible_checkpoint)?
    };
    let mut beam_log = (opts.beam_log_scans > 0).then(BeamLog::new);
    let mut gate = StateGate::default();

    let waitset = ipc.waitset()?;
    let deadline = Duration::from_millis(cfg.ipc.deadline_ms);
    let guard = waitset.attach_deadline(scans.listener(), deadline).context("attaching the scan listener")?;

    let mut latency = Latencies::default();
    let mut overload = Overload { budget_ns: (cfg.mapper.cycle_budget_ms * 1e6) as u64, overruns: 0 };
    let checkpoint_period = Duration::from_secs_f64(cfg.mapper.checkpoint_period_s);
    let mut last_checkpoint = Instant::now();
    let mut checkpoints = resume::CheckpointWriter::spawn(ckpt_path.clone())?;
    let mut checkpoints_busy = 0u64;
    let (mut tile_seq, mut verdict_seq) = (0u64, 0u64);
    let (mut skipped_replayed, mut missed_deadlines, mut producer_restarts) = (0u64, 0u64, 0u64);
    let (mut tile_known, mut tile_obstacles) = (0u64, 0u64);
    let mut last_done = resume_at;
    let (mut first_batch, mut shed_scans) = (true, 0u64);
    let (mut checkpoint_failures, mut export_failures) = (0u64, 0u64);
    let mut scan_batch: Vec<ScanPacket> = Vec::with_capacity(cfg.ipc.scan_history + 4);

    // The loop's counters for mapper_stats.json, as they stand.
    macro_rules! loop_stats {
        () => {
            LoopStats {
                scans_total: last_done.scans_processed_total,
                overruns: overload.overruns,
                shed_scans,
                missed_deadlines,
                checkpoints_busy,
                gate: *gate.counters(),
            }
        };
    }

    tracing::info!(deadline_ms = cfg.ipc.deadline_ms, "mapper running: waiting for scans");
    loop {
        let mut woke_by_scan = false;
        let mut missed = false;
        let result = waitset.wait_and_process_once_with_timeout(
            |id| {
                if id.has_event_from(&guard) {
                    woke_by_scan = true;
                }
                if id.has_missed_deadline(&guard) {
                    missed = true;
                }
                CallbackProgression::Continue
            },
            deadline * 2,
        );
        match result {
            Ok(
                iceoryx2::waitset::WaitSetRunResult::TerminationRequest
                | iceoryx2::waitset::WaitSetRunResult::Interrupt,
            ) => break,
            Ok(_) => {}
            Err(e) => {
                tracing::error!(error = ?e, "waitset failed");
                break;
            }
        }
        let events = scans.take_events();
        if events.producer_dead || events.producer_created {
            producer_restarts += 1;
            tracing::warn!(
                dead = events.producer_dead,
                created = events.producer_created,
                "scanner restarted: its sequence starts over"
            );
        }
        if missed && !woke_by_scan {
            missed_deadlines += 1;
            tracing::warn!(
                deadline_ms = cfg.ipc.deadline_ms,
                "no scan within the deadline: checking for dead processes"
            );
            ipc.cleanup_dead_nodes();
        }

        // State first: every beam of the queued scans is then inside the
        // histories (the scanner publishes a scan ~15 ms after its last beam).
        table.drain(|s| gate.queue_turntable(&mut mapper, s))?;
        poses.drain(|p| gate.queue_pose(&mut mapper, p))?;
        scan_batch.clear();
        scans.drain(|s| {
            if scan_batch.len() < scan_batch.capacity() {
                scan_batch.push(*s);
            }
        })?;

        let backlog = scan_batch.len();
        let mut first = 0;
        if !first_batch && backlog > MAX_BACKLOG_SCANS {
            first = backlog - MAX_BACKLOG_SCANS;
            shed_scans += first as u64;
            tracing::warn!(shed = first, backlog, "mapper behind: shedding the oldest scans to stay current");
        }
        if backlog > 0 {
            first_batch = false;
        }
        let mut woken = true;
        for scan in &scan_batch[first..] {
            // A restarted mapper receives the scanner's history: skip what
            // its checkpoint already holds.
            if scan.host_receive_stamp_ns <= resume_at.last_receive_stamp_ns {
                skipped_replayed += 1;
                continue;
            }
            let t0 = monotonic_ns();
            let cpu0 = thread_cpu_ns();
            if woken {
                // Only the batch's first scan: the later ones also waited
                // for the scans before them.
                latency.wake.record_ns(t0.saturating_sub(scan.host_receive_stamp_ns));
                woken = false;
            }
            if !opts.inject_delay.is_zero() {
                std::thread::sleep(opts.inject_delay);
            }
            let report = gate.feed_scan(&mut mapper, scan);
            if let Some(report) = report
                && let Some(log) = beam_log.as_mut()
                && log.rows() < opts.beam_log_scans
            {
                let _ = log.push(report);
            }
            let report_stamp_ns = report.map(|r| r.last_beam_stamp_ns);
            last_done = ResumePoint {
                last_receive_stamp_ns: scan.host_receive_stamp_ns,
                last_seq: scan.seq,
                scans_processed_total: last_done.scans_processed_total + 1,
            };
            let cut = cut_pose(&mapper, report_stamp_ns);
            tiles.publish_with(|t| {
                fill_cycle_tile(&mapper, cut.as_ref(), scan, t);
                if cut.is_some() {
                    tile_known =
                        t.elevation_steps.iter().filter(|&&e| e != tilt3d_shared_types::ELEVATION_UNKNOWN).count()
                            as u64;
                    tile_obstacles = t.obstacle.iter().filter(|&&o| o >= 1).count() as u64;
                }
                t.seq = tile_seq;
                t.stamp_ns = monotonic_ns();
            })?;
            tile_seq += 1;
            let mut v = cycle_verdict(&mapper, cut.as_ref(), Some(scan));
            v.seq = verdict_seq;
            v.stamp_ns = monotonic_ns();
            verdicts.publish(&v)?;
            verdict_seq += 1;
            latency.receive_to_publish.record_ns(v.stamp_ns.saturating_sub(scan.host_receive_stamp_ns));
            latency.processing.record_ns(v.stamp_ns.saturating_sub(t0));
            latency.processing_cpu.record_ns(thread_cpu_ns().saturating_sub(cpu0));
            overload.after_scan(&mut mapper, monotonic_ns() - t0, backlog);
        }
        if missed && !woke_by_scan {
            // No scan: navigation still gets a verdict every deadline (it
            // reads "unknown" for ground it has no data for), at the newest
            // pose received, which stays queued for the next scan.
            let mut v = cycle_verdict(&mapper, gate.newest_pose().as_ref(), None);
            v.seq = verdict_seq;
            v.stamp_ns = monotonic_ns();
            verdicts.publish(&v)?;
            verdict_seq += 1;
        }

        if let Some(outcome) = checkpoints.poll() {
            match outcome {
                Ok(took) => latency.checkpoint_write.record_ns(took.as_nanos() as u64),
                Err(e) => {
                    checkpoint_failures += 1;
                    tracing::error!(error = %format!("{e:#}"), "checkpoint failed");
                }
            }
        }
        if last_checkpoint.elapsed() >= checkpoint_period {
            last_checkpoint = Instant::now();
            let started_ns = monotonic_ns();
            match checkpoints.submit(&mapper, last_done) {
                Ok(true) => latency.checkpoint.record_ns(monotonic_ns().saturating_sub(started_ns)),
                Ok(false) => {
                    // The disk is slower than the period: the next one tries again.
                    checkpoints_busy += 1;
                    tracing::debug!("checkpoint skipped: the last one is still being written");
                }
                Err(e) => {
                    checkpoint_failures += 1;
                    tracing::error!(error = %format!("{e:#}"), "checkpoint failed");
                }
            }
        }
        if tilt3d_common::signals::take_usr1()
            && let Err(e) = write_export(&mapper, cfg, beam_log.as_ref(), &latency, loop_stats!())
        {
            export_failures += 1;
            tracing::error!(error = %format!("{e:#}"), "map export failed");
        }
        let c = *mapper.counters();
        let lat = latency.receive_to_publish.summary();
        heartbeat.tick(&[
            ("scans", last_done.scans_processed_total),
            ("cells", tile_known),
            ("obstacle_cells", tile_obstacles),
            ("latency_p50_us", lat.p50_us),
            ("latency_p99_us", lat.p99_us),
            ("latency_max_us", lat.max_us),
            ("dropped_state", c.beams_state_missing),
            ("daf_rejected", c.beams_daf_rejected),
            ("seq_breaks", c.seq_breaks),
            ("bad_packets", c.bad_packets),
            ("overruns", overload.overruns),
            ("shed_scans", shed_scans),
            ("degraded_scans", c.degraded_scans),
            ("missed_deadlines", missed_deadlines),
            ("producer_restarts", producer_restarts),
            ("replay_skipped", skipped_replayed),
            ("checkpoint_failures", checkpoint_failures),
            ("export_failures", export_failures),
        ])?;
    }

    tracing::info!("stopping: last scan, checkpoint, map export");
    gate.release_all(&mut mapper);
    if let Some(report) = mapper.flush()
        && let Some(log) = beam_log.as_mut()
        && log.rows() < opts.beam_log_scans
    {
        let _ = log.push(report);
    }
    let (last_write, mut checkpoint_buf) = checkpoints.finish();
    if let Some(Err(e)) = last_write {
        // The final checkpoint below supersedes it.
        tracing::warn!(error = %format!("{e:#}"), "the last periodic checkpoint failed");
    }
    // Both are attempted; either failing makes the exit non-zero, naming what is missing.
    let checkpoint = resume::save(&mapper, last_done, &ckpt_path, &mut checkpoint_buf);
    let export = write_export(&mapper, cfg, beam_log.as_ref(), &latency, loop_stats!());
    match (checkpoint, export) {
        (Ok(()), Ok(())) => Ok(()),
        (Err(c), Ok(())) => Err(c.context("the final checkpoint was not written")),
        (Ok(()), Err(x)) => Err(x.context("the final map export was not written")),
        (Err(c), Err(x)) => {
            Err(x.context(format!("the final map export was not written, nor the final checkpoint ({c:#})")))
        }
    }
}

/// The loop's latency histograms for mapper_stats.json: scan i+1 received
/// (the scanner's stamp) → verdict of scan i published, split into the
/// part before the loop takes the scan (transport and wake-up: the host's
/// scheduling) and the loop's own work (state, mapping, tile, verdict).
#[derive(Default)]
struct Latencies {
    receive_to_publish: LatencyHistogram,
    wake: LatencyHistogram,
    processing: LatencyHistogram,
    /// The same work in this thread's CPU time: what the loop costs, without
    /// the time it was preempted (by the higher-priority processes on its
    /// core, the simulator among them) or stolen by the host.
    processing_cpu: LatencyHistogram,
    /// The periodic checkpoint's part in the loop (encoding the image and
    /// handing it to the writer thread): one longer than the cycle's slack
    /// would delay the next scan.
    checkpoint: LatencyHistogram,
    /// Its write, fsync and rename on the writer thread (off the loop).
    checkpoint_write: LatencyHistogram,
}

/// Counters of the process loop (not the mapping core) for mapper_stats.json.
#[derive(Debug, Clone, Copy, Default)]
struct LoopStats {
    scans_total: u64,
    overruns: u64,
    shed_scans: u64,
    missed_deadlines: u64,
    /// Periodic checkpoints skipped because the last one was still being written.
    checkpoints_busy: u64,
    gate: GateCounters,
}

/// mapper_stats.json: the loop's latencies and the mapping core's and the
/// loop's counters.
#[derive(serde::Serialize)]
struct MapperStats {
    latency_receive_to_publish_us: LatencySummary,
    latency_receive_to_wake_us: LatencySummary,
    latency_processing_us: LatencySummary,
    processing_cpu_us: LatencySummary,
    latency_checkpoint_us: LatencySummary,
    checkpoint_write_us: LatencySummary,
    scans_received: u64,
    /// Over every instance (the resume point's count).
    scans_processed: u64,
    scans_processed_this_instance: u64,
    beams_used: u64,
    beams_no_echo: u64,
    beams_daf_rejected: u64,
    beams_rejected_by_reason: RejectedByReason,
    beams_unused: u64,
    beams_state_missing: u64,
    seq_breaks: u64,
    bad_packets: u64,
    degraded_scans: u64,
    overruns: u64,
    shed_scans: u64,
    missed_deadlines: u64,
    checkpoints_skipped_busy: u64,
    late_state_samples: u64,
    late_state_samples_needed: u64,
    early_release_scans: u64,
    state_queue_overflows: u64,
}

/// The filter's rejections by [`RejectReason`].
#[derive(serde::Serialize)]
struct RejectedByReason {
    daf: u64,
    mixed: u64,
    pulse: u64,
    isolated: u64,
}

impl MapperStats {
    fn new(mapper: &Mapper, latency: &Latencies, l: &LoopStats) -> Self {
        let c = mapper.counters();
        let by = |r: RejectReason| c.rejected_by_reason[r as usize];
        Self {
            latency_receive_to_publish_us: latency.receive_to_publish.summary(),
            latency_receive_to_wake_us: latency.wake.summary(),
            latency_processing_us: latency.processing.summary(),
            processing_cpu_us: latency.processing_cpu.summary(),
            latency_checkpoint_us: latency.checkpoint.summary(),
            checkpoint_write_us: latency.checkpoint_write.summary(),
            scans_received: c.scans_received,
            scans_processed: l.scans_total,
            scans_processed_this_instance: c.scans_processed,
            beams_used: c.beams_used,
            beams_no_echo: c.beams_no_echo,
            beams_daf_rejected: c.beams_daf_rejected,
            beams_rejected_by_reason: RejectedByReason {
                daf: by(RejectReason::Daf),
                mixed: by(RejectReason::Mixed),
                pulse: by(RejectReason::Pulse),
                isolated: by(RejectReason::Isolated),
            },
            beams_unused: c.beams_unused,
            beams_state_missing: c.beams_state_missing,
            seq_breaks: c.seq_breaks,
            bad_packets: c.bad_packets,
            degraded_scans: c.degraded_scans,
            overruns: l.overruns,
            shed_scans: l.shed_scans,
            missed_deadlines: l.missed_deadlines,
            checkpoints_skipped_busy: l.checkpoints_busy,
            late_state_samples: l.gate.late_samples,
            late_state_samples_needed: l.gate.late_samples_needed,
            early_release_scans: l.gate.early_release_scans,
            state_queue_overflows: l.gate.queue_overflows,
        }
    }
}

/// Replaces the export directory whole (map, beam decisions, stats): a
/// reader sees the previous export or this one, never a mix.
fn write_export(
    mapper: &Mapper,
    cfg: &RobotConfig,
    beams: Option<&BeamLog>,
    latency: &Latencies,
    l: LoopStats,
) -> Result<()> {
    let staged = tilt3d_files::StagedDir::begin(&cfg.mapper.export_dir)?;
    let dir = staged.path();
    let stamp = monotonic_ns();
    mapper.export_map(dir, stamp)?;
    if let Some(log) = beams {
        log.write(dir)?;
    }
    let stats = MapperStats::new(mapper, latency, &l);
    let stats = format!("{}\n", serde_json::to_string_pretty(&stats)?);
    tilt3d_files::write_atomic(&dir.join("mapper_stats.json"), stats.as_bytes())?;
    staged.commit()?;
    tracing::info!(dir = %cfg.mapper.export_dir.display(), "map export written");
    Ok(())
}
