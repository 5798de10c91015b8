//! The per-scan mapping pipeline (docs/system.md §10): ranges → drop ≥ 8192 →
//! DAF (one-scan delay) → robot frame (Eq. 2) → world frame (Eq. 6–7) →
//! grid (Eq. 8) → median → Gaussian (Eq. 12) → gradient (Eq. 13) → obstacle
//! memory (Eq. 14); front strip and local tile on demand.
//!
//! **One scan of delay.** The DAF judges scan i with scan i+1 (Eq. 10), so
//! [`Mapper::process_scan`] with scan i+1 returns the report of scan i; the
//! first call returns `None`, and [`Mapper::flush`] returns the last scan's
//! report at the end of a run. Scans are neighbours only with consecutive
//! `seq` and the same beam layout (see [`crate::daf`] for the edge rules).
//! Each beam is transformed with the table angles and robot pose of its own
//! time ([`ScanPacket::beam_stamp_ns`], [`crate::history`]); since scan i is
//! processed when scan i+1 arrives, the histories already hold samples after
//! every beam of scan i.
//!
//! Nothing here allocates per scan in steady state: the lists are sized at
//! construction; only new chunks (exploring new ground) allocate.

use std::path::Path;

use nalgebra::{Matrix3, Vector3};
use tilt3d_config::{FilterKind, MountConfig, RobotConfig};
use tilt3d_shared_types::{
    FlatnessVerdict, GridTile, MAX_BEAMS, PoseStamped, RangeUnit, ScanPacket, StripState, TurntableState,
};

use crate::daf::{DafThreshold, DafVerdict, Motion, judge_beam, range_word_to_cm};
use crate::edge_filter::{EdgeAwareFilter, RejectReason};
use crate::error::MapperError;
use crate::error_budget::{ErrorInputs, height_error_cm_sc};
use crate::flatness::{PlanarPose, StripSummary, fill_tile, fill_tile_cells, fill_verdict, judge_strip};
use crate::frames::{RigidTransform, robot_to_world_sc, scanner_to_robot_sc};
use crate::grid::{ElevationGrid, GridScanStats, NearFilter};
use crate::history::{Cursor, History, PoseAt, PushError, StateMiss, TableAt};

/// Per-beam decision codes of `beams_decision.npy` (docs/interfaces.md).
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BeamDecision {
    /// Used for the map.
    Used = 0,
    /// No echo (value ≥ 8192).
    NoEcho = 1,
    /// Rejected by the DAF (Eq. 11).
    DafRejected = 2,
    /// Outside the map or otherwise unused (no state at the beam's time,
    /// beyond `grid.max_range_m`, outside the height band, no attitude).
    Unused = 3,
}

/// Beam counts of one scan.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BeamCounts {
    pub used: u32,
    pub no_echo: u32,
    pub daf_rejected: u32,
    /// Decision 3, all reasons; the reasons below add up to it.
    pub unused: u32,
    pub state_missing: u32,
    pub beyond_range: u32,
    pub outside_band: u32,
    pub bad_attitude: u32,
}

/// What processing one scan produced (delivered one scan late).
#[derive(Debug, Clone)]
pub struct ScanReport {
    pub seq: u64,
    pub first_beam_stamp_ns: u64,
    pub last_beam_stamp_ns: u64,
    pub host_receive_stamp_ns: u64,
    pub value_count: usize,
    /// The ranges as received.
    pub ranges: [u16; MAX_BEAMS],
    /// [`BeamDecision`] as u8 per beam.
    pub decisions: [u8; MAX_BEAMS],
    /// World point of each used beam, and of each DAF-rejected beam the map
    /// would have placed (within its range and height band), metres; NaN
    /// otherwise. The decision says which.
    pub points_world_m: [[f32; 3]; MAX_BEAMS],
    /// Eq. 4–5 height error budget of each used beam, cm; NaN otherwise.
    pub height_error_cm: [f32; MAX_BEAMS],
    /// Eq. 11 δ each ranged beam was judged with, cm; NaN otherwise.
    pub delta_cm: [f32; MAX_BEAMS],
    /// Why each rejected beam was rejected ([`RejectReason`] as u8; 0 for the others).
    pub reject_reasons: [u8; MAX_BEAMS],
    pub counts: BeamCounts,
    /// Whether scan i−1 / i+1 took part in the DAF.
    pub had_prev_neighbour: bool,
    pub had_next_neighbour: bool,
    pub grid: GridScanStats,
    /// Bounding box of the touched cells (m0, n0, m1, n1), inclusive.
    pub touched_bbox: Option<(i32, i32, i32, i32)>,
    /// The scan ran in degraded mode.
    pub degraded: bool,
    /// Obstacle cells decremented by forgetting during this scan.
    pub forgotten_cells: u32,
}

