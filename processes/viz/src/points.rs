//! World points of a scan's beams with the DAF's decision, for the point
//! cloud channel.
//!
//! The mapper's [`ScanReport`] carries the world point of every *accepted*
//! beam; a beam the DAF rejected (Eq. 11) has none, because the mapper never
//! placed it. To show what was rejected, this places those beams the same
//! way the mapper places accepted ones: the table angles and robot pose at
//! the beam's own time ([`ScanPacket::beam_stamp_ns`], the mapper's
//! [`History`] rules), then Eq. 1, Eq. 2 and Eq. 6.

use tilt3d_config::{MountConfig, RobotConfig};
use tilt3d_mapper::frames::{WorldPose, robot_to_world, scan_plane_point, scanner_to_robot};
use tilt3d_mapper::history::{History, PushError};
use tilt3d_mapper::pipeline::HISTORY_CAPACITY;
use tilt3d_mapper::{BeamDecision, ScanReport};
use tilt3d_shared_types::{MAX_BEAMS, PoseStamped, RangeUnit, ScanPacket, TurntableState};

use crate::convert::range_word_to_m;

/// Scans remembered until their (one scan late) report arrives.
const RECENT_SCANS: usize = 4;

/// Counts of what could not be placed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PlacerCounters {
    /// Reports whose scan was not remembered (no layout for the beams).
    pub reports_without_scan: u64,
    /// Rejected beams with no table angles or pose at their time.
    pub rejected_unplaced: u64,
    /// Turntable states / poses refused by the history (non-finite, invalid, out of order).
    pub states_refused: u64,
}

/// Places the accepted and DAF-rejected beams of a scan in the world.
pub struct PointPlacer {
    mount: MountConfig,
    table: History<TurntableState>,
    poses: History<PoseStamped>,
    recent: [Option<ScanPacket>; RECENT_SCANS],
    next_slot: usize,
    points: Vec<([f32; 3], u8)>,
    counters: PlacerCounters,
}

impl PointPlacer {
    pub fn new(cfg: &RobotConfig) -> Self {
        let max_age_ns = (cfg.mapper.max_state_age_ms * 1e6) as u64;
        Self {
            mount: cfg.mount,
            table: History::new(HISTORY_CAPACITY, max_age_ns),
            poses: History::new(HISTORY_CAPACITY, max_age_ns),
            recent: [None; RECENT_SCANS],
            next_slot: 0,
            points: Vec::with_capacity(MAX_BEAMS),
            counters: PlacerCounters::default(),
        }
    }

    pub fn counters(&self) -> &PlacerCounters {
        &self.counters
    }

    pub fn push_turntable(&mut self, s: &TurntableState) {
        let r = self.table.push(s);
        self.count_refused(r);
    }

    pub fn push_pose(&mut self, p: &PoseStamped) {
        let r = self.poses.push(p);
        self.count_refused(r);
    }

    fn count_refused(&mut self, r: Result<(), PushError>) {
        if r.is_err() {
            self.counters.states_refused += 1;
        }
    }

    /// Keeps the scan's layout for its report.
    pub fn remember_scan(&mut self, s: &ScanPacket) {
        self.recent[self.next_slot] = Some(*s);
        self.next_slot = (self.next_slot + 1) % RECENT_SCANS;
    }

    /// The (point, decision) pairs of the report's accepted and DAF-rejected
    /// beams; `None` when its scan was not seen.
    pub fn place(&mut self, report: &ScanReport) -> Option<&[([f32; 3], u8)]> {
        let Some(scan) = self
            .recent
            .iter()
            .flatten()
            .find(|s| s.seq == report.seq && s.host_receive_stamp_ns == report.host_receive_stamp_ns)
            .copied()
        else {
            self.counters.reports_without_scan += 1;
            return None;
        };
        // The mapper drops scans of any other unit byte, so no report names one.
        let unit = RangeUnit::from_u8(scan.unit).unwrap_or(RangeUnit::Centimetre);
        self.points.clear();
        for (j, &d) in report.decisions().iter().enumerate() {
            if d == BeamDecision::Used as u8 {
                let p = report.points_world_m[j];
                if p.iter().all(|c| c.is_finite()) {
                    self.points.push((p, d));
                }
            } else if d == BeamDecision::DafRejected as u8 {
                match self.place_beam(&scan, j, unit) {
                    Some(p) => self.points.push((p, d)),
                    None => self.counters.rejected_unplaced += 1,
                }
            }
        }
        Some(&self.points)
    }

