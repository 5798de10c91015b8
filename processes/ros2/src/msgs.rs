//! The ROS 2 messages the bridge publishes, CDR-encoded straight from the
//! group's wire types into a reused buffer (field order and types of the
//! ROS 2 Jazzy definitions; `deploy/ros2/` for tilt3d's own).

use tilt3d_shared_types::{FlatnessVerdict, NO_ECHO_MIN, RangeUnit, ScanPacket};

use tilt3d_common::clock::StampClock;

use crate::cdr::CdrWriter;

/// `builtin_interfaces/msg/Time` from nanoseconds since the Unix epoch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RosTime {
    pub sec: i32,
    pub nanosec: u32,
}

impl RosTime {
    pub fn from_unix_ns(ns: i64) -> Self {
        Self { sec: ns.div_euclid(1_000_000_000) as i32, nanosec: ns.rem_euclid(1_000_000_000) as u32 }
    }
}

/// `builtin_interfaces/msg/Time` of a monotonic stamp (ROS compares stamps
/// across machines in wall-clock time).
pub fn ros_time(clock: &StampClock, stamp_ns: u64) -> RosTime {
    RosTime::from_unix_ns(clock.unix_ns(stamp_ns).min(i64::MAX as u64) as i64)
}

fn header(w: &mut CdrWriter<'_>, stamp: RosTime, frame_id: &str) {
    w.i32(stamp.sec).u32(stamp.nanosec).string(frame_id);
}

/// Where an `OccupancyGrid` lies: `width` cells along x, `height` along y,
/// cell (0, 0)'s corner at the origin, no rotation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridGeometry {
    pub resolution_m: f32,
    pub width: u32,
    pub height: u32,
    pub origin_x_m: f64,
    pub origin_y_m: f64,
}

/// `nav_msgs/msg/OccupancyGrid`; `fill` writes the `width · height` cells,
/// row by row along x (index `y · width + x`), as `int8` bytes.
pub fn occupancy_grid(
    buf: &mut Vec<u8>,
    stamp: RosTime,
    frame_id: &str,
    g: &GridGeometry,
    fill: impl FnOnce(&mut [u8]),
) {
    let mut w = CdrWriter::new(buf);
    header(&mut w, stamp, frame_id);
    // MapMetaData: map_load_time, resolution, width, height, origin (Pose).
    w.i32(stamp.sec).u32(stamp.nanosec).f32(g.resolution_m).u32(g.width).u32(g.height);
    w.f64(g.origin_x_m).f64(g.origin_y_m).f64(0.0);
    w.f64(0.0).f64(0.0).f64(0.0).f64(1.0);
    w.byte_sequence((g.width * g.height) as usize, fill);
}

/// One `geometry_msgs/msg/TransformStamped`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform<'a> {
    pub stamp: RosTime,
    pub parent: &'a str,
    pub child: &'a str,
    pub translation: [f64; 3],
    /// x, y, z, w.
    pub rotation: [f64; 4],
}

