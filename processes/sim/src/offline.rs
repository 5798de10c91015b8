//! The offline run: the whole robot in simulated time, as fast as the CPU
//! allows, through the same code the robot runs.
//!
//! Per 40 ms query cycle (docs/system.md §1): the scan that completes after the
//! request is measured beam by beam at each beam's own time
//! ([`SimScanner`]), encoded into the B0 telegram the LMS291 would send,
//! possibly corrupted on the wire (`crc_error_rate`), fed through the
//! scanner's streaming decoder, turned into a `ScanPacket` and stamped by
//! the scanner's timestamp model, then handed to the mapping pipeline
//! ([`tilt3d_mapper::Mapper`]). Between scans, the turntable controller
//! (the robot's [`TurntableController`]) ticks at its state rate against the
//! stepper model, whose true angles (after backlash) the ray caster uses,
//! and the base's sensors feed the robot's dead reckoning, whose pose —
//! drift included — is what the mapper gets.
//!
//! Before scenario time 0 the table is brought to its program's start
//! point (a MoveTo at full speed: the pre-roll), then the program starts at
//! t = 0 together with the robot's motion and the scans.

use std::path::PathBuf;
use std::sync::Arc;

use rand::Rng;
use tilt3d_config::{RobotConfig, TurntableSegment};
use tilt3d_mapper::{BeamLog, Mapper, read_map_export};
use tilt3d_pose::{DeadReckoner, DeadReckoningSettings, StartPose};
use tilt3d_scanner::clock::{scan_span_ns, stamp_scan, transfer_time_ns};
use tilt3d_scanner::codec::{MAX_TELEGRAM_BYTES, Reply, ScanGeometry};
use tilt3d_scanner::scan::{ScanFormat, fill_scan_packet};
use tilt3d_scanner::stream::{DecoderEvent, Direction, RejectCause, StreamDecoder};
use tilt3d_shared_types::{LMS_REVOLUTION_NS, ScanPacket, TurntableCommand, TurntableCommandKind};
use tilt3d_sim_devices::base::{BaseNoise, BaseSensorModel};
use tilt3d_sim_devices::lms291::{ScanEncoding, encode_measured_scan, scan_timing};
use tilt3d_sim_devices::stepper::{SharedStepper, StepperConfig, StepperModel};
use tilt3d_sim_devices::{BaseTruth, Echo, RangeSource};
use tilt3d_turntable::{ControllerSettings, TurntableController};

use crate::metrics::{Metrics, RunCounts, TruthLog, score};
use crate::motion::BaseMotion;
use crate::rng::{Purpose, stream};
use crate::scenario::Scenario;
use crate::sensor::SimScanner;
use crate::world::World;

/// Baud rate of the simulated link (docs/system.md §1: the 25 Hz cycle needs 500 k).
pub const LINK_BAUD: u32 = 500_000;
/// Rate of the base's sensor samples, Hz (tilt3d-pose protocol: 100 Hz).
pub const BASE_RATE_HZ: u64 = 100;
/// Interval of the recorded robot paths, ns.
const PATH_EVERY_NS: u64 = 200_000_000;