impl ScanReport {
    fn empty() -> Self {
        Self {
            seq: 0,
            first_beam_stamp_ns: 0,
            last_beam_stamp_ns: 0,
            host_receive_stamp_ns: 0,
            value_count: 0,
            ranges: [0; MAX_BEAMS],
            decisions: [BeamDecision::Unused as u8; MAX_BEAMS],
            points_world_m: [[f32::NAN; 3]; MAX_BEAMS],
            height_error_cm: [f32::NAN; MAX_BEAMS],
            delta_cm: [f32::NAN; MAX_BEAMS],
            reject_reasons: [RejectReason::None as u8; MAX_BEAMS],
            counts: BeamCounts::default(),
            had_prev_neighbour: false,
            had_next_neighbour: false,
            grid: GridScanStats::default(),
            touched_bbox: None,
            degraded: false,
            forgotten_cells: 0,
        }
    }

    /// The decisions of the beams that exist.
    pub fn decisions(&self) -> &[u8] {
        &self.decisions[..self.value_count]
    }

    pub fn ranges(&self) -> &[u16] {
        &self.ranges[..self.value_count]
    }
}

/// Lifetime counters of a [`Mapper`] (for heartbeats).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MapperCounters {
    pub scans_received: u64,
    pub scans_processed: u64,
    /// Packets refused as malformed (count 0 or > MAX_BEAMS, bad unit/resolution).
    pub bad_packets: u64,
    /// Sequence gaps or restarts: the scans around them were not DAF neighbours.
    pub seq_breaks: u64,
    pub beams_used: u64,
    pub beams_no_echo: u64,
    pub beams_daf_rejected: u64,
    /// The rejected beams by reason ([`RejectReason`]: daf, mixed, pulse, isolated).
    pub rejected_by_reason: [u64; 5],
    pub beams_unused: u64,
    pub beams_state_missing: u64,
    pub turntable_refused: u64,
    pub pose_refused: u64,
    pub forget_events: u64,
    pub forgotten_cells: u64,
    pub degraded_scans: u64,
    pub backlog_overflow: u64,
}

/// A scan held for the DAF window: the packet and its ranges in cm.
#[derive(Clone)]
struct Held {
    packet: ScanPacket,
    cm: [f32; MAX_BEAMS],
}

impl Held {
    fn new() -> Self {
        Self { packet: ScanPacket::zeroed(), cm: [f32::NAN; MAX_BEAMS] }
    }

    fn count(&self) -> usize {
        usize::from(self.packet.value_count)
    }

    fn same_layout(&self, o: &ScanPacket) -> bool {
        let p = &self.packet;
        p.value_count == o.value_count
            && p.start_angle_cdeg == o.start_angle_cdeg
            && p.resolution_cdeg == o.resolution_cdeg
            && p.unit == o.unit
    }
}

/// Transform cache: the rotation parts only change with the angles.
#[derive(Clone, Copy)]
struct FrameCache {
    table_key: [f64; 2],
    pose_key: [f64; 3],
    table: RigidTransform,
    world_rot: Matrix3<f64>,
    combined_rot: Matrix3<f64>,
    sin_pitch: f64,
    cos_pitch: f64,
    valid: bool,
}

