//! A 2-D CARMEN log (tests/data/README.md "carmen-lms") through the mapper.
//!
//! **Format.** `FLASER n r1..rn x y theta odom_x odom_y odom_theta
//! [ipc_ts host logger_ts]`, ranges in metres, (x, y, theta) the laser's
//! corrected pose (m, m, rad); gzip (by its magic bytes) or plain text;
//! other messages (PARAM, ODOM, NEFF, …) and `#` lines are skipped. The
//! beams run counter-clockwise from −fov/2 (our λ, Eq. 1): n = 181 / 361
//! are the LMS's 180° at 1° / 0.5°, 101 / 201 / 401 its 100° field, and a
//! log with one beam fewer (180, 360, …: the last beam dropped) keeps that
//! layout. Ranges become cm words as the driver maps them
//! ([`tilt3d_scanner::scan::map_value`]): 81.83–81.91 m are the scanner's
//! codes (81.91 m = "not valid", no echo), beyond is out of range, and 0
//! ("no reading") is invalid.
//!
//! **Geometry.** A horizontal scan plane at the scanner's height h: the
//! mount is d₀ = h, d₁ = d₂ = 0 (the logged pose is the laser's), the table
//! at pan 0 / pitch 0, the robot on z = 0 with pitch = roll = 0. Wall hits
//! land in their cells at height h.
//!
//! **What makes an obstacle (decided here).** A 2-D log never sees the
//! floor, so an elevation map of it needs an assumption about the cells
//! no beam hit. The replay takes the original's blind-area policy
//! (`smoothing.blind_area = "zero"`, docs/system.md §6.4): unobserved cells are
//! the ground plane, height 0, so a wall cell at h next to them has an
//! Eq. 13 gradient of h and Eq. 14 makes it an obstacle (h > the 4 cm
//! threshold for any real scanner mount). Two more settings follow:
//! - hole filling is off (`smoothing.min_known_for_fill = 81`): Eq. 12
//!   would spread h two cells around every wall line, leaving the wall's
//!   own cells flat (free) and moving the obstacle to the band's edges;
//! - free space: the cells a DAF-accepted beam crossed on its way to the
//!   wall (up to one cell before the hit) held nothing at height h; a
//!   crossed cell that the map has no judgement of yet (obstacle memory
//!   −1) gets one Eq. 13/14 judgement under the same policy: free (0) in
//!   open space, an obstacle next to a wall cell. Its height is not touched
//!   (it stays "blind" = 0), and cells the map has judged are left to the
//!   mapping core. Without this step the map would know the walls only.
//!
//! **Time base and DAF neighbours.** The log's timestamps are truncated
//! (tests/data/README.md) and its scans are key frames ~0.5 m and ~40° apart:
//! beam j of the next scan does not look at the surface beam j saw, so the
//! scans are no Eq. 10 neighbours of each other: scan k is fed with
//! seq = 2k (a sequence gap, the mapper's documented rule) and the DAF
//! judges each beam by its in-scan neighbours j ± 1. Scan k is stamped
//! `T0_NS + k · scan_period_s`; the pose speed (Eq. 11's v_robot) is the
//! distance to the previous scan's pose over that period, and forgetting
//! (docs/system.md §9) runs on the same clock.

use std::io::{BufRead, BufReader};

use bytemuck::Zeroable;
use std::path::Path;

use tilt3d_config::{BlindAreaPolicy, MountConfig, RobotConfig};
use tilt3d_mapper::datasets::{DatasetError, LmsLayout, cm_scan_packet};
use tilt3d_mapper::frames::{WorldPose, robot_to_world, scanner_to_robot};
use tilt3d_mapper::obstacle_memory::obstacle_update;
use tilt3d_mapper::{BeamDecision, ElevationGrid, Mapper};
use tilt3d_scanner::codec::{MeasuringMode, ScanGeometry};
use tilt3d_shared_types::{
    NO_ECHO_INVALID, NO_ECHO_MIN, NO_ECHO_OUT_OF_RANGE, OBSTACLE_UNKNOWN, PoseStamped, ScanPacket, TurntableState,
    pose_flags,
};

use crate::drive::{Progress, Step, drive};
use crate::error::ReplayError;
use crate::outputs::{Recorder, ReplaySummary};

/// Stamp of scan 0, ns.
pub const T0_NS: u64 = 1_000_000_000;
/// Hole filling off: more known cells than any smoothing window up to R = 4 holds.
pub const NO_HOLE_FILL: u32 = 81;