#[derive(Debug, thiserror::Error)]
pub enum OfflineError {
    #[error("robot configuration: {0}")]
    Config(String),
    #[error("turntable program refused: {0}")]
    Program(String),
    #[error(transparent)]
    Mapper(#[from] tilt3d_mapper::MapperError),
    #[error(transparent)]
    Npy(#[from] tilt3d_mapper::npy::NpyError),
    #[error(transparent)]
    File(#[from] tilt3d_files::FileError),
    #[error(transparent)]
    Render(#[from] tilt3d_render::RenderError),
}

/// What the offline run writes and with which robot configuration.
#[derive(Debug, Clone)]
pub struct OfflineOptions {
    pub out_dir: PathBuf,
    /// The robot's configuration (mapping parameters); the scenario's mount
    /// and turntable program replace those sections.
    pub robot: RobotConfig,
    /// Write map.png next to the export.
    pub write_png: bool,
}

impl OfflineOptions {
    pub fn new(out_dir: impl Into<PathBuf>) -> Self {
        Self { out_dir: out_dir.into(), robot: RobotConfig::default(), write_png: true }
    }
}

/// The result of a run (also written to `metrics.json`).
#[derive(Debug, Clone)]
pub struct OfflineRun {
    pub metrics: Metrics,
    pub out_dir: PathBuf,
}

/// The table's start point: where [`IdealTurntable`] begins.
fn program_start(program: &[TurntableSegment]) -> (f64, f64) {
    match program.first() {
        Some(&TurntableSegment::Hold { pan_deg, pitch_deg, .. }) => (pan_deg, pitch_deg),
        Some(&TurntableSegment::Nod { pan_deg, pitch_max_deg, .. }) => (pan_deg, pitch_max_deg),
        Some(&TurntableSegment::Sweep { pitch_deg, pan_min_deg, .. }) => (pan_min_deg, pitch_deg),
        None => (0.0, 0.0),
    }
}

/// Appends a report's beam row and the truth row of the same scan.
fn record(
    report: &tilt3d_mapper::ScanReport,
    beam_log: &mut BeamLog,
    truth_log: &mut TruthLog,
    pending: &mut Vec<PendingTruth>,
    counts: &mut RunCounts,
) -> Result<(), OfflineError> {
    beam_log.push(report)?;
    counts.scans_mapped += 1;
    let c = &report.counts;
    counts.beams_unused_no_state_at_beam_time += u64::from(c.state_missing);
    counts.beams_unused_beyond_map_range += u64::from(c.beyond_range);
    counts.beams_unused_outside_height_band += u64::from(c.outside_band);
    counts.beams_unused_bad_attitude += u64::from(c.bad_attitude);
    if let Some(k) = pending.iter().position(|p| p.seq == report.seq) {
        let p = pending.remove(k);
        truth_log.seq.push(p.seq as u32);
        truth_log.range_cm.extend_from_slice(&p.range_cm);
        truth_log.label.extend_from_slice(&p.label);
    }
    pending.retain(|p| p.seq > report.seq);
    Ok(())
}

/// Truth of a scan waiting for its report (which comes one scan late).
struct PendingTruth {
    seq: u64,
    range_cm: Vec<f32>,
    label: Vec<u8>,
}

/// Runs `job(i)` for every i in 0..`jobs` on two worker threads (this
/// machine kind's cores) and returns the results in job order. Each offline
/// run is single-threaded and deterministic, so the results are those of
/// running the jobs one after the other: the experiments' examples sweep
/// seeds and settings with it.
pub fn run_on_two_cores<T: Send>(jobs: usize, job: impl Fn(usize) -> T + Sync) -> Vec<T> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results = std::sync::Mutex::new(Vec::with_capacity(jobs));
    std::thread::scope(|sc| {
        for _ in 0..2 {
            sc.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    if i >= jobs {
                        break;
                    }
                    let r = job(i);
                    results.lock().unwrap_or_else(std::sync::PoisonError::into_inner).push((i, r));
                }
            });
        }
    });
    let mut results = results.into_inner().unwrap_or_else(std::sync::PoisonError::into_inner);
    results.sort_by_key(|r| r.0);
    results.into_iter().map(|(_, r)| r).collect()
}

