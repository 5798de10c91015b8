//! 3DTK tilting-LMS scans (`tests/data/3dtk-tilting-lms/scanNNN_ranges_cm.txt`,
//! tests/data/README.md): one line per tilt slice, `tilt_deg` then 360 ranges in cm
//! for beam angles a = 0.0°, 0.5°, …, 179.5°; the point is
//! r·(cos a, sin a·sin t, sin a·cos t) in 3DTK's left-handed frame (x right,
//! y up, z forward). 3276.7 cm is the scanner's "not valid" code.
//!
//! In tilt3d's frames (docs/system.md §4, x forward, y left, z up) that point is
//! (r sin a cos t, −r cos a, r sin a sin t): beam angle λ = a − 90° (a = 0
//! looks right, λ = −90°), and the tilt t is the table pitch γ_p (positive
//! up) of a scanner whose centre sits on the tilt axis (d₁ = d₂ = 0). The
//! slices are the DAF's scan index i, the beams its j.
//!
//! Scan poses ([`TdtkPose`]): `scanNNN.frames` holds one column-major 4 × 4
//! matrix (cm, 3DTK frame) plus a type code per line, the last line being
//! the registered pose; `scanNNN.pose` holds the odometry estimate as a
//! translation line (cm) and a rotation line (degrees) that 3DTK turns into
//! M = Rx(rx)·Ry(ry)·Rz(rz) (its `EulerToMatrix4`). A world point is
//! M·p + t in 3DTK's frame; [`TdtkPose::to_tilt3d`] gives the same map in
//! ours.

use std::path::Path;

use bytemuck::Zeroable;
use tilt3d_shared_types::{
    MAX_BEAMS, NO_ECHO_INVALID, PoseStamped, ScanPacket, TurntableState, pose_flags, turntable_flags,
};

use super::{DatasetError, LmsLayout, cm_scan_packet};
use crate::frames::RigidTransform;

/// Beams per slice.
pub const TDTK_BEAMS: usize = 360;
/// The 32 m mm-mode "not valid" code, in cm.
pub const TDTK_INVALID_CM: f64 = 3276.7;

/// One tilt slice.
#[derive(Debug, Clone, PartialEq)]
pub struct TdtkSlice {
    pub tilt_deg: f64,
    /// 360 ranges, cm; [`TDTK_INVALID_CM`] = invalid.
    pub ranges_cm: Vec<f64>,
}

/// A whole tilting scan.
#[derive(Debug, Clone, PartialEq)]
pub struct TdtkScan {
    pub slices: Vec<TdtkSlice>,
}

/// One replay step: the states bracketing a slice, then the slice itself.
#[derive(Debug, Clone)]
pub struct ReplayStep {
    pub turntable: [TurntableState; 2],
    pub pose: [PoseStamped; 2],
    pub scan: ScanPacket,
}

/// Beam angle a_j of 3DTK in degrees.
pub fn beam_angle_deg(j: usize) -> f64 {
    0.5 * j as f64
}

/// The 3DTK point (x right, y up, z forward), cm.
pub fn point_3dtk(r_cm: f64, a_deg: f64, t_deg: f64) -> [f64; 3] {
    let (sa, ca) = a_deg.to_radians().sin_cos();
    let (st, ct) = t_deg.to_radians().sin_cos();
    [r_cm * ca, r_cm * sa * st, r_cm * sa * ct]
}

/// 3DTK (x right, y up, z forward) → tilt3d (x forward, y left, z up).
pub fn to_tilt3d_frame(p: [f64; 3]) -> [f64; 3] {
    [p[2], -p[0], p[1]]
}