/// One FLASER line.
#[derive(Debug, Clone, PartialEq)]
pub struct CarmenScan {
    /// 1-based line number in the log.
    pub line: usize,
    pub ranges_m: Vec<f64>,
    /// The laser's pose: metres, metres, radians.
    pub x_m: f64,
    pub y_m: f64,
    pub theta_rad: f64,
}

/// The FLASER scans of a log.
#[derive(Debug, Clone, PartialEq)]
pub struct CarmenLog {
    pub scans: Vec<CarmenScan>,
    /// Lines of other message types (skipped).
    pub other_messages: usize,
}

/// The LMS layout of a scan with `n` beams (see the module docs).
pub fn layout(n: usize) -> Option<ScanGeometry> {
    ScanGeometry::from_value_count(n).or_else(|| ScanGeometry::from_value_count(n + 1))
}

/// Parses a log from `reader`; `origin` names it in errors.
pub fn parse(mut reader: impl BufRead, origin: &str) -> Result<CarmenLog, DatasetError> {
    let mut log = CarmenLog { scans: Vec::new(), other_messages: 0 };
    let mut buf = Vec::new();
    let mut line_no = 0usize;
    loop {
        buf.clear();
        line_no += 1;
        let err = |message: String| DatasetError::Parse { origin: origin.to_string(), line: line_no, message };
        let got = reader
            .read_until(b'\n', &mut buf)
            .map_err(|e| err(format!("cannot read (truncated or corrupt file?): {e}")))?;
        if got == 0 {
            break;
        }
        let text = std::str::from_utf8(&buf).map_err(|_| err("not text (invalid UTF-8)".into()))?;
        let text = text.trim();
        if text.is_empty() || text.starts_with('#') {
            continue;
        }
        let mut tokens = text.split_ascii_whitespace();
        if tokens.next() != Some("FLASER") {
            log.other_messages += 1;
            continue;
        }
        let tokens: Vec<&str> = tokens.collect();
        let n_tok = tokens.first().ok_or_else(|| err("FLASER without a beam count".into()))?;
        let n: usize = n_tok.parse().map_err(|_| err(format!("beam count {n_tok:?} is not a number")))?;
        if n == 0 || layout(n).is_none() {
            return Err(err(format!(
                "{n} beams is no LMS layout (181/361 for 180°, 101/201/401 for 100°, or one fewer)"
            )));
        }
        // After the ranges: x y theta odom_x odom_y odom_theta, then
        // optionally ipc_timestamp hostname logger_timestamp. Any other count
        // means a value too many or too few, which would shift the pose
        // fields silently: refused.
        let needed = 1 + n + 6;
        let stamped = needed + 3;
        if tokens.len() != needed && tokens.len() != stamped {
            return Err(err(format!(
                "FLASER with {n} beams has {needed} values after the tag (count, ranges, pose, odometry), \
                 or {stamped} with its timestamps and host; found {} (a value too many or missing?)",
                tokens.len()
            )));
        }
        if tokens.len() == stamped {
            for (k, what) in [(needed, "ipc timestamp"), (needed + 2, "logger timestamp")] {
                if tokens[k].parse::<f64>().is_err() {
                    return Err(err(format!("{what} {:?} is not a number (values shifted?)", tokens[k])));
                }
            }
        }
        let num = |k: usize, what: &str| -> Result<f64, DatasetError> {
            let t = tokens[k];
            match t.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                _ => Err(err(format!("{what} {t:?} is not a finite number"))),
            }
        };
        let mut ranges_m = Vec::with_capacity(n);
        for j in 0..n {
            let r = num(1 + j, &format!("range {j}"))?;
            if r < 0.0 {
                return Err(err(format!("range {j} is negative ({r})")));
            }
            ranges_m.push(r);
        }
        if let Some(first) = log.scans.first()
            && first.ranges_m.len() != n
        {
            return Err(err(format!(
                "{n} beams, the log's first scan (line {}) has {}",
                first.line,
                first.ranges_m.len()
            )));
        }
        let (x_m, y_m) = (num(1 + n, "x")?, num(2 + n, "y")?);
        tilt3d_config::limits::check_world_xy("pose", x_m, y_m).map_err(|e| err(e.to_string()))?;
        let theta_rad = num(3 + n, "theta")?;
        tilt3d_config::limits::check_in("pose theta (rad)", theta_rad, -100.0, 100.0)
            .map_err(|e| err(e.to_string()))?;
        log.scans.push(CarmenScan { line: line_no, x_m, y_m, theta_rad, ranges_m });
    }
    if log.scans.is_empty() {
        return Err(DatasetError::Parse {
            origin: origin.to_string(),
            line: line_no.saturating_sub(1),
            message: format!("no FLASER lines ({} other messages)", log.other_messages),
        });
    }
    Ok(log)
}