    fn place_beam(&self, scan: &ScanPacket, j: usize, unit: RangeUnit) -> Option<[f32; 3]> {
        let rho_m = range_word_to_m(*scan.ranges().get(j)?, unit);
        if !rho_m.is_finite() {
            return None;
        }
        let t = scan.beam_stamp_ns(j);
        let table = self.table.at(t).ok()?;
        let pose = self.poses.at(t).ok()?;
        let to_robot = scanner_to_robot(&self.mount, table.pan_deg.to_radians(), table.pitch_deg.to_radians());
        let to_world = robot_to_world(&WorldPose {
            x_m: pose.x_m,
            y_m: pose.y_m,
            z_m: pose.z_m,
            heading_rad: pose.heading_deg.to_radians(),
            pitch_rad: pose.pitch_deg.to_radians(),
            roll_rad: pose.roll_deg.to_radians(),
        })?;
        // Eq. 1, then Eq. 2 and Eq. 6.
        let p = to_world.apply(&to_robot.apply(&scan_plane_point(rho_m, scan.beam_angle_deg(j).to_radians())));
        Some([p.x as f32, p.y as f32, p.z as f32])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bytemuck::Zeroable;
    use tilt3d_mapper::Mapper;
    use tilt3d_shared_types::pose_flags;

    /// A still robot at (1, 2) heading 90°, the table pitched 30° down, the
    /// scanner seeing the floor; one scan with a one-beam spike the DAF must
    /// reject (Eq. 11: a beam far from both neighbours in time).
    fn feed(mapper: &mut Mapper, placer: &mut PointPlacer, cfg: &RobotConfig) -> Vec<([f32; 3], u8)> {
        let period = 40_000_000u64;
        let mut out = Vec::new();
        for k in 0..300u64 {
            let t = 1_000_000_000 + k * 5_000_000;
            let mut st = TurntableState::zeroed();
            st.seq = k;
            st.stamp_ns = t;
            st.pitch_deg = -30.0;
            mapper.push_turntable(&st).unwrap();
            placer.push_turntable(&st);
            let mut p = PoseStamped::zeroed();
            p.seq = k;
            p.stamp_ns = t;
            p.x_m = 1.0;
            p.y_m = 2.0;
            p.heading_deg = 90.0;
            p.flags = pose_flags::VALID | pose_flags::STATIONARY;
            mapper.push_pose(&p).unwrap();
            placer.push_pose(&p);
        }
        // Height of the scanner's origin and the floor range along the
        // centre beam: pitched −30° about the pan stage (Eq. 2).
        let h = cfg.mount.d0_m + cfg.mount.d1_m * 30f64.to_radians().cos() - cfg.mount.d2_m * 30f64.to_radians().sin();
        let floor_cm = (h / 30f64.to_radians().sin() * 100.0).round() as u16;
        for i in 0..4u64 {
            let mut s = ScanPacket::zeroed();
            s.seq = i;
            s.first_beam_stamp_ns = 1_100_000_000 + i * period;
            s.last_beam_stamp_ns = s.first_beam_stamp_ns + 13_000_000;
            s.host_receive_stamp_ns = s.last_beam_stamp_ns + 15_000_000;
            s.start_angle_cdeg = -1000;
            s.resolution_cdeg = 100;
            s.field_of_view_deg = 100;
            s.value_count = 21;
            s.interlace = 1;
            s.unit = RangeUnit::Centimetre as u8;
            for j in 0..21 {
                s.ranges[j] = floor_cm;
            }
            if i == 1 {
                s.ranges[10] = floor_cm - 60;
            }
            placer.remember_scan(&s);
            if let Some(r) = mapper.process_scan(&s) {
                let r = r.clone();
                if r.seq == 1 {
                    out = placer.place(&r).expect("scan remembered").to_vec();
                }
            }
        }
        out
    }

    #[test]
    fn accepted_points_lie_on_the_floor_and_the_spike_is_placed_rejected() {
        let cfg = RobotConfig::default();
        let mut mapper = Mapper::new(&cfg).unwrap();
        let mut placer = PointPlacer::new(&cfg);
        let pts = feed(&mut mapper, &mut placer, &cfg);
        let accepted: Vec<_> = pts.iter().filter(|(_, d)| *d == 0).collect();
        let rejected: Vec<_> = pts.iter().filter(|(_, d)| *d == 2).collect();
        assert_eq!(rejected.len(), 1, "the spike: {pts:?}");
        assert!(accepted.len() >= 18, "{pts:?}");
        for (p, _) in &accepted {
            assert!(p[2].abs() < 0.02, "accepted floor point off the floor: {p:?}");
        }
        // The spike is 60 cm short along the centre beam: above the floor,
        // in front of the robot (heading 90°: world +y), between robot and floor point.
        let (spike, _) = rejected[0];
        assert!(spike[2] > 0.2, "{spike:?}");
        assert!(spike[1] > 2.0 && (spike[0] - 1.0).abs() < 0.05, "{spike:?}");
        assert_eq!(placer.counters().rejected_unplaced, 0);
    }

    #[test]
    fn a_report_of_an_unseen_scan_is_counted() {
        let cfg = RobotConfig::default();
        let mut placer = PointPlacer::new(&cfg);
        let mut mapper = Mapper::new(&cfg).unwrap();
        let mut other = PointPlacer::new(&cfg);
        let _ = feed(&mut mapper, &mut other, &cfg);
        let r = mapper.flush().expect("last report").clone();
        assert!(placer.place(&r).is_none());
        assert_eq!(placer.counters().reports_without_scan, 1);
    }
}