/// Parses the text of a `scanNNN_ranges_cm.txt` file; `origin` names it.
///
/// Blank lines between slices are refused (a slice that went missing must
/// not pass silently); only trailing ones are allowed. Tilts are angles
/// within ±90°, each step within 0.5–1.5× the mean step.
pub fn parse(text: &str, origin: &str) -> Result<TdtkScan, DatasetError> {
    let mut slices = Vec::new();
    let mut lines_of = Vec::new();
    let mut blank_at: Option<usize> = None;
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        let err = |message: String| DatasetError::Parse { origin: origin.to_string(), line: k + 1, message };
        if line.starts_with('#') {
            continue;
        }
        if line.is_empty() {
            blank_at.get_or_insert(k + 1);
            continue;
        }
        if let Some(b) = blank_at.filter(|_| !slices.is_empty()) {
            return Err(DatasetError::Parse {
                origin: origin.to_string(),
                line: b,
                message: "blank line between slices (a slice missing?)".into(),
            });
        }
        blank_at = None;
        let mut vals = Vec::with_capacity(TDTK_BEAMS + 1);
        for tok in line.split_ascii_whitespace() {
            let v: f64 = tok.parse().map_err(|_| err(format!("not a number: {tok:?}")))?;
            if !v.is_finite() {
                return Err(err(format!("not finite: {tok:?}")));
            }
            vals.push(v);
        }
        if vals.len() != TDTK_BEAMS + 1 {
            return Err(err(format!("{} values, expected tilt + {TDTK_BEAMS} ranges", vals.len())));
        }
        if let Some(bad) = vals[1..].iter().find(|&&r| r < 0.0) {
            return Err(err(format!("negative range {bad}")));
        }
        tilt3d_config::limits::check_in("tilt", vals[0], -90.0, 90.0).map_err(|e| err(e.to_string()))?;
        slices.push(TdtkSlice { tilt_deg: vals[0], ranges_cm: vals[1..].to_vec() });
        lines_of.push(k + 1);
    }
    if slices.is_empty() {
        return Err(DatasetError::Parse { origin: origin.to_string(), line: 0, message: "no slices".into() });
    }
    if slices.len() >= 3 {
        let mean = (slices[slices.len() - 1].tilt_deg - slices[0].tilt_deg) / (slices.len() - 1) as f64;
        for (i, w) in slices.windows(2).enumerate() {
            let step = w[1].tilt_deg - w[0].tilt_deg;
            if mean == 0.0 || !(0.5..=1.5).contains(&(step / mean)) {
                return Err(DatasetError::Parse {
                    origin: origin.to_string(),
                    line: lines_of[i + 1],
                    message: format!(
                        "tilt steps {step:.4}° from line {}, where the scan's mean step is {mean:.4}° (a slice missing or out of order?)",
                        lines_of[i]
                    ),
                });
            }
        }
    }
    Ok(TdtkScan { slices })
}

/// Reads and parses a `scanNNN_ranges_cm.txt` file.
pub fn load(path: &Path) -> Result<TdtkScan, DatasetError> {
    parse(&read_text(path)?, &path.display().to_string())
}

/// A scan's pose in 3DTK's world: p_world = R·p + t, 3DTK frame (x right,
/// y up, z forward), translation in cm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TdtkPose {
    /// Row-major rotation.
    pub rotation: [[f64; 3]; 3],
    pub translation_cm: [f64; 3],
}

/// How far a parsed rotation may be from orthonormal (3DTK writes 6 digits).
const ROTATION_TOLERANCE: f64 = 1e-3;

