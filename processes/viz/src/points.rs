//! World points of a scan's beams with the DAF's decision, for the point
//! cloud channel.
//!
//! The mapper's [`ScanReport`] carries the world point of every accepted
//! beam and of every DAF-rejected (Eq. 11) beam the map would have placed,
//! both placed from the table angles and robot pose at the beam's own time
//! (Eq. 1, 2, 6); the decision says which is which.

use tilt3d_mapper::{BeamDecision, ScanReport};

/// The (point, decision) pairs of the report's accepted and placed
/// DAF-rejected beams, in beam order.
pub fn decision_points(report: &ScanReport) -> impl Iterator<Item = ([f32; 3], u8)> + '_ {
    report.decisions().iter().zip(&report.points_world_m).filter_map(|(&d, &p)| {
        let shown = d == BeamDecision::Used as u8 || d == BeamDecision::DafRejected as u8;
        (shown && p.iter().all(|c| c.is_finite())).then_some((p, d))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use bytemuck::Zeroable;
    use tilt3d_config::RobotConfig;
    use tilt3d_mapper::Mapper;
    use tilt3d_shared_types::{PoseStamped, RangeUnit, ScanPacket, TurntableState, pose_flags};

    /// A still robot at (1, 2) heading 90°, the table pitched 30° down, the
    /// scanner seeing the floor; one scan with a one-beam spike the DAF must
    /// reject (Eq. 11: a beam far from both neighbours in time).
    fn feed(mapper: &mut Mapper, cfg: &RobotConfig) -> Vec<([f32; 3], u8)> {
        let period = 40_000_000u64;
        let mut out = Vec::new();
        for k in 0..300u64 {
            let t = 1_000_000_000 + k * 5_000_000;
            let mut st = TurntableState::zeroed();
            st.seq = k;
            st.stamp_ns = t;
            st.pitch_deg = -30.0;
            mapper.push_turntable(&st).unwrap();
            let mut p = PoseStamped::zeroed();
            p.seq = k;
            p.stamp_ns = t;
            p.x_m = 1.0;
            p.y_m = 2.0;
            p.heading_deg = 90.0;
            p.flags = pose_flags::VALID | pose_flags::STATIONARY;
            mapper.push_pose(&p).unwrap();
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
            if let Some(r) = mapper.process_scan(&s)
                && r.seq == 1
            {
                out = decision_points(r).collect();
            }
        }
        out
    }

    #[test]
    fn accepted_points_lie_on_the_floor_and_the_spike_is_placed_rejected() {
        let cfg = RobotConfig::default();
        let mut mapper = Mapper::new(&cfg).unwrap();
        let pts = feed(&mut mapper, &cfg);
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
    }
}
