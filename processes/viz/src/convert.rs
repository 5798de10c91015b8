//! Wire types → Foxglove well-known schemas. Pure functions, no IPC, no
//! sinks: everything here is unit-tested on known values.
//!
//! Frames (docs/system.md §4): `world` (map frame, x/y on the floor, z up),
//! `robot` (x forward, y left, z up on the wheel-contact plane), `pan` (the
//! turntable's pan stage: robot frame raised by d₀ and turned by γ_h) and
//! `scanner` (O₂: the scan plane is its x-y plane, λ = 0 along x). The three
//! transforms split Eq. 2 and Eq. 6 at those frames:
//!
//! ```text
//! world → robot   Trans(x, y, z) · Rot(z, θ) · Rot(y, −α) · Rot(x, φ′)   (Eq. 6, φ′ of Eq. 7)
//! robot → pan     Trans(0, 0, d₀) · Rot(z, γ_h)                           (Eq. 2, left half)
//! pan → scanner   Rot(y, −γ_p) · Trans(d₂, 0, d₁)                         (Eq. 2, right half)
//! ```

use foxglove::bytes::Bytes;
use foxglove::messages::{
    FrameTransform, Grid, LaserScan, PackedElementField, PointCloud, Pose, Quaternion, Timestamp, Vector2, Vector3,
    packed_element_field::NumericType,
};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion};
use tilt3d_config::{GridConfig, MountConfig};
use tilt3d_mapper::frames::{RigidTransform, WorldPose, robot_to_world};
use tilt3d_shared_types::{
    ELEVATION_UNKNOWN, FlatnessVerdict, GridTile, MAX_BEAMS, NO_ECHO_MIN, NO_ECHO_OUT_OF_RANGE, OBSTACLE_UNKNOWN,
    PoseStamped, RangeUnit, ScanPacket, StripState, TILE_CELLS, TurntableState,
};

/// Frame names of the transform tree.
pub mod frame {
    pub const WORLD: &str = "world";
    pub const ROBOT: &str = "robot";
    pub const PAN: &str = "pan";
    pub const SCANNER: &str = "scanner";
}

pub use tilt3d_common::clock::StampClock;

/// A Foxglove timestamp of a monotonic stamp, by `clock`.
pub trait FoxgloveTime {
    fn timestamp(&self, stamp_ns: u64) -> Timestamp;
}

impl FoxgloveTime for StampClock {
    fn timestamp(&self, stamp_ns: u64) -> Timestamp {
        let t = self.unix_ns(stamp_ns);
        let sec = (t / 1_000_000_000).min(u64::from(u32::MAX)) as u32;
        Timestamp::new(sec, (t % 1_000_000_000) as u32)
    }
}

/// Why a wire value could not be converted (counted by the caller).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ConvertError {
    #[error("scan {seq}: unknown range unit {unit}")]
    RangeUnit { seq: u64, unit: u8 },
    #[error("scan {seq}: {count} beams exceed the packet's capacity")]
    BeamCount { seq: u64, count: u16 },
    #[error("pose {seq}: non-finite field or no attitude solves Eq. 7")]
    BadPose { seq: u64 },
    #[error("turntable state {seq}: non-finite angle")]
    BadTable { seq: u64 },
}

/// A range word in metres as Foxglove's `LaserScan` expects it (the REP 117
/// convention it follows): `+inf` for "no echo within range"
/// ([`NO_ECHO_OUT_OF_RANGE`]), NaN for every other no-echo code (invalid,
/// dazzle, low SNR, …: not a measurement at all).
pub fn range_word_to_m(word: u16, unit: RangeUnit) -> f64 {
    if word >= NO_ECHO_MIN {
        if word == NO_ECHO_OUT_OF_RANGE { f64::INFINITY } else { f64::NAN }
    } else {
        match unit {
            RangeUnit::Centimetre => f64::from(word) / 100.0,
            RangeUnit::Millimetre => f64::from(word) / 1000.0,
        }
    }
}

fn range_unit(scan: &ScanPacket) -> Result<RangeUnit, ConvertError> {
    RangeUnit::from_u8(scan.unit).ok_or(ConvertError::RangeUnit { seq: scan.seq, unit: scan.unit })
}