impl TdtkPose {
    pub const IDENTITY: Self =
        Self { rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], translation_cm: [0.0; 3] };

    /// The 3DTK pose of a `.pose` file's translation (cm) and rotation
    /// (degrees): M = Rx(rx)·Ry(ry)·Rz(rz), as 3DTK's `EulerToMatrix4`.
    pub fn from_euler_deg(translation_cm: [f64; 3], rotation_deg: [f64; 3]) -> Self {
        let [(sx, cx), (sy, cy), (sz, cz)] = rotation_deg.map(|a| a.to_radians().sin_cos());
        Self {
            rotation: [
                [cy * cz, -cy * sz, sy],
                [sx * sy * cz + cx * sz, -sx * sy * sz + cx * cz, -sx * cy],
                [-cx * sy * cz + sx * sz, cx * sy * sz + sx * cz, cx * cy],
            ],
            translation_cm,
        }
    }

    /// The pose of a column-major 4 × 4 (as `.frames` stores it). `None`
    /// when it is not rigid: a bottom row other than (0, 0, 0, 1), a
    /// rotation part that is not orthonormal with determinant +1, or a
    /// non-finite entry.
    pub fn from_column_major(m: &[f64; 16]) -> Option<Self> {
        if m.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let bottom = [m[3], m[7], m[11], m[15] - 1.0];
        if bottom.iter().any(|v| v.abs() > 1e-9) {
            return None;
        }
        let r = [[m[0], m[4], m[8]], [m[1], m[5], m[9]], [m[2], m[6], m[10]]];
        let rm = nalgebra::Matrix3::from_fn(|i, j| r[i][j]);
        let err = (rm.transpose() * rm - nalgebra::Matrix3::identity()).abs().max();
        if err > ROTATION_TOLERANCE || rm.determinant() <= 0.0 {
            return None;
        }
        Some(Self { rotation: r, translation_cm: [m[12], m[13], m[14]] })
    }

    /// 3DTK world point of a 3DTK scan point (both cm).
    pub fn apply_cm(&self, p: [f64; 3]) -> [f64; 3] {
        let r = &self.rotation;
        let t = &self.translation_cm;
        [0, 1, 2].map(|i| r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2] + t[i])
    }

    /// The same map in tilt3d's frames, metres: with C the axis change of
    /// [`to_tilt3d_frame`], R′ = C·R·Cᵀ and t′ = C·t (C has determinant −1,
    /// so R′ is again a proper rotation).
    pub fn to_tilt3d(&self) -> RigidTransform {
        let c = nalgebra::Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, 1.0, 0.0);
        let r = nalgebra::Matrix3::from_fn(|i, j| self.rotation[i][j]);
        let t = to_tilt3d_frame(self.translation_cm.map(|v| v / 100.0));
        RigidTransform { rotation: c * r * c.transpose(), translation: nalgebra::Vector3::from(t) }
    }
}

fn parse_numbers(line: &str, err: &impl Fn(String) -> DatasetError) -> Result<Vec<f64>, DatasetError> {
    line.split_ascii_whitespace()
        .map(|tok| match tok.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(_) => Err(err(format!("not finite: {tok:?}"))),
            Err(_) => Err(err(format!("not a number: {tok:?}"))),
        })
        .collect()
}

/// Parses a `.frames` file: every line must be 16 matrix entries plus a
/// type code; the last line's matrix is the registered pose.
pub fn parse_frames(text: &str, origin: &str) -> Result<TdtkPose, DatasetError> {
    let mut last = None;
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let err = |message: String| DatasetError::Parse { origin: origin.to_string(), line: k + 1, message };
        let vals = parse_numbers(line, &err)?;
        if vals.len() != 17 {
            return Err(err(format!("{} values, expected a 4 × 4 matrix (16) and a type code", vals.len())));
        }
        let m: [f64; 16] = vals[..16].try_into().expect("16 values");
        let pose = TdtkPose::from_column_major(&m)
            .ok_or_else(|| err("not a rigid transform (bottom row 0 0 0 1, orthonormal rotation)".into()))?;
        last = Some(pose);
    }
    last.ok_or_else(|| DatasetError::Parse { origin: origin.to_string(), line: 0, message: "no frames".into() })
}

/// Parses a `.pose` file: translation x y z (cm), then rotation rx ry rz (degrees).
pub fn parse_pose(text: &str, origin: &str) -> Result<TdtkPose, DatasetError> {
    let mut rows: Vec<[f64; 3]> = Vec::with_capacity(2);
    let mut last_line = 0;
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let err = |message: String| DatasetError::Parse { origin: origin.to_string(), line: k + 1, message };
        if rows.len() == 2 {
            return Err(err("unexpected third line (expected translation and rotation only)".into()));
        }
        let vals = parse_numbers(line, &err)?;
        let what = if rows.is_empty() { "translation x y z (cm)" } else { "rotation rx ry rz (degrees)" };
        rows.push(vals.try_into().map_err(|v: Vec<f64>| err(format!("{} values, expected the {what}", v.len())))?);
        last_line = k + 1;
    }
    if rows.len() != 2 {
        return Err(DatasetError::Parse {
            origin: origin.to_string(),
            line: last_line,
            message: format!("{} of 2 lines (translation, rotation): truncated", rows.len()),
        });
    }
    Ok(TdtkPose::from_euler_deg(rows[0], rows[1]))
}