/// Runs `scenario` offline and writes every output into `opts.out_dir`,
/// replaced whole when the run is complete (a failed or killed run leaves the
/// previous outputs as they were). Where the outputs go is checked before
/// anything is simulated.
pub fn run_offline(scenario: &Scenario, opts: &OfflineOptions) -> Result<OfflineRun, OfflineError> {
    let staged = tilt3d_files::StagedDir::begin(&opts.out_dir)?;
    let mut cfg = opts.robot.clone();
    cfg.mount = scenario.mount;
    let program = scenario.program();
    cfg.turntable.program = program.clone();
    let limits = cfg.turntable.limits;
    let cfg = cfg.validated("offline robot configuration").map_err(|e| OfflineError::Config(e.to_string()))?;

    // Clocks: run time 0 = start of the pre-roll; scenario t = 0 at `epoch`.
    let cycle_ns = u64::from(cfg.scanner.cycle_ms) * 1_000_000;
    let (pan0, pitch0) = program_start(&program);
    let travel_s = (pan0.abs() / limits.pan_max_speed_dps).max(pitch0.abs() / limits.pitch_max_speed_dps);
    let preroll_cycles = ((travel_s + 1.0) * 1e9 / cycle_ns as f64).ceil() as u64;
    let epoch = preroll_cycles * cycle_ns;
    let end = epoch + (scenario.duration_s * 1e9).round() as u64;

    let world = Arc::new(World::from_scenario(scenario));
    let base = Arc::new(BaseMotion::from_scenario(scenario, epoch));
    let stepper = SharedStepper::new(StepperModel::new(StepperConfig::from_limits(&limits), 0));
    let settings = ControllerSettings::from_config(&cfg.turntable);
    let mut table = TurntableController::new(settings, limits, program.clone(), false, stepper.clone())
        .map_err(|e| OfflineError::Program(e.to_string()))?;
    let mut scanner = SimScanner::new(
        world.clone(),
        base.clone(),
        Arc::new(stepper.clone()),
        scenario.mount,
        scenario.scanner,
        scenario.seed,
        epoch,
    );
    let mut mapper = Mapper::new(&cfg)?;
    let start = base.sample_at(0);
    let mut reckoner = DeadReckoner::new(
        DeadReckoningSettings::from_config(&cfg.pose),
        StartPose { x_m: start.x_m, y_m: start.y_m, z_m: start.z_m, heading_deg: start.heading_deg },
    );
    let noise = scenario.robot.noise;
    let mut sensors = BaseSensorModel::new(
        BaseNoise {
            odometry_scale: noise.odometry_scale,
            gyro_drift_dps: noise.gyro_drift_dps,
            tilt_sigma_deg: noise.tilt_sigma_deg,
        },
        stream(scenario.seed, Purpose::BaseSensors),
        0,
    );
    let encoding = ScanEncoding::default();
    let mut wire_rng = stream(scenario.seed, Purpose::Telegram);

    let geometry =
        ScanGeometry::from_degrees(u32::from(scenario.scanner.field_of_view_deg()), scenario.scanner.resolution_deg)
            .ok_or_else(|| {
                OfflineError::Config(format!("no LMS291 variant has {}° resolution", scenario.scanner.resolution_deg))
            })?;
    let format = ScanFormat { geometry, ..ScanFormat::default() };
    let n_beams = geometry.value_count();
    let period_ns = u64::from(geometry.interlace()) * LMS_REVOLUTION_NS;
    let span_ns = scan_span_ns(geometry);
    let mut decoder = StreamDecoder::new(Direction::FromDevice);
    let mut telegram = [0u8; MAX_TELEGRAM_BYTES];
    let mut echoes = vec![Echo::OutOfRange; n_beams];
    let mut packet = ScanPacket::zeroed();

    let mut counts = RunCounts::default();
    let mut beam_log = BeamLog::new();
    let mut truth_log = TruthLog { width: n_beams, ..TruthLog::default() };
    let mut pending: Vec<PendingTruth> = Vec::with_capacity(4);
    let mut path_est: Vec<[f32; 3]> = Vec::new();
    let mut path_true: Vec<[f32; 3]> = Vec::new();

    let tick_ns = settings.tick_ns.max(1);
    let base_ns = 1_000_000_000 / BASE_RATE_HZ;
    let (mut next_tick, mut next_base, mut next_path) = (0u64, 0u64, epoch);
    let mut program_started = false;
    let mut last_pose = None;
    table.step(0);
    table.handle_command(&TurntableCommand {
        kind: TurntableCommandKind::MoveTo as u32,
        _reserved: 0,
        pan_deg: pan0,
        pitch_deg: pitch0,
        pan_speed_dps: 0.0,
        pitch_speed_dps: 0.0,
    });

    let mut k = 0u64;
    loop {
        let t_req = epoch + k * cycle_ns;
        if t_req >= end {
            break;
        }
        // The first scan whose last beam comes after the request (the
        // mirror has turned since run time 0).
        let s = if t_req >= span_ns { (t_req - span_ns) / period_ns + 1 } else { 0 };
        let timing = scan_timing(geometry, 0, s);
        let last = timing.last_beam_stamp_ns;
        let bytes_on_wire = 4 + 1 + 2 + 2 * n_beams + 1 + 2;
        let host_rx = last + transfer_time_ns(bytes_on_wire, LINK_BAUD);

        // Everything that happens up to the telegram's arrival.
        while next_tick <= host_rx || next_base <= host_rx {
            if next_tick <= next_base {
                if !program_started && next_tick >= epoch {
                    table.handle_command(&TurntableCommand {
                        kind: TurntableCommandKind::RunProgram as u32,
                        _reserved: 0,
                        pan_deg: 0.0,
                        pitch_deg: 0.0,
                        pan_speed_dps: 0.0,
                        pitch_speed_dps: 0.0,
                    });
                    program_started = true;
                }
                let state = table.step(next_tick);
                counts.turntable_states += 1;
                let _ = mapper.push_turntable(&state);
                next_tick += tick_ns;
            } else {
                let truth = base.sample_at(next_base);
                let sample = sensors.read(&truth, next_base);
                match reckoner.update(&sample, next_base) {
                    Ok(pose) => {
                        counts.poses += 1;
                        let _ = mapper.push_pose(&pose);
                        if next_base >= next_path {
                            path_est.push([pose.x_m as f32, pose.y_m as f32, pose.heading_deg as f32]);
                            path_true.push([truth.x_m as f32, truth.y_m as f32, truth.heading_deg as f32]);
                            next_path += PATH_EVERY_NS;
                        }
                        last_pose = Some((pose, truth));
                    }
                    Err(_) => counts.poses_rejected += 1,
                }
                next_base += base_ns;
            }
        }

        // Measure, encode, maybe corrupt, decode.
        counts.scan_requests += 1;
        scanner.measure(&timing, &mut echoes);
        let len = encode_measured_scan(&echoes, &encoding, &mut telegram).unwrap_or(0);
        let corrupt_draw: f64 = wire_rng.random();
        let corrupt_at: usize = wire_rng.random_range(1..len.max(2));
        let corrupt_xor: u8 = wire_rng.random_range(1..=255);
        if corrupt_draw < scenario.scanner.crc_error_rate {
            telegram[corrupt_at] ^= corrupt_xor;
            counts.telegrams_corrupted += 1;
        }
        let mut input = &telegram[..len];
        let mut decoded = false;
        while let Some(ev) = decoder.decode(&mut input) {
            match ev {
                DecoderEvent::Telegram(t) => {
                    if let Ok(Reply::Scan(scan)) = Reply::decode(&t)
                        && fill_scan_packet(&scan, &format, &mut packet).is_ok()
                    {
                        decoded = true;
                    }
                }
                DecoderEvent::Rejected(RejectCause::BadCrc) => counts.decoder_rejected_bad_crc += 1,
                DecoderEvent::Rejected(_) => counts.decoder_rejected_other += 1,
                DecoderEvent::Ack | DecoderEvent::Nak => {}
            }
        }
        // The driver gives up on a telegram that never completes (reply timeout).
        if decoder.has_partial() {
            decoder.abort_partial();
            counts.decoder_rejected_other += 1;
        }
        if decoded {
            counts.scans_decoded += 1;
            packet.seq = k;
            stamp_scan(&mut packet, host_rx, host_rx, len, LINK_BAUD, 0);
            packet.publish_stamp_ns = host_rx;
            let t = scanner.last_truth();
            pending.push(PendingTruth { seq: k, range_cm: t.ranges().to_vec(), label: t.labels().to_vec() });
            if let Some(report) = mapper.process_scan(&packet) {
                record(report, &mut beam_log, &mut truth_log, &mut pending, &mut counts)?;
            }
        }
        k += 1;
    }
    if let Some(report) = mapper.flush() {
        record(report, &mut beam_log, &mut truth_log, &mut pending, &mut counts)?;
    }

    // Outputs.
    let dir = &staged.path().to_path_buf();
    let stamp = end;
    mapper.export_map(dir, stamp)?;
    beam_log.write(dir)?;
    let s = truth_log.seq.len();
    tilt3d_mapper::npy::write(&dir.join("truth_seq.npy"), &[s], &truth_log.seq)?;
    tilt3d_mapper::npy::write(&dir.join("truth_range_cm.npy"), &[s, n_beams], &truth_log.range_cm)?;
    tilt3d_mapper::npy::write(&dir.join("truth_label.npy"), &[s, n_beams], &truth_log.label)?;
    let flat = |p: &[[f32; 3]]| p.iter().flatten().copied().collect::<Vec<f32>>();
    tilt3d_mapper::npy::write(&dir.join("robot_path.npy"), &[path_est.len(), 3], &flat(&path_est))?;
    tilt3d_mapper::npy::write(&dir.join("truth_path.npy"), &[path_true.len(), 3], &flat(&path_true))?;

    counts.telegrams_lost = counts.scan_requests - counts.scans_decoded;
    let export = read_map_export(dir)?;
    let mut metrics = score(scenario, &world, &beam_log, &truth_log, &export, counts);
    if let Some((pose, truth)) = last_pose {
        metrics.final_position_error_m = (pose.x_m - truth.x_m).hypot(pose.y_m - truth.y_m);
        metrics.final_heading_error_deg = tilt3d_shared_types::wrap_deg(pose.heading_deg - truth.heading_deg).abs();
    }
    let json = serde_json::to_string_pretty(&metrics).unwrap_or_default();
    let mpath = dir.join("metrics.json");
    tilt3d_files::write_atomic(&mpath, (json + "\n").as_bytes())?;
    if opts.write_png {
        let path: Vec<[f64; 2]> = path_est.iter().map(|p| [f64::from(p[0]), f64::from(p[1])]).collect();
        let true_path: Vec<[f64; 2]> = path_true.iter().map(|p| [f64::from(p[0]), f64::from(p[1])]).collect();
        let overlay = tilt3d_render::Overlay {
            title: scenario.name.clone(),
            time_s: Some(scenario.duration_s),
            robot: Some(export.meta.robot),
            path,
            true_path,
        };
        let (img, _) = tilt3d_render::render(&tilt3d_render::MapLayers::from(&export), &overlay);
        img.write_png(&dir.join("map.png"))?;
    }
    staged.commit()?;
    Ok(OfflineRun { metrics, out_dir: opts.out_dir.clone() })
}
