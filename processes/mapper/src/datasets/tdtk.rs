//! 3DTK tilting-LMS scans (`shared/data/3dtk-tilting-lms/scanNNN_ranges_cm.txt`,
//! data/README.md): one line per tilt slice, `tilt_deg` then 360 ranges in cm
//! for beam angles a = 0.0°, 0.5°, …, 179.5°; the point is
//! r·(cos a, sin a·sin t, sin a·cos t) in 3DTK's left-handed frame (x right,
//! y up, z forward). 3276.7 cm is the scanner's "not valid" code.
//!
//! In tilt3d's frames (system.md §4, x forward, y left, z up) that point is
//! (r sin a cos t, −r cos a, r sin a sin t): beam angle λ = a − 90° (a = 0
//! looks right, λ = −90°), and the tilt t is the table pitch γ_p (positive
//! up) of a scanner whose centre sits on the tilt axis (d₁ = d₂ = 0). The
//! slices are the DAF's scan index i, the beams its j.

use std::path::Path;

use bytemuck::Zeroable;
use tilt3d_shared_types::{
    LMS_REVOLUTION_NS, MAX_BEAMS, NO_ECHO_INVALID, PoseStamped, RangeUnit, ScanPacket, TurntableState, pose_flags,
    turntable_flags,
};

use super::DatasetError;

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
pub fn parse(text: &str, origin: &str) -> Result<TdtkScan, DatasetError> {
    let mut slices = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let err = |message: String| DatasetError::Parse { origin: origin.to_string(), line: k + 1, message };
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
        slices.push(TdtkSlice { tilt_deg: vals[0], ranges_cm: vals[1..].to_vec() });
    }
    if slices.is_empty() {
        return Err(DatasetError::Parse { origin: origin.to_string(), line: 0, message: "no slices".into() });
    }
    Ok(TdtkScan { slices })
}

/// Reads and parses a `scanNNN_ranges_cm.txt` file.
pub fn load(path: &Path) -> Result<TdtkScan, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|e| DatasetError::Io { path: path.to_path_buf(), source: e })?;
    parse(&text, &path.display().to_string())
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
        let mut p = ScanPacket::zeroed();
        p.seq = seq;
        p.start_angle_cdeg = -9000;
        p.resolution_cdeg = 50;
        p.field_of_view_deg = 180;
        p.value_count = TDTK_BEAMS as u16;
        p.interlace = 2;
        p.unit = RangeUnit::Centimetre as u8;
        for (w, &r) in p.ranges.iter_mut().zip(&self.slices[i].ranges_cm).take(MAX_BEAMS) {
            *w = if (r - TDTK_INVALID_CM).abs() < 0.05 || r.round() >= f64::from(tilt3d_shared_types::NO_ECHO_MIN) {
                NO_ECHO_INVALID
            } else {
                r.round() as u16
            };
        }
        p.first_beam_stamp_ns = first_beam_stamp_ns;
        p.last_beam_stamp_ns = first_beam_stamp_ns + (p.last_beam_phase() * LMS_REVOLUTION_NS as f64).round() as u64;
        p.host_receive_stamp_ns = p.last_beam_stamp_ns + 15_000_000;
        p.publish_stamp_ns = p.host_receive_stamp_ns;
        p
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