fn read_text(path: &Path) -> Result<String, DatasetError> {
    std::fs::read_to_string(path).map_err(|e| DatasetError::Io { path: path.to_path_buf(), source: e })
}

/// Reads and parses a `scanNNN.frames` file.
pub fn load_frames(path: &Path) -> Result<TdtkPose, DatasetError> {
    parse_frames(&read_text(path)?, &path.display().to_string())
}

/// Reads and parses a `scanNNN.pose` file.
pub fn load_pose(path: &Path) -> Result<TdtkPose, DatasetError> {
    parse_pose(&read_text(path)?, &path.display().to_string())
}

impl TdtkScan {
    /// Mean tilt step between slices, degrees.
    pub fn tilt_step_deg(&self) -> f64 {
        let n = self.slices.len();
        if n < 2 { 0.0 } else { (self.slices[n - 1].tilt_deg - self.slices[0].tilt_deg) / (n - 1) as f64 }
    }

    /// Slice `i` as a cm-mode 0.5° scan packet (beam j at λ = −90° + 0.5°·j,
    /// two interlaced revolutions); ranges rounded to cm, invalid →
    /// [`NO_ECHO_INVALID`].
    pub fn scan_packet(&self, i: usize, seq: u64, first_beam_stamp_ns: u64) -> ScanPacket {
        let layout = LmsLayout { start_angle_cdeg: -9000, resolution_cdeg: 50, field_of_view_deg: 180, interlace: 2 };
        let words = self.slices[i].ranges_cm.iter().take(MAX_BEAMS).map(|&r| {
            if (r - TDTK_INVALID_CM).abs() < 0.05 || r.round() >= f64::from(tilt3d_shared_types::NO_ECHO_MIN) {
                NO_ECHO_INVALID
            } else {
                r.round() as u16
            }
        });
        cm_scan_packet(&layout, seq, first_beam_stamp_ns, words)
    }

    /// Replays the scan as a nodding table on a still robot: slice i starts
    /// at `t0_ns + i·period_ns`; the table holds slice i's tilt over the
    /// slice (two samples bracketing its beams) and moves at the mean tilt
    /// rate in between; the pose is the origin, stationary.
    pub fn replay(&self, t0_ns: u64, period_ns: u64) -> Vec<ReplayStep> {
        let rate = self.tilt_step_deg() / (period_ns as f64 * 1e-9);
        (0..self.slices.len())
            .map(|i| {
                let t = t0_ns + i as u64 * period_ns;
                let scan = self.scan_packet(i, i as u64, t);
                let tt = |seq: u64, stamp_ns: u64| TurntableState {
                    seq,
                    stamp_ns,
                    pan_deg: 0.0,
                    pitch_deg: self.slices[i].tilt_deg,
                    pitch_rate_dps: rate,
                    flags: turntable_flags::MOVING | turntable_flags::PROGRAM_RUNNING,
                    ..TurntableState::zeroed()
                };
                let pose = |seq: u64, stamp_ns: u64| PoseStamped {
                    seq,
                    stamp_ns,
                    flags: pose_flags::VALID | pose_flags::STATIONARY,
                    ..PoseStamped::zeroed()
                };
                let (a, b) = (scan.first_beam_stamp_ns, scan.last_beam_stamp_ns);
                ReplayStep {
                    turntable: [tt(2 * i as u64, a), tt(2 * i as u64 + 1, b)],
                    pose: [pose(2 * i as u64, a), pose(2 * i as u64 + 1, b)],
                    scan,
                }
            })
            .collect()
    }
}

/// Points within ±2 height steps (4 cm, the flatness threshold of Eq. 13:
/// closer than that is one surface) of the floor level belong to the floor.
pub const FLOOR_BAND_M: f64 = 0.04;

/// A fitted floor: z = `slope_x`·x + `slope_y`·y + `height_m`, scanner frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FloorPlane {
    /// The plane's height under the tilt axis (x = y = 0), m.
    pub height_m: f64,
    pub slope_x: f64,
    pub slope_y: f64,
    /// RMS of the fitted points about the plane, m.
    pub rms_m: f64,
    pub points: usize,
}