/// Fills `out` (its `ranges` buffer reused) with the scan in the `scanner`
/// frame: bearings λ_j of Eq. 1 in radians (beam 0 at `start_angle_cdeg`),
/// ranges in metres, stamped at the first beam.
pub fn fill_laser_scan(scan: &ScanPacket, clock: &StampClock, out: &mut LaserScan) -> Result<(), ConvertError> {
    let unit = range_unit(scan)?;
    if usize::from(scan.value_count) > scan.ranges.len() {
        return Err(ConvertError::BeamCount { seq: scan.seq, count: scan.value_count });
    }
    let n = usize::from(scan.value_count);
    out.timestamp = Some(clock.timestamp(scan.first_beam_stamp_ns));
    if out.frame_id != frame::SCANNER {
        out.frame_id = frame::SCANNER.to_string();
    }
    out.pose = Some(identity_pose());
    out.start_angle = scan.beam_angle_deg(0).to_radians();
    out.end_angle = scan.beam_angle_deg(n.saturating_sub(1)).to_radians();
    out.ranges.clear();
    out.ranges.extend(scan.ranges().iter().map(|&w| range_word_to_m(w, unit)));
    out.intensities.clear();
    Ok(())
}

/// A new [`LaserScan`] of `scan` (see [`fill_laser_scan`]).
pub fn laser_scan(scan: &ScanPacket, clock: &StampClock) -> Result<LaserScan, ConvertError> {
    let mut out = LaserScan::default();
    fill_laser_scan(scan, clock, &mut out)?;
    Ok(out)
}

fn identity_pose() -> Pose {
    Pose {
        position: Some(Vector3 { x: 0.0, y: 0.0, z: 0.0 }),
        orientation: Some(Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }),
    }
}

fn field(name: &str, offset: u32, ty: NumericType) -> PackedElementField {
    PackedElementField { name: name.to_string(), offset, r#type: ty as i32 }
}

/// The two map layers of a [`GridTile`] as Foxglove grids in the `world` frame.
#[derive(Debug, Clone, PartialEq)]
pub struct TileGrids {
    /// Field `elevation`: float32 metres (steps × `grid.height_step_m`), NaN = unknown.
    pub elevation: Grid,
    /// Field `obstacle`: float32 obstacle memory 0 (free) … 9 (Eq. 14), NaN = unknown.
    pub obstacle: Grid,
}

/// Converts a tile. The tile stores cell (a, b) — a along x, b along y — at
/// `a·100 + b`; a Foxglove grid is row-major in y (`y = i / row_stride`,
/// `x = (i % row_stride) / cell_stride`), so the cells are transposed into
/// it; the grid's corner is cell (origin_m, origin_n), Eq. 8: m = ⌊x / cell⌋.
pub fn tile_grids(tile: &GridTile, grid: &GridConfig, clock: &StampClock) -> TileGrids {
    let cell = grid.cell_m;
    let pose = Pose {
        position: Some(Vector3 { x: f64::from(tile.origin_m) * cell, y: f64::from(tile.origin_n) * cell, z: 0.0 }),
        orientation: Some(Quaternion { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }),
    };
    let mut elevation = Vec::with_capacity(TILE_CELLS * TILE_CELLS * 4);
    let mut obstacle = Vec::with_capacity(TILE_CELLS * TILE_CELLS * 4);
    for b in 0..TILE_CELLS {
        for a in 0..TILE_CELLS {
            let i = a * TILE_CELLS + b;
            let e = tile.elevation_steps[i];
            let e_m = if e == ELEVATION_UNKNOWN { f32::NAN } else { (f64::from(e) * grid.height_step_m) as f32 };
            elevation.extend_from_slice(&e_m.to_le_bytes());
            let o = tile.obstacle[i];
            let o_v = if o <= OBSTACLE_UNKNOWN { f32::NAN } else { f32::from(o) };
            obstacle.extend_from_slice(&o_v.to_le_bytes());
        }
    }
    let layer = |name: &str, data: Vec<u8>| Grid {
        timestamp: Some(clock.timestamp(tile.stamp_ns)),
        frame_id: frame::WORLD.to_string(),
        pose: Some(pose),
        column_count: TILE_CELLS as u32,
        cell_size: Some(Vector2 { x: cell, y: cell }),
        row_stride: (TILE_CELLS * 4) as u32,
        cell_stride: 4,
        fields: vec![field(name, 0, NumericType::Float32)],
        data: Bytes::from(data),
    };
    TileGrids { elevation: layer("elevation", elevation), obstacle: layer("obstacle", obstacle) }
}

fn quaternion(r: &Matrix3<f64>) -> Quaternion {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    Quaternion { x: q.i, y: q.j, z: q.k, w: q.w }
}

fn transform(parent: &str, child: &str, t: &RigidTransform, stamp: Timestamp) -> FrameTransform {
    FrameTransform {
        timestamp: Some(stamp),
        parent_frame_id: parent.to_string(),
        child_frame_id: child.to_string(),
        translation: Some(Vector3 { x: t.translation.x, y: t.translation.y, z: t.translation.z }),
        rotation: Some(quaternion(&t.rotation)),
    }
}

/// The robot pose as the transform `world → robot` (Eq. 6 with φ′ of Eq. 7).
/// A pose with a non-finite field or a roll/pitch pair Eq. 7 cannot solve is
/// refused, never drawn.
pub fn pose_transform(pose: &PoseStamped, clock: &StampClock) -> Result<FrameTransform, ConvertError> {
    let p = pose;
    let finite = [p.x_m, p.y_m, p.z_m, p.heading_deg, p.pitch_deg, p.roll_deg].iter().all(|v| v.is_finite());
    let wp = WorldPose::of(p);
    let t = if finite { robot_to_world(&wp) } else { None }.ok_or(ConvertError::BadPose { seq: p.seq })?;
    Ok(transform(frame::WORLD, frame::ROBOT, &t, clock.timestamp(p.stamp_ns)))
}

/// The two halves of Eq. 2 for the table angles: `robot → pan` and `pan → scanner`.
pub fn table_transforms(
    state: &TurntableState,
    mount: &MountConfig,
    clock: &StampClock,
) -> Result<[FrameTransform; 2], ConvertError> {
    if !(state.pan_deg.is_finite() && state.pitch_deg.is_finite()) {
        return Err(ConvertError::BadTable { seq: state.seq });
    }
    let stamp = clock.timestamp(state.stamp_ns);
    let pan = Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), state.pan_deg.to_radians());
    let robot_pan =
        RigidTransform { rotation: *pan.matrix(), translation: nalgebra::Vector3::new(0.0, 0.0, mount.d0_m) };
    // Rot(y, −γ_p): a positive (upward) table pitch tips the scanner's x up (docs/system.md §4).
    let pitch = Rotation3::from_axis_angle(&nalgebra::Vector3::y_axis(), -state.pitch_deg.to_radians());
    let pan_scanner = RigidTransform {
        rotation: *pitch.matrix(),
        translation: pitch * nalgebra::Vector3::new(mount.d2_m, 0.0, mount.d1_m),
    };
    Ok([
        transform(frame::ROBOT, frame::PAN, &robot_pan, stamp),
        transform(frame::PAN, frame::SCANNER, &pan_scanner, stamp),
    ])
}