/// The mapping core: feed it turntable states, poses and scans.
pub struct Mapper {
    mount: MountConfig,
    threshold: DafThreshold,
    filter_kind: FilterKind,
    edge: EdgeAwareFilter,
    max_range_cm: f64,
    cfg: RobotConfig,
    table: History<TurntableState>,
    poses: History<PoseStamped>,
    held: [Held; 3],
    /// Slot of the scan waiting for its i+1 (None before the first scan).
    cur: Option<usize>,
    /// Slot of scan i−1 when it is a neighbour of `cur`.
    prev: Option<usize>,
    lambda_key: (i16, u16, u16),
    sin_lambda: [f64; MAX_BEAMS],
    cos_lambda: [f64; MAX_BEAMS],
    /// Beam phases of the interlace model for layout `phase_key` (value
    /// count, interlace, field of view), and the last beam's phase: each
    /// beam's time is then one multiply-divide ([`ScanPacket::stamp_at_phase_ns`]).
    phase_key: (u16, u8, u16),
    beam_phase: [f64; MAX_BEAMS],
    last_phase: f64,
    /// History cursors per mirror revolution of the current scan (beam
    /// `j` is measured in revolution `j mod interlace`; within one the beam
    /// times increase): [`History::at_cursor`].
    table_cursor: [Cursor<TurntableState>; CURSORS],
    pose_cursor: [Cursor<PoseStamped>; CURSORS],
    /// Table and pose at each ranged beam's time of the scan being processed.
    beam_states: Box<[BeamState]>,
    frame: FrameCache,
    grid: ElevationGrid,
    report: ScanReport,
    counters: MapperCounters,
    degraded: bool,
    next_forget_ns: Option<u64>,
    last_scan_seq: u64,
    last_scan_receive_ns: u64,
    errors: ErrorInputs,
}

/// The table and pose at one beam's time.
type BeamState = (Result<TableAt, StateMiss>, Result<PoseAt, StateMiss>);

/// History cursors kept per scan: one per revolution of the LMS291's
/// interlaced scans (1, 2 or 4); other counts share them (still exact).
const CURSORS: usize = 4;

/// Samples kept per history: ≥ 2.5 s of turntable states at 200 Hz.
pub const HISTORY_CAPACITY: usize = 512;

impl Mapper {
    /// A mapper with an empty map. The configuration is validated.
    pub fn new(cfg: &RobotConfig) -> Result<Self, MapperError> {
        let cfg = cfg.clone().validated("mapper configuration")?;
        let max_age_ns = (cfg.mapper.max_state_age_ms * 1e6) as u64;
        Ok(Self {
            mount: cfg.mount,
            threshold: DafThreshold::new(&cfg.daf),
            filter_kind: cfg.filter.kind,
            edge: EdgeAwareFilter::new(&cfg.filter.edge_aware, MAX_BEAMS),
            max_range_cm: cfg.grid.max_range_m * 100.0,
            table: History::new(HISTORY_CAPACITY, max_age_ns),
            poses: History::new(HISTORY_CAPACITY, max_age_ns),
            held: [Held::new(), Held::new(), Held::new()],
            cur: None,
            prev: None,
            lambda_key: (0, 0, 0),
            sin_lambda: [0.0; MAX_BEAMS],
            cos_lambda: [0.0; MAX_BEAMS],
            phase_key: (0, 0, 0),
            beam_phase: [0.0; MAX_BEAMS],
            last_phase: 0.0,
            table_cursor: [Cursor::default(); CURSORS],
            pose_cursor: [Cursor::default(); CURSORS],
            beam_states: vec![(Err(StateMiss::Empty), Err(StateMiss::Empty)); MAX_BEAMS].into_boxed_slice(),
            frame: FrameCache {
                table_key: [f64::NAN; 2],
                pose_key: [f64::NAN; 3],
                table: RigidTransform::IDENTITY,
                world_rot: Matrix3::identity(),
                combined_rot: Matrix3::identity(),
                sin_pitch: 0.0,
                cos_pitch: 1.0,
                valid: false,
            },
            grid: ElevationGrid::new(&cfg.grid, &cfg.smoothing, &cfg.flatness, MAX_BEAMS),
            report: ScanReport::empty(),
            counters: MapperCounters::default(),
            degraded: false,
            next_forget_ns: None,
            last_scan_seq: 0,
            last_scan_receive_ns: 0,
            errors: ErrorInputs::default(),
            cfg,
        })
    }

    pub fn config(&self) -> &RobotConfig {
        &self.cfg
    }

    /// Adds a turntable sample; a refused one is counted and reported.
    pub fn push_turntable(&mut self, s: &TurntableState) -> Result<(), PushError> {
        self.table.push(s).inspect_err(|e| {
            self.counters.turntable_refused += 1;
            tracing::debug!(seq = s.seq, error = %e, "turntable sample refused");
        })
    }

    /// Adds a pose sample; a refused one is counted and reported.
    pub fn push_pose(&mut self, p: &PoseStamped) -> Result<(), PushError> {
        self.poses.push(p).inspect_err(|e| {
            self.counters.pose_refused += 1;
            tracing::debug!(seq = p.seq, error = %e, "pose sample refused");
        })
    }