/// The floor of a tilting scan as tests/data/README.md measures its reference
/// figures ("plane fit of points at 1–6 m horizontal range"). `pts` in the
/// scanner frame (x forward, y left, z up; the tilt axis at the origin).
///
/// Candidates are the points 1–6 m away horizontally and more than 10 cm
/// below the axis. The floor's level is their trimmed mean (±[`FLOOR_BAND_M`],
/// iterated), seeded at the median height of those ≤ 2 m away and more than
/// 25 cm below (the floor the robot stands on); the plane is the least-squares
/// fit through the points of that band. `None` when there is no floor to fit.
pub fn floor_plane(pts: &[[f64; 3]]) -> Option<FloorPlane> {
    let cand: Vec<&[f64; 3]> =
        pts.iter().filter(|p| (1.0..=6.0).contains(&p[0].hypot(p[1])) && p[2] < -0.1 && p[2].is_finite()).collect();
    let mut near: Vec<f64> = cand.iter().filter(|p| p[0].hypot(p[1]) <= 2.0 && p[2] < -0.25).map(|p| p[2]).collect();
    if near.is_empty() {
        return None;
    }
    near.sort_by(f64::total_cmp);
    let mut level = near[near.len() / 2];
    for _ in 0..30 {
        let (sum, n) = cand
            .iter()
            .filter(|p| (p[2] - level).abs() <= FLOOR_BAND_M)
            .fold((0.0, 0usize), |(s, n), p| (s + p[2], n + 1));
        if n == 0 {
            return None;
        }
        level = sum / n as f64;
    }
    let band: Vec<&&[f64; 3]> = cand.iter().filter(|p| (p[2] - level).abs() <= FLOOR_BAND_M).collect();
    let (mut ata, mut atz) = (nalgebra::Matrix3::<f64>::zeros(), nalgebra::Vector3::<f64>::zeros());
    for p in &band {
        let row = nalgebra::Vector3::new(p[0], p[1], 1.0);
        ata += row * row.transpose();
        atz += row * p[2];
    }
    let c = ata.lu().solve(&atz)?;
    let sq: f64 = band.iter().map(|p| (p[2] - (c[0] * p[0] + c[1] * p[1] + c[2])).powi(2)).sum();
    Some(FloorPlane {
        height_m: c[2],
        slope_x: c[0],
        slope_y: c[1],
        rms_m: (sq / band.len() as f64).sqrt(),
        points: band.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_conversion_matches_the_scanner_model() {
        // 3DTK's point through our Eq. 1–2 with d₀ = d₁ = d₂ = 0: λ = a − 90°, γ_p = t.
        use crate::frames::{scan_plane_point, scanner_to_robot};
        let mount = tilt3d_config::MountConfig { d0_m: 0.0, d1_m: 0.0, d2_m: 0.0 };
        for &(r, a, t) in &[(250.0, 30.0, -20.0), (100.0, 90.0, 10.0), (400.0, 170.5, -48.7)] {
            let ours = to_tilt3d_frame(point_3dtk(r, a, t));
            let eq2 = scanner_to_robot(&mount, 0.0, f64::to_radians(t))
                .apply(&scan_plane_point(r, f64::to_radians(a - 90.0)));
            for k in 0..3 {
                assert!((ours[k] - eq2[k]).abs() < 1e-9, "{ours:?} vs {eq2:?}");
            }
        }
    }

    #[test]
    fn parse_errors_name_the_line() {
        let e = parse("# c\n1.0 2.0\n", "f.txt").unwrap_err().to_string();
        assert!(e.contains("f.txt line 2") && e.contains("2 values"), "{e}");
        let mut line = String::from("0.0");
        for _ in 0..360 {
            line.push_str(" 100.0");
        }
        let ok = parse(&line, "f").unwrap();
        assert_eq!(ok.slices.len(), 1);
        let e = parse(&line.replace(" 100.0", " x"), "f").unwrap_err().to_string();
        assert!(e.contains("not a number"), "{e}");
        assert!(parse("", "f").is_err());
    }

    #[test]
    fn pose_file_follows_3dtk_euler_order() {
        // EulerToMatrix4: M = Rx·Ry·Rz. Rz(90°) turns x into y; Rx(90°)
        // then turns that y into z: x ↦ z.
        let p = TdtkPose::from_euler_deg([0.0; 3], [90.0, 0.0, 90.0]);
        let q = p.apply_cm([1.0, 0.0, 0.0]);
        assert!((q[0]).abs() < 1e-12 && (q[1]).abs() < 1e-12 && (q[2] - 1.0).abs() < 1e-12, "{q:?}");
        let text = "10 20 30\n0 0 90\n";
        let p = parse_pose(text, "s.pose").unwrap();
        assert_eq!(p.apply_cm([1.0, 0.0, 0.0]).map(|v| (v * 1e9).round() / 1e9), [10.0, 21.0, 30.0]);
        let e = parse_pose("1 2 3\n", "s.pose").unwrap_err().to_string();
        assert!(e.contains("s.pose line 1") && e.contains("truncated"), "{e}");
        let e = parse_pose("1 2 3\n4 5\n", "s.pose").unwrap_err().to_string();
        assert!(e.contains("s.pose line 2") && e.contains("2 values"), "{e}");
    }

    #[test]
    fn frames_take_the_last_line_and_refuse_non_rigid_matrices() {
        let id = "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1 2\n";
        // Column-major: entries 12..14 are the translation.
        let moved = "0 1 0 0 -1 0 0 0 0 0 1 0 5 6 7 1 1\n";
        let p = parse_frames(&format!("{id}{moved}"), "f").unwrap();
        assert_eq!(p.translation_cm, [5.0, 6.0, 7.0]);
        // Column 0 = (0, 1, 0): x ↦ y.
        assert_eq!(p.apply_cm([1.0, 0.0, 0.0]), [5.0, 7.0, 7.0]);
        let e = parse_frames(&format!("{id}2 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1 2\n"), "f").unwrap_err().to_string();
        assert!(e.contains("f line 2") && e.contains("rigid"), "{e}");
        let e = parse_frames("1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n", "f").unwrap_err().to_string();
        assert!(e.contains("16 values"), "{e}");
        assert!(parse_frames("", "f").is_err());
    }

    #[test]
    fn tilt3d_pose_is_the_3dtk_pose_seen_in_our_axes() {
        // Transforming in 3DTK's frame and converting equals converting and
        // transforming with `to_tilt3d` (a registered pose of the data set).
        let m = [
            0.999913,
            -0.00438033,
            0.0124237,
            0.0,
            0.00421739,
            0.999905,
            0.0131114,
            0.0,
            -0.0124799,
            -0.0130579,
            0.999837,
            0.0,
            -3.6331,
            -9.08315,
            156.796,
            1.0,
        ];
        let pose = TdtkPose::from_column_major(&m).unwrap();
        let ours = pose.to_tilt3d();
        assert!((ours.rotation.determinant() - 1.0).abs() < 1e-3);
        for p in [[100.0, -40.0, 250.0], [-300.0, 10.0, 50.0]] {
            let a = to_tilt3d_frame(pose.apply_cm(p)).map(|v| v / 100.0);
            let b = ours.apply(&nalgebra::Vector3::from(to_tilt3d_frame(p).map(|v| v / 100.0)));
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() < 1e-9, "{a:?} vs {b:?}");
            }
        }
        // 156.8 cm along 3DTK's z (forward) is 1.568 m along our x.
        assert!((ours.translation.x - 1.56796).abs() < 1e-9 && (ours.translation.z + 0.0908315).abs() < 1e-9);
    }

    #[test]
    fn packets_use_the_no_echo_code_for_invalid() {
        let mut r = vec![123.4; 360];
        r[5] = TDTK_INVALID_CM;
        let s = TdtkScan { slices: vec![TdtkSlice { tilt_deg: 0.0, ranges_cm: r }] };
        let p = s.scan_packet(0, 7, 1000);
        assert_eq!(p.ranges()[0], 123);
        assert_eq!(p.ranges()[5], NO_ECHO_INVALID);
        assert_eq!(p.value_count, 360);
        // Interlace model: the last beam is 1.5 revolutions after beam 0.
        assert_eq!(p.last_beam_stamp_ns - p.first_beam_stamp_ns, 20_000_000);
    }
}