/// The front-strip verdict as the JSON object of the `/tilt3d/map/flatness`
/// channel (schema: [`crate::recording::FLATNESS_JSON_SCHEMA`]).
pub fn verdict_json(v: &FlatnessVerdict) -> serde_json::Value {
    let state = match StripState::from_u8(v.state) {
        Some(StripState::Free) => "free",
        Some(StripState::Obstacle) => "obstacle",
        Some(StripState::Unknown) => "unknown",
        None => "invalid",
    };
    let gradient = f64::from(v.worst_gradient_cm);
    serde_json::json!({
        "seq": v.seq,
        "scan_seq": v.scan_seq,
        "stamp_ns": v.stamp_ns,
        "state": state,
        "state_code": v.state,
        "worst_gradient_cm": if gradient.is_finite() { serde_json::json!(gradient) } else { serde_json::Value::Null },
        "obstacle_cells": v.obstacle_cells,
        "unknown_cells": v.unknown_cells,
        "known_cells": v.known_cells,
        "degraded": v.degraded != 0,
    })
}

/// Bytes of one point of [`decision_cloud`]: x, y, z (f32), r, g, b, a, decision (u8).
pub const POINT_STRIDE: usize = 17;

/// Colour (r, g, b, a) of a beam decision in the point cloud: accepted
/// points green, DAF-rejected (Eq. 11) red.
pub fn decision_colour(decision: u8) -> [u8; 4] {
    match decision {
        0 => [40, 200, 60, 255],
        2 => [230, 40, 40, 255],
        _ => [150, 150, 150, 255],
    }
}