/// `tf2_msgs/msg/TFMessage`.
pub fn tf_message(buf: &mut Vec<u8>, transforms: &[Transform<'_>]) {
    let mut w = CdrWriter::new(buf);
    w.sequence_len(transforms.len());
    for t in transforms {
        header(&mut w, t.stamp, t.parent);
        w.string(t.child);
        for v in t.translation.iter().chain(&t.rotation) {
            w.f64(*v);
        }
    }
}

/// `sensor_msgs/msg/LaserScan` of one scan, in the scanner frame O₂
/// (Eq. 1: beam j at λ_j, positive to the left, as REP 103 wants it).
/// No-echo codes become +∞ (REP 117); a 0 reading (below one unit) stays 0,
/// under `range_min`, so ROS discards it. `time_increment` is 0: the
/// LMS291 interlaces its revolutions, so beams are not measured in index
/// order (`ScanPacket::beam_stamp_ns` has each beam's time). `None` when
/// the unit byte is not one the wire defines.
pub fn laser_scan(buf: &mut Vec<u8>, scan: &ScanPacket, clock: &StampClock, frame_id: &str) -> Option<()> {
    let metres_per_unit = match RangeUnit::from_u8(scan.unit)? {
        RangeUnit::Centimetre => 0.01,
        RangeUnit::Millimetre => 0.001,
    };
    let n = scan.ranges().len();
    let step = (f64::from(scan.resolution_cdeg) / 100.0).to_radians();
    let first = (f64::from(scan.start_angle_cdeg) / 100.0).to_radians();
    let mut w = CdrWriter::new(buf);
    header(&mut w, ros_time(clock, scan.first_beam_stamp_ns), frame_id);
    w.f32(first as f32)
        .f32((first + step * n.saturating_sub(1) as f64) as f32)
        .f32(step as f32)
        .f32(0.0)
        .f32((scan.last_beam_stamp_ns.saturating_sub(scan.first_beam_stamp_ns)) as f32 * 1e-9)
        .f32(metres_per_unit as f32)
        .f32((f64::from(NO_ECHO_MIN - 1) * metres_per_unit) as f32);
    let ranges = scan.ranges();
    w.f32_sequence(n, |j| {
        let r = ranges[j];
        if r >= NO_ECHO_MIN { f32::INFINITY } else { (f64::from(r) * metres_per_unit) as f32 }
    });
    w.sequence_len(0);
    Some(())
}

/// `tilt3d_msgs/msg/FrontStrip` (deploy/ros2/tilt3d_msgs/msg/FrontStrip.msg).
pub fn front_strip(buf: &mut Vec<u8>, v: &FlatnessVerdict, clock: &StampClock, frame_id: &str) {
    let mut w = CdrWriter::new(buf);
    header(&mut w, ros_time(clock, v.stamp_ns), frame_id);
    w.u8(v.state)
        .f32(v.worst_gradient_cm)
        .u16(v.obstacle_cells)
        .u16(v.unknown_cells)
        .u16(v.known_cells)
        .bool(v.degraded != 0)
        .u64(v.scan_seq);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ros_time_splits_seconds_and_nanoseconds() {
        assert_eq!(RosTime::from_unix_ns(1_500_000_001), RosTime { sec: 1, nanosec: 500_000_001 });
        assert_eq!(RosTime::from_unix_ns(-1), RosTime { sec: -1, nanosec: 999_999_999 });
    }

    #[test]
    fn an_occupancy_grid_has_the_layout_of_its_definition() {
        let mut buf = Vec::new();
        let g = GridGeometry { resolution_m: 0.03, width: 3, height: 2, origin_x_m: 1.5, origin_y_m: -3.0 };
        occupancy_grid(&mut buf, RosTime { sec: 5, nanosec: 6 }, "map", &g, |d| {
            d.copy_from_slice(&[0, 1, 2, 3, 4, 0xff])
        });
        let b = &buf[4..];
        assert_eq!(&b[0..4], &5i32.to_le_bytes());
        assert_eq!(&b[8..12], &4u32.to_le_bytes(), "\"map\" + NUL");
        assert_eq!(&b[12..16], b"map\0");
        assert_eq!(&b[16..20], &5i32.to_le_bytes(), "map_load_time");
        assert_eq!(&b[24..28], &0.03f32.to_le_bytes());
        assert_eq!(&b[28..32], &3u32.to_le_bytes());
        assert_eq!(&b[32..36], &2u32.to_le_bytes());
        assert_eq!(&b[40..48], &1.5f64.to_le_bytes(), "origin x at offset 40 (8-aligned)");
        assert_eq!(&b[88..96], &1.0f64.to_le_bytes(), "orientation w");
        assert_eq!(&b[96..100], &6u32.to_le_bytes());
        assert_eq!(&b[100..], &[0, 1, 2, 3, 4, 0xff]);
    }

    #[test]
    fn a_laser_scan_marks_no_echo_as_infinite() {
        let mut s = ScanPacket::zeroed();
        s.start_angle_cdeg = -9000;
        s.resolution_cdeg = 50;
        s.value_count = 3;
        s.unit = RangeUnit::Centimetre as u8;
        s.ranges[..3].copy_from_slice(&[150, NO_ECHO_MIN, 0]);
        let mut buf = Vec::new();
        laser_scan(&mut buf, &s, &StampClock::IDENTITY, "laser").unwrap();
        let b = &buf[4..];
        // header: 8 bytes of time + 4 + "laser\0" = 18 → angle_min at 20.
        let f = |o: usize| f32::from_le_bytes(b[o..o + 4].try_into().unwrap());
        assert!((f(20) - (-90f32).to_radians()).abs() < 1e-6);
        assert!((f(24) - (-89f32).to_radians()).abs() < 1e-6, "angle_max of 3 beams at 0.5°");
        assert_eq!(u32::from_le_bytes(b[48..52].try_into().unwrap()), 3);
        assert!((f(52) - 1.5).abs() < 1e-6);
        assert!(f(56).is_infinite());
        assert_eq!(f(60), 0.0);
        s.unit = 7;
        assert!(laser_scan(&mut buf, &s, &StampClock::IDENTITY, "laser").is_none());
    }
}