    /// Degraded mode (overload): far cells get their heights but their
    /// smoothing is deferred; the front strip's cells never are.
    pub fn set_degraded(&mut self, on: bool) {
        self.degraded = on;
    }

    pub fn is_degraded(&self) -> bool {
        self.degraded
    }

    pub fn counters(&self) -> &MapperCounters {
        &self.counters
    }

    pub fn grid(&self) -> &ElevationGrid {
        &self.grid
    }

    pub fn grid_mut(&mut self) -> &mut ElevationGrid {
        &mut self.grid
    }

    /// The cells that received points in the last processed scan.
    pub fn touched_cells(&self) -> impl Iterator<Item = (i32, i32)> + '_ {
        self.grid.last_touched()
    }

    /// Feeds scan i+1 and returns the report of scan i (one scan of delay).
    /// `None` for the first scan and for a malformed packet (counted).
    pub fn process_scan(&mut self, scan: &ScanPacket) -> Option<&ScanReport> {
        self.counters.scans_received += 1;
        let n = usize::from(scan.value_count);
        if n == 0 || n > MAX_BEAMS || scan.resolution_cdeg == 0 || RangeUnit::from_u8(scan.unit).is_none() {
            self.counters.bad_packets += 1;
            tracing::warn!(seq = scan.seq, value_count = n, unit = scan.unit, "malformed scan packet dropped");
            return None;
        }
        let slot = (0..3).find(|s| Some(*s) != self.cur && Some(*s) != self.prev).expect("three slots, two in use");
        let mm = scan.unit == RangeUnit::Millimetre as u8;
        {
            let h = &mut self.held[slot];
            h.packet = *scan;
            for (c, &w) in h.cm.iter_mut().zip(scan.ranges()) {
                *c = range_word_to_cm(w, mm);
            }
            h.cm[n..].fill(f32::NAN);
        }
        let Some(cur) = self.cur else {
            self.cur = Some(slot);
            self.prev = None;
            return None;
        };
        let c = &self.held[cur];
        let neighbours = scan.seq == c.packet.seq.wrapping_add(1) && c.same_layout(scan);
        if !neighbours {
            self.counters.seq_breaks += 1;
            tracing::debug!(prev_seq = c.packet.seq, seq = scan.seq, "scan sequence break: no DAF neighbour across it");
        }
        self.process_held(cur, self.prev, neighbours.then_some(slot));
        self.prev = neighbours.then_some(cur);
        self.cur = Some(slot);
        Some(&self.report)
    }

    /// Processes the scan still waiting for its successor (end of a run).
    pub fn flush(&mut self) -> Option<&ScanReport> {
        let cur = self.cur.take()?;
        self.process_held(cur, self.prev, None);
        self.prev = None;
        Some(&self.report)
    }

    fn update_lambda_table(&mut self, p: &ScanPacket) {
        let key = (p.start_angle_cdeg, p.resolution_cdeg, p.value_count);
        if key == self.lambda_key {
            return;
        }
        for j in 0..usize::from(p.value_count) {
            let (s, c) = p.beam_angle_deg(j).to_radians().sin_cos();
            self.sin_lambda[j] = s;
            self.cos_lambda[j] = c;
        }
        self.lambda_key = key;
    }

    fn update_phase_table(&mut self, p: &ScanPacket) {
        // `value_count` 0 never gets here (refused), so the initial key never matches.
        let key = (p.value_count, p.interlace, p.field_of_view_deg);
        if key != self.phase_key {
            self.last_phase = p.beam_phase_table(&mut self.beam_phase);
            self.phase_key = key;
        }
    }

    /// The transform scanner → world for a beam's state (Eq. 2, 6, 7), with
    /// the rotations reused while the angles repeat. `None`: no attitude.
    fn beam_transform(&mut self, t: &TableAt, p: &PoseAt) -> Option<(Matrix3<f64>, Vector3<f64>)> {
        let f = &mut self.frame;
        let table_key = [t.pan_deg, t.pitch_deg];
        let pose_key = [p.heading_deg, p.pitch_deg, p.roll_deg];
        let mut changed = !f.valid;
        if table_key != f.table_key {
            let (sh, ch) = t.pan_deg.to_radians().sin_cos();
            let (sp, cp) = t.pitch_deg.to_radians().sin_cos();
            f.table = scanner_to_robot_sc(&self.mount, sh, ch, sp, cp);
            f.sin_pitch = sp;
            f.cos_pitch = cp;
            f.table_key = table_key;
            changed = true;
        }
        if pose_key != f.pose_key {
            let roll_p = crate::frames::roll_about_pitched_axis(p.roll_deg.to_radians(), p.pitch_deg.to_radians())?;
            let (sh, ch) = p.heading_deg.to_radians().sin_cos();
            let (sa, ca) = p.pitch_deg.to_radians().sin_cos();
            let (sr, cr) = roll_p.sin_cos();
            f.world_rot = robot_to_world_sc(0.0, 0.0, 0.0, sh, ch, sa, ca, sr, cr).rotation;
            f.pose_key = pose_key;
            changed = true;
        }
        if changed {
            f.combined_rot = f.world_rot * f.table.rotation;
            f.valid = true;
        }
        let trans = f.world_rot * f.table.translation + Vector3::new(p.x_m, p.y_m, p.z_m);
        Some((f.combined_rot, trans))
    }

    fn process_held(&mut self, cur: usize, prev: Option<usize>, next: Option<usize>) {
        let packet = self.held[cur].packet;
        self.update_lambda_table(&packet);
        self.update_phase_table(&packet);
        // Every beam is measured after the first beam stamp.
        self.table_cursor = [self.table.cursor_near(packet.first_beam_stamp_ns); CURSORS];
        self.pose_cursor = [self.poses.cursor_near(packet.first_beam_stamp_ns); CURSORS];
        let interlace = usize::from(packet.interlace.max(1));
        let n = self.held[cur].count();
        // The states at every ranged beam's time first: the beams' lookups do
        // not depend on each other, so their divisions overlap.
        for j in 0..n {
            if self.held[cur].cm[j].is_nan() {
                continue;
            }
            // = packet.beam_stamp_ns(j), with the phases kept per layout.
            let t = packet.stamp_at_phase_ns(self.beam_phase[j], self.last_phase);
            let revolution = (j % interlace) % CURSORS;
            self.beam_states[j] = (
                self.table.at_cursor(t, &mut self.table_cursor[revolution]),
                self.poses.at_cursor(t, &mut self.pose_cursor[revolution]),
            );
        }
        let r = &mut self.report;
        r.seq = packet.seq;
        r.first_beam_stamp_ns = packet.first_beam_stamp_ns;
        r.last_beam_stamp_ns = packet.last_beam_stamp_ns;
        r.host_receive_stamp_ns = packet.host_receive_stamp_ns;
        r.value_count = n;
        r.ranges = packet.ranges;
        r.decisions.fill(BeamDecision::Unused as u8);
        r.points_world_m[..n].fill([f32::NAN; 3]);
        r.height_error_cm[..n].fill(f32::NAN);
        r.delta_cm[..n].fill(f32::NAN);
        r.reject_reasons[..n].fill(RejectReason::None as u8);
        r.counts = BeamCounts::default();
        r.had_prev_neighbour = prev.is_some();
        r.had_next_neighbour = next.is_some();
        r.degraded = self.degraded;
        r.forgotten_cells = 0;
        if self.filter_kind == FilterKind::EdgeAware {
            self.edge.prepare(&self.held[cur].cm[..n], f64::from(packet.resolution_cdeg) / 100.0);
        }
        let mut stats = GridScanStats::default();
        let mut bbox: Option<(i32, i32, i32, i32)> = None;
        self.grid.begin_scan();
        for j in 0..n {
            let decision = self.process_beam(cur, prev, next, &packet, j, &mut stats, &mut bbox);
            let r = &mut self.report;
            r.decisions[j] = decision as u8;
            match decision {
                BeamDecision::Used => r.counts.used += 1,
                BeamDecision::NoEcho => r.counts.no_echo += 1,
                BeamDecision::DafRejected => r.counts.daf_rejected += 1,
                BeamDecision::Unused => r.counts.unused += 1,
            }
        }
        let scan_time = packet.last_beam_stamp_ns;
        let robot = self.poses.at(scan_time).ok().or_else(|| self.poses.newest().map(crate::history::Sample::at));
        let near = match (self.degraded, robot) {
            (true, Some(p)) => {
                Some(NearFilter { x_m: p.x_m, y_m: p.y_m, radius_m: self.cfg.mapper.degraded_near_radius_m })
            }
            (true, None) => Some(NearFilter { x_m: 0.0, y_m: 0.0, radius_m: 0.0 }),
            (false, _) => None,
        };
        self.grid.end_scan(near, &mut stats);
        if let Some(p) = robot {
            self.report.forgotten_cells = self.forget_at(scan_time, p.x_m, p.y_m);
        }
        let r = &mut self.report;
        r.grid = stats;
        r.touched_bbox = bbox;
        let c = &mut self.counters;
        c.scans_processed += 1;
        c.beams_used += u64::from(r.counts.used);
        c.beams_no_echo += u64::from(r.counts.no_echo);
        c.beams_daf_rejected += u64::from(r.counts.daf_rejected);
        c.beams_unused += u64::from(r.counts.unused);
        c.beams_state_missing += u64::from(r.counts.state_missing);
        c.degraded_scans += u64::from(self.degraded);
        c.backlog_overflow += u64::from(stats.backlog_overflow);
        self.last_scan_seq = packet.seq;
        self.last_scan_receive_ns = packet.host_receive_stamp_ns;
    }

    #[allow(clippy::too_many_arguments)]
    fn process_beam(
        &mut self,
        cur: usize,
        prev: Option<usize>,
        next: Option<usize>,
        packet: &ScanPacket,
        j: usize,
        stats: &mut GridScanStats,
        bbox: &mut Option<(i32, i32, i32, i32)>,
    ) -> BeamDecision {
        let rho_cm = self.held[cur].cm[j];
        if rho_cm.is_nan() {
            return BeamDecision::NoEcho;
        }
        let (table, pose) = match self.beam_states[j] {
            (Ok(a), Ok(b)) => (a, b),
            (a, b) => {
                let miss: StateMiss = a.err().or(b.err()).expect("one missed");
                tracing::trace!(seq = packet.seq, beam = j, ?miss, "no state at beam time");
                self.report.counts.state_missing += 1;
                return BeamDecision::Unused;
            }
        };
        let motion = Motion {
            robot_speed_cmps: pose.speed_mps.abs() * 100.0,
            robot_yaw_rate_dps: pose.yaw_rate_dps,
            pan_rate_dps: table.pan_rate_dps,
            pitch_rate_dps: table.pitch_rate_dps,
        };
        let delta = self.threshold.delta_cm(f64::from(rho_cm), &motion);
        self.report.delta_cm[j] = delta as f32;
        let prev_cm = prev.map(|s| &self.held[s].cm[..]);
        let next_cm = next.map(|s| &self.held[s].cm[..]);
        let why = match self.filter_kind {
            FilterKind::Daf => match judge_beam(prev_cm, &self.held[cur].cm, next_cm, j, delta) {
                DafVerdict::Accept => RejectReason::None,
                DafVerdict::NoEcho => return BeamDecision::NoEcho,
                DafVerdict::Reject => RejectReason::Daf,
            },
            FilterKind::EdgeAware => {
                let n = self.held[cur].count();
                let still = self.threshold.is_still(&motion);
                self.edge.judge(
                    prev_cm.map(|p| &p[..n]),
                    &self.held[cur].cm[..n],
                    next_cm.map(|p| &p[..n]),
                    j,
                    still,
                    delta,
                )
            }
        };
        if why != RejectReason::None {
            self.report.reject_reasons[j] = why as u8;
            self.counters.rejected_by_reason[why as usize] += 1;
            self.place_rejected(j, rho_cm, &table, &pose);
            return BeamDecision::DafRejected;
        }
        if f64::from(rho_cm) > self.max_range_cm {
            self.report.counts.beyond_range += 1;
            return BeamDecision::Unused;
        }
        let Some((p, dir)) = self.beam_point(j, rho_cm, &table, &pose) else {
            self.report.counts.bad_attitude += 1;
            return BeamDecision::Unused;
        };
        let rho_m = f64::from(rho_cm) / 100.0;
        let (sl, cl) = (self.sin_lambda[j], self.cos_lambda[j]);
        let Some((m, n)) = self.grid.add_beam_cell([p.x, p.y, p.z], [dir.x, dir.y, dir.z], rho_m, stats) else {
            self.report.counts.outside_band += 1;
            return BeamDecision::Unused;
        };
        *bbox = Some(match *bbox {
            None => (m, n, m, n),
            Some((a0, b0, a1, b1)) => (a0.min(m), b0.min(n), a1.max(m), b1.max(n)),
        });
        let r = &mut self.report;
        r.points_world_m[j] = [p.x as f32, p.y as f32, p.z as f32];
        r.height_error_cm[j] = height_error_cm_sc(
            &self.mount,
            f64::from(rho_cm),
            sl,
            cl,
            self.frame.sin_pitch,
            self.frame.cos_pitch,
            &self.errors,
        ) as f32;
        BeamDecision::Used
    }

    /// Eq. 1 then Eq. 2 and 6: u_w = T_w · T_r · (ρ cos λ, ρ sin λ, 0), as
    /// the world point and the beam's unit direction (the grid walks the ray
    /// back from the point for free-space evidence, grid.rs module doc).
    /// `None`: no attitude.
    fn beam_point(
        &mut self,
        j: usize,
        rho_cm: f32,
        table: &TableAt,
        pose: &PoseAt,
    ) -> Option<(Vector3<f64>, Vector3<f64>)> {
        let (rot, trans) = self.beam_transform(table, pose)?;
        let dir = rot * Vector3::new(self.cos_lambda[j], self.sin_lambda[j], 0.0);
        Some((dir * (f64::from(rho_cm) / 100.0) + trans, dir))
    }

    /// Where the map would have put a beam the DAF rejected, so the report
    /// shows what the filter removed (the live view's point cloud, the
    /// replay's PLY): the used beams' placement and their range and height
    /// band checks, without touching the grid. NaN stays when it could not
    /// be placed.
    fn place_rejected(&mut self, j: usize, rho_cm: f32, table: &TableAt, pose: &PoseAt) {
        if f64::from(rho_cm) > self.max_range_cm {
            return;
        }
        let Some((p, _)) = self.beam_point(j, rho_cm, table, pose) else { return };
        let band = self.cfg.grid.min_height_m..=self.cfg.grid.max_height_m;
        if band.contains(&p.z) {
            self.report.points_world_m[j] = [p.x as f32, p.y as f32, p.z as f32];
        }
    }

    /// Time-driven forgetting (docs/system.md §9): every `forget_period_s`, −1 on
    /// each obstacle cell of the `forget_area_cells`² square around the
    /// robot at (x, y). Called by every scan with its time; the process may
    /// call it from a timer too. Returns the cells decremented.
    pub fn forget_at(&mut self, now_ns: u64, x_m: f64, y_m: f64) -> u32 {
        let period = (self.cfg.flatness.forget_period_s * 1e9) as u64;
        let Some(next) = self.next_forget_ns else {
            self.next_forget_ns = Some(now_ns + period);
            return 0;
        };
        if now_ns < next {
            return 0;
        }
        // One decrement per elapsed due time, but never a burst after a long
        // pause: a pause is not evidence against the obstacles.
        self.next_forget_ns = Some(if now_ns - next >= period { now_ns + period } else { next + period });
        let Some((m, n)) = self.grid.cell_of(x_m, y_m) else { return 0 };
        let k = self.grid.forget_square(m, n, self.cfg.flatness.forget_area_cells);
        self.counters.forget_events += 1;
        self.counters.forgotten_cells += u64::from(k);
        k
    }

    /// [`Self::forget_at`] around the newest pose.
    pub fn forget(&mut self, now_ns: u64) -> u32 {
        match self.latest_pose() {
            Some(p) => self.forget_at(now_ns, p.x_m, p.y_m),
            None => 0,
        }
    }

    /// The newest pose pushed, as a planar pose.
    pub fn latest_pose(&self) -> Option<PlanarPose> {
        self.poses.newest().map(|p| PlanarPose { x_m: p.x_m, y_m: p.y_m, heading_deg: p.heading_deg })
    }

    /// The robot's planar pose at `t_ns` by the history rules
    /// ([`crate::history`]: interpolated, never extrapolated), if known.
    pub fn pose_at(&self, t_ns: u64) -> Option<PlanarPose> {
        self.poses.at(t_ns).ok().map(|p| PlanarPose { x_m: p.x_m, y_m: p.y_m, heading_deg: p.heading_deg })
    }

    /// The front-strip verdict at the newest pose (state `Unknown` with no
    /// pose). `seq` and `stamp_ns` are the publisher's to set.
    pub fn front_strip_verdict(&self) -> FlatnessVerdict {
        match self.latest_pose() {
            Some(p) => self.front_strip_verdict_at(&p),
            None => {
                let mut v = self.verdict_header();
                let cells = self.cfg.flatness.strip_width_cells * self.cfg.flatness.strip_depth_cells;
                let sum =
                    StripSummary { unknown_cells: cells.min(u32::from(u16::MAX)) as u16, ..StripSummary::default() };
                fill_verdict(&mut v, StripState::Unknown, &sum, self.degraded);
                v
            }
        }
    }

    /// The front-strip verdict for a given robot pose.
    pub fn front_strip_verdict_at(&self, pose: &PlanarPose) -> FlatnessVerdict {
        let (state, sum) = judge_strip(&self.grid, &self.cfg.flatness, pose);
        let mut v = self.verdict_header();
        fill_verdict(&mut v, state, &sum, self.degraded);
        v
    }

    fn verdict_header(&self) -> FlatnessVerdict {
        let mut v: FlatnessVerdict = bytemuck::Zeroable::zeroed();
        v.scan_seq = self.last_scan_seq;
        v.scan_receive_stamp_ns = self.last_scan_receive_ns;
        v
    }

    /// Fills the 100 × 100 local map around the newest pose in place;
    /// `false` (tile untouched) with no pose yet.
    pub fn fill_local_tile(&self, tile: &mut GridTile) -> bool {
        let Some(p) = self.latest_pose() else { return false };
        self.fill_local_tile_at(&p, tile);
        true
    }

    /// Fills the local map around `pose`; sets the scan fields, leaves `seq`
    /// and `stamp_ns` to the publisher.
    pub fn fill_local_tile_at(&self, pose: &PlanarPose, tile: &mut GridTile) {
        fill_tile(&self.grid, pose, tile);
        tile.scan_seq = self.last_scan_seq;
        tile.scan_receive_stamp_ns = self.last_scan_receive_ns;
    }

    /// Fills the tile whose first cell is (`origin_m`, `origin_n`) (a
    /// recorded tile's origin, to compare cell by cell); sets the scan
    /// fields, leaves the robot fields, `seq` and `stamp_ns` to the caller.
    pub fn fill_tile_at_origin(&self, origin_m: i32, origin_n: i32, tile: &mut GridTile) {
        fill_tile_cells(&self.grid, origin_m, origin_n, tile);
        tile.scan_seq = self.last_scan_seq;
        tile.scan_receive_stamp_ns = self.last_scan_receive_ns;
    }

    /// Writes the map export directory (docs/interfaces.md).
    pub fn export_map(&self, dir: &Path, stamp_ns: u64) -> Result<(), MapperError> {
        let robot = self.latest_pose().unwrap_or(PlanarPose { x_m: 0.0, y_m: 0.0, heading_deg: 0.0 });
        crate::export::write_map_export(&self.grid, dir, stamp_ns, &robot)
    }

    /// The map as versioned checkpoint bytes, appended to `out`.
    pub fn checkpoint_bytes_into(&self, out: &mut Vec<u8>) {
        crate::checkpoint::encode_into(&self.grid, out);
    }

    /// Replaces the map with a checkpoint's (the DAF window and histories
    /// are kept; a checkpoint made with another cell size is refused).
    pub fn restore_checkpoint_bytes(&mut self, bytes: &[u8]) -> Result<(), MapperError> {
        let mut grid = ElevationGrid::new(&self.cfg.grid, &self.cfg.smoothing, &self.cfg.flatness, MAX_BEAMS);
        crate::checkpoint::decode_into(bytes, &mut grid)?;
        self.grid = grid;
        Ok(())
    }

    /// Writes the checkpoint atomically (temp file + rename).
    pub fn save_checkpoint(&self, path: &Path) -> Result<(), MapperError> {
        Ok(crate::checkpoint::save(&self.grid, path)?)
    }

    pub fn load_checkpoint(&mut self, path: &Path) -> Result<(), MapperError> {
        let bytes = std::fs::read(path).map_err(|e| MapperError::Io { path: path.to_path_buf(), source: e })?;
        self.restore_checkpoint_bytes(&bytes).map_err(|e| match e {
            MapperError::Checkpoint(c) => MapperError::CheckpointFile { path: path.to_path_buf(), source: c },
            other => other,
        })
    }
}