/// A point cloud in the `world` frame from (point, decision) pairs, coloured
/// by [`decision_colour`]; the `decision` field keeps the code of
/// `beams_decision.npy` (docs/interfaces.md).
pub fn decision_cloud(
    points: impl IntoIterator<Item = ([f32; 3], u8)>,
    stamp_ns: u64,
    clock: &StampClock,
) -> PointCloud {
    let mut data = Vec::with_capacity(MAX_BEAMS * POINT_STRIDE);
    for (p, d) in points {
        for c in p {
            data.extend_from_slice(&c.to_le_bytes());
        }
        data.extend_from_slice(&decision_colour(d));
        data.push(d);
    }
    PointCloud {
        timestamp: Some(clock.timestamp(stamp_ns)),
        frame_id: frame::WORLD.to_string(),
        pose: Some(identity_pose()),
        point_stride: POINT_STRIDE as u32,
        fields: vec![
            field("x", 0, NumericType::Float32),
            field("y", 4, NumericType::Float32),
            field("z", 8, NumericType::Float32),
            field("red", 12, NumericType::Uint8),
            field("green", 13, NumericType::Uint8),
            field("blue", 14, NumericType::Uint8),
            field("alpha", 15, NumericType::Uint8),
            field("decision", 16, NumericType::Uint8),
        ],
        data: Bytes::from(data),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bytemuck::Zeroable;
    use tilt3d_mapper::frames::{scan_plane_point, scanner_to_robot};
    use tilt3d_shared_types::{NO_ECHO_DAZZLE, NO_ECHO_INVALID};

    fn scan_100deg() -> ScanPacket {
        let mut s = ScanPacket::zeroed();
        s.seq = 7;
        s.first_beam_stamp_ns = 2_000_000_123;
        s.start_angle_cdeg = -5000;
        s.resolution_cdeg = 25;
        s.field_of_view_deg = 100;
        s.value_count = 401;
        s.interlace = 4;
        s.unit = RangeUnit::Centimetre as u8;
        for j in 0..401 {
            s.ranges[j] = 100 + j as u16;
        }
        s.ranges[3] = NO_ECHO_OUT_OF_RANGE;
        s.ranges[4] = NO_ECHO_DAZZLE;
        s.ranges[5] = NO_ECHO_INVALID;
        s
    }

    fn q_apply(q: &Quaternion, v: [f64; 3]) -> [f64; 3] {
        let uq = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w, q.x, q.y, q.z));
        let r = uq * nalgebra::Vector3::new(v[0], v[1], v[2]);
        [r.x, r.y, r.z]
    }

    /// Applies a FrameTransform (child → parent coordinates).
    fn tf_apply(t: &FrameTransform, p: [f64; 3]) -> [f64; 3] {
        let r = q_apply(t.rotation.as_ref().unwrap(), p);
        let tr = t.translation.as_ref().unwrap();
        [r[0] + tr.x, r[1] + tr.y, r[2] + tr.z]
    }

    #[test]
    fn laser_scan_has_metres_and_the_100_degree_bearings() {
        let s = scan_100deg();
        let ls = laser_scan(&s, &StampClock::IDENTITY).unwrap();
        assert_eq!(ls.frame_id, "scanner");
        assert_eq!(ls.ranges.len(), 401);
        // −50° … +50° at 0.25° (docs/lms2xx-protocol.md: 100° field, 401 values).
        assert!((ls.start_angle - (-50f64).to_radians()).abs() < 1e-12);
        assert!((ls.end_angle - 50f64.to_radians()).abs() < 1e-12);
        // Equal spacing between start and end: beam 200 is straight ahead.
        let step = (ls.end_angle - ls.start_angle) / 400.0;
        assert!((ls.start_angle + 200.0 * step).abs() < 1e-12);
        assert_eq!(ls.ranges[0], 1.00);
        assert_eq!(ls.ranges[400], 5.00);
        assert_eq!(ls.ranges[3], f64::INFINITY, "out of range is +inf");
        assert!(ls.ranges[4].is_nan(), "dazzle is not a range");
        assert!(ls.ranges[5].is_nan(), "invalid is not a range");
        let ts = ls.timestamp.unwrap();
        assert_eq!((ts.sec(), ts.nsec()), (2, 123));
    }

    #[test]
    fn millimetre_scans_and_180_degree_fields() {
        let mut s = ScanPacket::zeroed();
        s.start_angle_cdeg = -9000;
        s.resolution_cdeg = 100;
        s.value_count = 181;
        s.unit = RangeUnit::Millimetre as u8;
        s.ranges[90] = 8191;
        let ls = laser_scan(&s, &StampClock::IDENTITY).unwrap();
        assert_eq!(ls.ranges.len(), 181);
        assert!((ls.ranges[90] - 8.191).abs() < 1e-12);
        assert!((ls.end_angle - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn bad_scan_fields_are_refused_not_guessed() {
        let mut s = scan_100deg();
        s.unit = 7;
        assert_eq!(laser_scan(&s, &StampClock::IDENTITY), Err(ConvertError::RangeUnit { seq: 7, unit: 7 }));
        let mut s = scan_100deg();
        s.value_count = MAX_BEAMS as u16 + 1;
        assert!(matches!(laser_scan(&s, &StampClock::IDENTITY), Err(ConvertError::BeamCount { .. })));
    }

    #[test]
    fn tile_cells_land_at_their_world_position_with_metre_heights() {
        let mut t = GridTile::zeroed();
        t.origin_m = 10;
        t.origin_n = -50;
        t.elevation_steps.fill(ELEVATION_UNKNOWN);
        t.obstacle.fill(OBSTACLE_UNKNOWN);
        // Cell (a=2, b=5): x = (10+2)·3 cm, y = (−50+5)·3 cm; 7 steps = 14 cm.
        t.elevation_steps[2 * TILE_CELLS + 5] = 7;
        t.obstacle[2 * TILE_CELLS + 5] = 3;
        t.elevation_steps[99 * TILE_CELLS] = -4;
        t.obstacle[99 * TILE_CELLS] = 0;
        let g = tile_grids(&t, &GridConfig::default(), &StampClock::IDENTITY);
        for grid in [&g.elevation, &g.obstacle] {
            assert_eq!(grid.frame_id, "world");
            assert_eq!(grid.column_count, 100);
            assert_eq!(grid.data.len(), 100 * 100 * 4);
            let pos = grid.pose.unwrap().position.unwrap();
            assert!((pos.x - 0.30).abs() < 1e-12 && (pos.y + 1.50).abs() < 1e-12, "{pos:?}");
        }
        // The Foxglove cell holding world (x, y) is row ⌊y⌋, column ⌊x⌋.
        let read = |grid: &Grid, x_m: f64, y_m: f64| -> f32 {
            let p = grid.pose.unwrap().position.unwrap();
            let col = ((x_m - p.x) / 0.03).floor() as usize;
            let row = ((y_m - p.y) / 0.03).floor() as usize;
            let i = row * grid.row_stride as usize + col * grid.cell_stride as usize;
            f32::from_le_bytes(grid.data[i..i + 4].try_into().unwrap())
        };
        let (x, y) = (12.5 * 0.03, -44.5 * 0.03);
        assert!((read(&g.elevation, x, y) - 0.14).abs() < 1e-6);
        assert_eq!(read(&g.obstacle, x, y), 3.0);
        let (x, y) = (109.5 * 0.03, -49.5 * 0.03);
        assert!((read(&g.elevation, x, y) + 0.08).abs() < 1e-6);
        assert_eq!(read(&g.obstacle, x, y), 0.0);
        assert!(read(&g.elevation, 0.31, -1.49).is_nan(), "unknown elevation is NaN, not 0");
        assert!(read(&g.obstacle, 0.31, -1.49).is_nan(), "unknown obstacle memory is NaN, not 0");
    }

    #[test]
    fn the_transform_chain_reproduces_eq2_and_eq6() {
        let mount = MountConfig { d0_m: 0.60, d1_m: 0.025, d2_m: 0.075 };
        let mut st = TurntableState::zeroed();
        st.pan_deg = 35.0;
        st.pitch_deg = -30.0;
        let [rp, ps] = table_transforms(&st, &mount, &StampClock::IDENTITY).unwrap();
        assert_eq!((rp.parent_frame_id.as_str(), rp.child_frame_id.as_str()), ("robot", "pan"));
        assert_eq!((ps.parent_frame_id.as_str(), ps.child_frame_id.as_str()), ("pan", "scanner"));
        let eq2 = scanner_to_robot(&mount, 35f64.to_radians(), (-30f64).to_radians());
        for (rho, lam) in [(2.0, 0.0), (3.5, 40.0), (1.2, -50.0)] {
            let q = scan_plane_point(rho, f64::to_radians(lam));
            let want = eq2.apply(&q);
            let got = tf_apply(&rp, tf_apply(&ps, [q.x, q.y, q.z]));
            for k in 0..3 {
                assert!((got[k] - want[k]).abs() < 1e-12, "{got:?} vs {want:?}");
            }
        }
        // Pitched down, the scanner's x axis points below the horizon.
        let down = tf_apply(&rp, tf_apply(&ps, [1.0, 0.0, 0.0]));
        assert!(down[2] < mount.d0_m, "{down:?}");

        let mut p = PoseStamped::zeroed();
        p.x_m = 1.0;
        p.y_m = -2.0;
        p.heading_deg = 90.0;
        p.pitch_deg = 5.0;
        p.roll_deg = 3.0;
        let wr = pose_transform(&p, &StampClock::IDENTITY).unwrap();
        let eq6 = robot_to_world(&WorldPose {
            x_m: 1.0,
            y_m: -2.0,
            z_m: 0.0,
            heading_rad: 90f64.to_radians(),
            pitch_rad: 5f64.to_radians(),
            roll_rad: 3f64.to_radians(),
        })
        .unwrap();
        let v = nalgebra::Vector3::new(0.5, 0.2, 0.7);
        let want = eq6.apply(&v);
        let got = tf_apply(&wr, [v.x, v.y, v.z]);
        for k in 0..3 {
            assert!((got[k] - want[k]).abs() < 1e-12);
        }
        // Heading 90°: the robot's forward axis points along world +y.
        let fwd = tf_apply(&wr, [1.0, 0.0, 0.0]);
        assert!((fwd[1] - (-2.0 + 1.0 * 5f64.to_radians().cos())).abs() < 1e-9, "{fwd:?}");
    }

    #[test]
    fn nan_and_impossible_poses_are_refused() {
        let mut p = PoseStamped::zeroed();
        p.seq = 4;
        p.x_m = f64::NAN;
        assert_eq!(pose_transform(&p, &StampClock::IDENTITY), Err(ConvertError::BadPose { seq: 4 }));
        let mut p = PoseStamped::zeroed();
        // sin φ / cos α > 1: no φ′ solves Eq. 7.
        p.pitch_deg = 80.0;
        p.roll_deg = 30.0;
        assert!(pose_transform(&p, &StampClock::IDENTITY).is_err());
        let mut st = TurntableState::zeroed();
        st.pitch_deg = f64::INFINITY;
        assert!(table_transforms(&st, &MountConfig::default(), &StampClock::IDENTITY).is_err());
    }

    #[test]
    fn verdict_json_names_the_state() {
        let mut v = FlatnessVerdict::zeroed();
        v.state = StripState::Obstacle as u8;
        v.obstacle_cells = 12;
        v.worst_gradient_cm = 7.5;
        let j = verdict_json(&v);
        assert_eq!(j["state"], "obstacle");
        assert_eq!(j["obstacle_cells"], 12);
        assert_eq!(j["worst_gradient_cm"], 7.5);
        v.state = 9;
        v.worst_gradient_cm = f32::NAN;
        let j = verdict_json(&v);
        assert_eq!(j["state"], "invalid");
        assert!(j["worst_gradient_cm"].is_null(), "NaN is not valid JSON");
    }

    #[test]
    fn decision_cloud_packs_points_and_colours() {
        let pc = decision_cloud([([1.0, 2.0, 0.5], 0), ([-1.0, 0.0, 0.25], 2)], 5, &StampClock::IDENTITY);
        assert_eq!(pc.data.len(), 2 * POINT_STRIDE);
        assert_eq!(pc.point_stride as usize, POINT_STRIDE);
        let f = |i: usize, off: usize| f32::from_le_bytes(pc.data[i * POINT_STRIDE + off..][..4].try_into().unwrap());
        assert_eq!((f(0, 0), f(0, 4), f(0, 8)), (1.0, 2.0, 0.5));
        assert_eq!((f(1, 0), f(1, 8)), (-1.0, 0.25));
        assert_eq!(pc.data[16], 0);
        assert_eq!(pc.data[POINT_STRIDE + 16], 2);
        assert!(pc.data[13] > pc.data[12], "accepted points are green");
        assert!(pc.data[POINT_STRIDE + 12] > pc.data[POINT_STRIDE + 13], "rejected points are red");
    }

    #[test]
    fn stamp_clock_offsets_and_saturates() {
        let c = StampClock { unix_minus_monotonic_ns: 1_700_000_000_000_000_000 };
        assert_eq!(c.unix_ns(5), 1_700_000_000_000_000_005);
        let ts = c.timestamp(1_500_000_000);
        assert_eq!((ts.sec(), ts.nsec()), (1_700_000_001, 500_000_000));
        let neg = StampClock { unix_minus_monotonic_ns: -10 };
        assert_eq!(neg.unix_ns(3), 0);
    }
}