/// Reads and parses a log file, gzip-compressed or plain.
pub fn load(path: &Path) -> Result<CarmenLog, DatasetError> {
    let io = |e| DatasetError::Io { path: path.to_path_buf(), source: e };
    let mut file = BufReader::new(std::fs::File::open(path).map_err(io)?);
    let gzip = file.fill_buf().map_err(io)?.starts_with(&[0x1f, 0x8b]);
    let origin = path.display().to_string();
    if gzip { parse(BufReader::new(flate2::bufread::MultiGzDecoder::new(file)), &origin) } else { parse(file, &origin) }
}

/// A range in metres as the LMS's cm word (see the module docs).
pub fn range_word_cm(r_m: f64) -> u16 {
    let cm = (r_m * 100.0).round();
    if cm < 1.0 {
        NO_ECHO_INVALID
    } else if cm >= f64::from(NO_ECHO_MIN) {
        NO_ECHO_OUT_OF_RANGE
    } else {
        tilt3d_scanner::scan::map_value(cm as u16, MeasuringMode::DEFAULT).range
    }
}

impl CarmenScan {
    /// The scan as a cm-mode packet in its LMS layout, beam 0 at `first_beam_stamp_ns`.
    pub fn scan_packet(&self, seq: u64, first_beam_stamp_ns: u64) -> Option<ScanPacket> {
        let g = layout(self.ranges_m.len())?;
        let layout = LmsLayout {
            start_angle_cdeg: g.start_angle_cdeg(),
            resolution_cdeg: g.resolution_cdeg(),
            field_of_view_deg: g.field_of_view_deg(),
            interlace: g.interlace(),
        };
        Some(cm_scan_packet(&layout, seq, first_beam_stamp_ns, self.ranges_m.iter().map(|&r| range_word_cm(r))))
    }
}

/// Replay settings of a CARMEN log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CarmenOptions {
    /// Height of the scan plane above z = 0, metres; default: the
    /// configuration's scanner centre at zero pitch, d₀ + d₁.
    pub scanner_height_m: Option<f64>,
    /// Nominal time between logged scans, seconds.
    pub scan_period_s: f64,
    /// Replay only the first scans (None: all).
    pub max_scans: Option<usize>,
}

impl Default for CarmenOptions {
    fn default() -> Self {
        Self { scanner_height_m: None, scan_period_s: 1.0, max_scans: None }
    }
}

/// The configuration a 2-D log is mapped with: `cfg` with the settings of
/// the module docs imposed.
pub fn config_for_2d(cfg: &RobotConfig, scanner_height_m: f64) -> RobotConfig {
    let mut c = cfg.clone();
    c.mount = MountConfig { d0_m: scanner_height_m, d1_m: 0.0, d2_m: 0.0 };
    c.smoothing.blind_area = BlindAreaPolicy::Zero;
    c.smoothing.min_known_for_fill = NO_HOLE_FILL;
    c
}

/// The free-space step of the module docs along one beam from the scanner
/// at `from` to its hit at `to` (world x, y in metres). Returns the cells
/// judged.
pub fn judge_crossed_cells(
    grid: &mut ElevationGrid,
    flatness: &tilt3d_config::FlatnessConfig,
    from: [f64; 2],
    to: [f64; 2],
) -> u32 {
    let cell = grid.cell_m();
    let (dx, dy) = (to[0] - from[0], to[1] - from[1]);
    let len = dx.hypot(dy);
    let stop = len - cell;
    if stop.is_nan() || stop <= 0.0 {
        return 0;
    }
    let threshold_m = (flatness.threshold_cm / 100.0) as f32;
    // Half-cell steps visit every cell the segment crosses but for corners
    // it clips by less than half a cell.
    let step = 0.5 * cell;
    let samples = (stop / step) as usize;
    let (ux, uy) = (dx / len, dy / len);
    let mut last = None;
    let mut judged = 0;
    for k in 0..=samples {
        let s = k as f64 * step;
        let Some(c) = grid.cell_of(from[0] + ux * s, from[1] + uy * s) else { continue };
        if last == Some(c) {
            continue;
        }
        last = Some(c);
        if grid.obstacle(c.0, c.1) != OBSTACLE_UNKNOWN {
            continue;
        }
        grid.ensure_chunk(c.0, c.1);
        if let Some(g) = grid.gradient_m(c.0, c.1) {
            grid.set_obstacle(c.0, c.1, obstacle_update(OBSTACLE_UNKNOWN, g > threshold_m, flatness));
            judged += 1;
        }
    }
    judged
}

/// Replays the CARMEN log `path` into `out` (see the module docs).
pub fn replay_carmen(
    path: &Path,
    out: &Path,
    cfg: &RobotConfig,
    opts: &CarmenOptions,
    progress: &mut dyn FnMut(Progress),
) -> Result<ReplaySummary, ReplayError> {
    let origin = path.display().to_string();
    let bad = |message: String| ReplayError::Input { origin: origin.clone(), message };
    let height = opts.scanner_height_m.unwrap_or(cfg.mount.d0_m + cfg.mount.d1_m);
    if !(height > 0.0 && height <= cfg.grid.max_height_m) {
        return Err(bad(format!(
            "scanner height {height} m must lie in (0, grid.max_height_m = {}]",
            cfg.grid.max_height_m
        )));
    }
    if !(opts.scan_period_s.is_finite() && (0.05..=3600.0).contains(&opts.scan_period_s)) {
        return Err(bad(format!("scan period {} s must lie in [0.05, 3600]", opts.scan_period_s)));
    }
    let cfg = config_for_2d(cfg, height);
    if height * 100.0 <= cfg.flatness.threshold_cm {
        tracing::warn!(
            height_m = height,
            threshold_cm = cfg.flatness.threshold_cm,
            "scan plane below the flatness threshold: walls cannot become obstacles"
        );
    }
    let log = load(path)?;
    let count = opts.max_scans.unwrap_or(usize::MAX).min(log.scans.len());
    let scans = &log.scans[..count];
    tracing::info!(log = %origin, scans = count, of = log.scans.len(), height_m = height, period_s = opts.scan_period_s, "CARMEN log loaded");
    let mut mapper = Mapper::new(&cfg)?;
    let period_ns = (opts.scan_period_s * 1e9).round() as u64;
    let table_t = scanner_to_robot(&cfg.mount, 0.0, 0.0);
    let mut steps = Vec::with_capacity(count);
    let mut recorder = Recorder::new();
    for (k, s) in scans.iter().enumerate() {
        let at = format!("{origin} line {}", s.line);
        let packet = s.scan_packet(2 * k as u64, T0_NS + k as u64 * period_ns).ok_or_else(|| ReplayError::Input {
            origin: at.clone(),
            message: format!("{} beams is no LMS layout", s.ranges_m.len()),
        })?;
        let heading_deg = s.theta_rad.to_degrees();
        let (speed_mps, yaw_rate_dps) = match k.checked_sub(1).map(|i| &scans[i]) {
            Some(p) => (
                (s.x_m - p.x_m).hypot(s.y_m - p.y_m) / opts.scan_period_s,
                tilt3d_shared_types::wrap_deg(heading_deg - p.theta_rad.to_degrees()) / opts.scan_period_s,
            ),
            None => (0.0, 0.0),
        };
        let still = speed_mps == 0.0 && yaw_rate_dps == 0.0;
        let pose = |seq: u64, stamp_ns: u64| PoseStamped {
            seq,
            stamp_ns,
            x_m: s.x_m,
            y_m: s.y_m,
            heading_deg,
            linear_velocity_mps: speed_mps,
            angular_velocity_dps: yaw_rate_dps,
            flags: pose_flags::VALID | if still { pose_flags::STATIONARY } else { 0 },
            ..PoseStamped::zeroed()
        };
        let table = |seq: u64, stamp_ns: u64| TurntableState { seq, stamp_ns, ..TurntableState::zeroed() };
        let (a, b) = (packet.first_beam_stamp_ns, packet.last_beam_stamp_ns);
        let world = robot_to_world(&WorldPose {
            x_m: s.x_m,
            y_m: s.y_m,
            z_m: 0.0,
            heading_rad: s.theta_rad,
            pitch_rad: 0.0,
            roll_rad: 0.0,
        })
        .expect("a level pose has an attitude");
        let k2 = 2 * k as u64;
        steps.push(Step {
            turntable: [table(k2, a), table(k2 + 1, b)],
            pose: [pose(k2, a), pose(k2 + 1, b)],
            scan: packet,
            scanner_to_world: world.compose(&table_t),
        });
        recorder.push_path(s.x_m, s.y_m, heading_deg);
    }
    let flatness = cfg.flatness;
    let mut judged_free_space = 0u64;
    let sweep = |m: &mut Mapper, r: &tilt3d_mapper::ScanReport, step: &Step| {
        let o = step.scanner_to_world.translation;
        for j in 0..r.value_count {
            if r.decisions[j] == BeamDecision::Used as u8 {
                let p = r.points_world_m[j];
                judged_free_space += u64::from(judge_crossed_cells(
                    m.grid_mut(),
                    &flatness,
                    [o.x, o.y],
                    [f64::from(p[0]), f64::from(p[1])],
                ));
            }
        }
    };
    drive(&mut mapper, &steps, &origin, |seq| (seq / 2) as usize, &mut recorder, sweep, progress)?;
    let stamp_ns = steps.last().map_or(T0_NS, |s| s.scan.host_receive_stamp_ns);
    let name = path.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let info = serde_json::json!({
        "kind": "carmen",
        "log": origin,
        "scans_in_log": log.scans.len(),
        "scanner_height_m": height,
        "scan_period_s": opts.scan_period_s,
        "scan_seq": "2 × the scan's index in the log (no DAF scan neighbours)",
        "free_space_cells_judged": judged_free_space,
        "imposed": {
            "mount": { "d0_m": height, "d1_m": 0.0, "d2_m": 0.0 },
            "smoothing.blind_area": "zero",
            "smoothing.min_known_for_fill": NO_HOLE_FILL,
        },
    });
    let title = format!("CARMEN {} ({count} scans)", name.trim_end_matches(".gz").trim_end_matches(".log"));
    recorder.finish(&mapper, path, out, &title, stamp_ns, info)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flaser(n: usize, r: f64) -> String {
        let mut s = format!("FLASER {n}");
        for _ in 0..n {
            s.push_str(&format!(" {r}"));
        }
        s.push_str(" 1.0 2.0 0.5 1.0 2.0 0.5 1134863807.0 host 1134863807.1\n");
        s
    }

    #[test]
    fn parses_flaser_and_skips_other_messages() {
        let text = format!("# comment\nPARAM a 1\nODOM 0 0 0\n{}{}", flaser(361, 2.5), flaser(361, 81.91));
        let log = parse(text.as_bytes(), "t.log").unwrap();
        assert_eq!(log.scans.len(), 2);
        assert_eq!(log.other_messages, 2);
        assert_eq!(log.scans[0].line, 4);
        assert_eq!((log.scans[0].x_m, log.scans[0].y_m, log.scans[0].theta_rad), (1.0, 2.0, 0.5));
        let p = log.scans[0].scan_packet(4, 1000).unwrap();
        assert_eq!((p.value_count, p.start_angle_cdeg, p.resolution_cdeg, p.interlace), (361, -9000, 50, 2));
        assert_eq!(p.ranges()[0], 250);
        // 81.91 m is the LMS's "not valid" code, not a range.
        assert_eq!(log.scans[1].scan_packet(5, 0).unwrap().ranges()[7], NO_ECHO_INVALID);
        assert_eq!(range_word_cm(0.0), NO_ECHO_INVALID);
        assert_eq!(range_word_cm(81.0), 8100);
        assert_eq!(range_word_cm(120.0), NO_ECHO_OUT_OF_RANGE);
        // 180 beams: the 1° layout with its last beam dropped.
        let g = layout(180).unwrap();
        assert_eq!((g.resolution_cdeg(), g.start_angle_cdeg()), (100, -9000));
    }

    #[test]
    fn bad_lines_are_errors_naming_the_line() {
        let full = flaser(361, 2.5);
        let cases = [
            (format!("PARAM x\n{}", &full[..full.len() / 2]), "line 2", "a value too many or missing"),
            // One extra value would shift x, y, theta: refused, not misread.
            (full.replacen(" 2.5", " 2.5 2.5", 1), "line 1", "a value too many or missing"),
            (full.replacen(" 1.0 2.0 0.5", " 1e300 2.0 0.5", 1), "line 1", "pose x = 1e300"),
            ("FLASER 7 1 2 3 4 5 6 7 0 0 0 0 0 0\n".to_string(), "line 1", "no LMS layout"),
            (full.replacen(" 2.5", " 2,5", 1), "line 1", "range 0 \"2,5\""),
            (full.replacen(" 2.5", " -1", 3), "line 1", "negative"),
            (full.replacen(" 1.0 2.0 0.5", " nan 2.0 0.5", 1), "line 1", "x \"nan\""),
            (format!("{full}{}", flaser(181, 1.0)), "line 2", "first scan (line 1) has 361"),
            ("PARAM a 1\n".to_string(), "line 1", "no FLASER"),
            ("FLASER x\n".to_string(), "line 1", "not a number"),
        ];
        for (text, line, what) in cases {
            let e = parse(text.as_bytes(), "c.log").unwrap_err().to_string();
            assert!(e.contains(&format!("c.log {line}")) && e.contains(what), "{what}: {e}");
        }
        let e = parse(&b"FLASER 361 \xff\n"[..], "c.log").unwrap_err().to_string();
        assert!(e.contains("UTF-8"), "{e}");
    }
}
