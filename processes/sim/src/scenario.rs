//! Scenario files (docs/interfaces.md "Scenario file"): a simulated world, robot
//! and run, strictly parsed and validated.
//!
//! The format is a contract written by users and by independent harnesses,
//! so the rules are the documented ones:
//! - unknown keys are errors (serde `deny_unknown_fields`); the `toml` error
//!   text names the key with its line and column;
//! - only `name` and `duration_s` are required at the top level; every
//!   section has the documented defaults (an absent `[[turntable]]` program
//!   holds pan 0°, pitch −45° for the whole run); inside an entry
//!   (`[[box]]`, `[[wall]]`, …) the keys not marked optional are required;
//! - angles outside the turntable's hardware limits are errors; speeds are
//!   clamped to the hardware maxima (a warning names the key);
//! - semantic errors name the dotted key (`turntable[1].pitch_deg`) and, when
//!   the key is written in the file, its line.
//!
//! **Project extensions** (docs/interfaces.md allows new optional keys; the
//! contract itself is fixed). Both are optional; a file written to the
//! contract alone parses and runs as before:
//! - `reflectivity` (0..1) on `[[cylinder]]`, `[[wall]]` and
//!   `[[pedestrian]]`. The contract has it on `[[box]]` only, optional, shown
//!   as 0.5; every shape defaults to that same 0.5, so a contract file's
//!   shapes all echo alike.
//! - `[scanner] beam_jitter_deg`, the 1-σ scan-to-scan jitter of each beam's
//!   direction, default 0.1° (see [`ScannerSpec::beam_jitter_deg`]). The
//!   contract's `mixed_pixels = true` ("edge mixing within the 0.19 deg
//!   band") is realised with it: with 0 a stationary scene puts a beam inside
//!   the band only where an edge happens to fall (3 mixed pixels in the 10 s
//!   of `mixed-pixel-edge`), so the default keeps the contract's scenarios
//!   meaningful; `beam_jitter_deg = 0.0` gives exactly repeatable beams.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tilt3d_config::{MountConfig, TurntableLimits, TurntableSegment, Validate, Violations};

/// A scenario that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("cannot read scenario file {path}: {message}")]
    Read { path: PathBuf, message: String },
    /// Syntax, unknown key, wrong type or missing key; `toml`'s message names
    /// the key, the line and the column.
    #[error("invalid scenario {origin}: {message}")]
    Parse { origin: String, message: String },
    /// Values that parse but are not allowed, one line per dotted key.
    #[error("invalid scenario {origin}:\n{violations}")]
    Invalid { origin: String, violations: String },
    #[error("{name:?} is neither a scenario file nor a bundled scenario (bundled: {bundled})")]
    NotFound { name: String, bundled: String },
}

/// The whole scenario file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    /// Simulated time to run, seconds.
    pub duration_s: f64,
    /// Same seed ⇒ same run (every random stream derives from it).
    #[serde(default)]
    pub seed: u64,
    #[serde(default)]
    pub mount: MountConfig,
    #[serde(default)]
    pub robot: RobotSpec,
    /// The turntable program: segments in order, then the last repeats.
    #[serde(default)]
    pub turntable: Vec<TurntableSegment>,
    #[serde(default)]
    pub scanner: ScannerSpec,
    #[serde(default, rename = "box")]
    pub boxes: Vec<BoxSpec>,
    #[serde(default, rename = "cylinder")]
    pub cylinders: Vec<CylinderSpec>,
    #[serde(default, rename = "wall")]
    pub walls: Vec<WallSpec>,
    #[serde(default, rename = "pedestrian")]
    pub pedestrians: Vec<PedestrianSpec>,
    #[serde(default)]
    pub ground: GroundSpec,
}

/// `[robot]`: where the base starts and how it drives.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// x_m, y_m, heading_deg.
    #[serde(default)]
    pub start: [f64; 3],
    /// Cruise speed along the path, m/s (0 = stationary).
    #[serde(default)]
    pub speed_mps: f64,
    /// Waypoints x_m, y_m; the robot stops at the last.
    #[serde(default)]
    pub path: Vec<[f64; 2]>,
    #[serde(default)]
    pub noise: RobotNoise,
}

impl Default for RobotSpec {
    fn default() -> Self {
        Self { start: [0.0; 3], speed_mps: 0.0, path: Vec::new(), noise: RobotNoise::default() }
    }
}

/// `[robot.noise]`: dead-reckoning errors (all 0 = perfect).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotNoise {
    /// Relative distance error of the wheel odometry, e.g. 0.01.
    pub odometry_scale: f64,
    /// Heading drift of the gyro, deg/s.
    pub gyro_drift_dps: f64,
    /// 1-σ noise of the tilt sensor's pitch and roll, degrees.
    pub tilt_sigma_deg: f64,
}

/// `[scanner]`: the LMS291 and its error model (docs/system.md §1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScannerSpec {
    /// 0.25 (100° field), 0.5 or 1.0 (180° field).
    pub resolution_deg: f64,
    /// Gaussian range noise with σ_static of the range table.
    pub noise: bool,
    /// Edge mixing within the 0.19° spot.
    pub mixed_pixels: bool,
    /// Fraction of beams replaced by a random range (ambient-light spikes).
    pub pulse_noise_rate: f64,
    /// Beyond this the scanner reports no echo, metres (hardware: 80 m).
    pub max_range_m: f64,
    /// Fraction of telegrams corrupted on the wire (CRC fails, dropped whole).
    pub crc_error_rate: f64,
    /// Extension: 1-σ jitter of each beam's true direction within the scan
    /// plane, degrees, drawn per beam and scan. A perfectly repeatable beam
    /// never moves relative to a static edge, so a static scene would show
    /// mixed pixels only by the luck of where its edges fall between beams;
    /// the jitter is what makes the 0.19° band of docs/system.md §1 populate in a
    /// stationary experiment (§11.1), as it must for the original's DAF to
    /// have removed mixed pixels there by comparing successive scans. The
    /// default 0.1° is about half the angular uncertainty the design's own
    /// height-error budget takes for a beam (Δλ = 0.19°, Eq. 4–5); at 8 m it
    /// moves a point by 1.4 cm.
    pub beam_jitter_deg: f64,
}

impl Default for ScannerSpec {
    fn default() -> Self {
        Self {
            resolution_deg: 0.5,
            noise: true,
            mixed_pixels: true,
            pulse_noise_rate: 0.001,
            max_range_m: 80.0,
            crc_error_rate: 0.0,
            beam_jitter_deg: 0.1,
        }
    }
}

impl ScannerSpec {
    /// Field of view of the LMS291 variant this resolution needs: 0.25° only
    /// exists with the 100° field (docs/lms2xx-protocol.md §3.5).
    pub fn field_of_view_deg(&self) -> u16 {
        if self.resolution_deg == 0.25 { 100 } else { 180 }
    }

    /// Beams per scan: fov / resolution + 1 (361 at 0.5°).
    pub fn value_count(&self) -> usize {
        (f64::from(self.field_of_view_deg()) / self.resolution_deg).round() as usize + 1
    }

    /// Mirror revolutions per scan: 1° = 1, 0.5° = 2, 0.25° = 4 (§4.4 interlace).
    pub fn interlace(&self) -> u8 {
        (1.0 / self.resolution_deg).round().max(1.0) as u8
    }
}

fn default_reflectivity() -> f64 {
    0.5
}

/// `[[box]]`: an axis box standing on the ground, rotated by yaw.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxSpec {
    /// x_m, y_m of the footprint centre.
    pub center: [f64; 2],
    /// length_x, width_y, height (m).
    pub size: [f64; 3],
    #[serde(default)]
    pub yaw_deg: f64,
    #[serde(default = "default_reflectivity")]
    pub reflectivity: f64,
}

/// `[[cylinder]]`: a vertical cylinder standing on the ground.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CylinderSpec {
    pub center: [f64; 2],
    pub radius_m: f64,
    pub height_m: f64,
    #[serde(default = "default_reflectivity")]
    pub reflectivity: f64,
}

/// `[[wall]]`: a vertical slab between two points (its centre line), of the
/// given thickness; it ends exactly at `from` and `to`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WallSpec {
    pub from: [f64; 2],
    pub to: [f64; 2],
    pub height_m: f64,
    pub thickness_m: f64,
    #[serde(default = "default_reflectivity")]
    pub reflectivity: f64,
}

/// `[[pedestrian]]`: a cylinder walking its path back and forth, starting at
/// the first point at t = 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PedestrianSpec {
    pub path: Vec<[f64; 2]>,
    pub speed_mps: f64,
    pub radius_m: f64,
    pub height_m: f64,
    #[serde(default = "default_reflectivity")]
    pub reflectivity: f64,
}

/// `[ground]`: a plane through the world origin rising along `slope_dir_deg`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GroundSpec {
    pub slope_deg: f64,
    pub slope_dir_deg: f64,
}

/// The scenarios shipped with the simulator (copies of shared/scenarios).
/// `obstacle-course` (experiment 4) is the default run.
pub const BUNDLED: &[(&str, &str)] = &[
    ("obstacle-course", include_str!("../scenarios/obstacle-course.toml")),
    ("mixed-pixel-edge", include_str!("../scenarios/mixed-pixel-edge.toml")),
    ("rotating-table", include_str!("../scenarios/rotating-table.toml")),
    ("wall-corner", include_str!("../scenarios/wall-corner.toml")),
];

/// Name of the scenario the CLI runs when none is given.
pub const DEFAULT_SCENARIO: &str = "obstacle-course";

/// Steepest ground the simulated base can stand on, degrees.
pub const MAX_SLOPE_DEG: f64 = 30.0;
/// Fastest base the model accepts, m/s.
pub const MAX_ROBOT_SPEED_MPS: f64 = 2.0;
/// The LMS291's longest range (docs/system.md §1).
pub const LMS_MAX_RANGE_M: f64 = 80.0;

impl Scenario {
    /// Parses and validates scenario text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ScenarioError> {
        let scenario: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            origin: origin.to_string(),
            message: turntable_entry_at(text, &e)
                .and_then(|i| diagnose_turntable(text, i))
                .unwrap_or_else(|| e.to_string()),
        })?;
        let mut v = Violations::default();
        scenario.validate(&mut v);
        if let Err(e) = v.into_result(origin) {
            let listed = match e {
                tilt3d_config::ConfigError::Invalid { violations, .. } => violations,
                other => other.to_string(),
            };
            return Err(ScenarioError::Invalid {
                origin: origin.to_string(),
                violations: annotate_with_lines(text, &listed),
            });
        }
        for note in scenario.clamp_notes() {
            tracing::warn!(scenario = origin, "{}", annotate_with_lines(text, &note).trim_start());
        }
        Ok(scenario)
    }

    /// Reads, parses and validates a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| ScenarioError::Read { path: path.to_path_buf(), message: e.to_string() })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// A bundled scenario by name (see [`BUNDLED`]).
    pub fn bundled(name: &str) -> Option<Self> {
        let (_, text) = BUNDLED.iter().find(|(n, _)| *n == name)?;
        // The bundled files are tested to parse; a failure here is a build defect.
        Self::from_toml_str(text, &format!("bundled:{name}")).ok()
    }

    /// `arg` as a file path if such a file exists, else as a bundled name.
    pub fn resolve(arg: &str) -> Result<Self, ScenarioError> {
        let path = Path::new(arg);
        if path.is_file() {
            return Self::load(path);
        }
        Self::bundled(arg).ok_or_else(|| ScenarioError::NotFound {
            name: arg.to_string(),
            bundled: BUNDLED.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", "),
        })
    }

    /// The hardware limits the program is checked against (docs/system.md §2).
    pub fn turntable_limits(&self) -> TurntableLimits {
        TurntableLimits::default()
    }

    /// The program to run: the file's segments, or holding pan 0°, pitch
    /// −45° (looking ahead at the ground) for the whole run.
    pub fn program(&self) -> Vec<TurntableSegment> {
        if self.turntable.is_empty() {
            vec![TurntableSegment::Hold { pan_deg: 0.0, pitch_deg: -45.0, duration_s: self.duration_s }]
        } else {
            self.turntable.clone()
        }
    }

    /// Speeds above the hardware maxima, which are clamped (docs/interfaces.md),
    /// one "  key: reason" line each.
    pub fn clamp_notes(&self) -> Vec<String> {
        let limits = self.turntable_limits();
        let mut notes = Vec::new();
        for (i, seg) in self.turntable.iter().enumerate() {
            let (asked, max) = match *seg {
                TurntableSegment::Nod { speed_dps: Some(s), .. } => (s, limits.pitch_max_speed_dps),
                TurntableSegment::Sweep { speed_dps: Some(s), .. } => (s, limits.pan_max_speed_dps),
                _ => continue,
            };
            if asked > max {
                notes.push(format!(
                    "  turntable[{i}].speed_dps: {asked} deg/s is clamped to the hardware maximum {max}"
                ));
            }
        }
        notes
    }
}

impl Validate for Scenario {
    fn validate(&self, v: &mut Violations) {
        if self.name.trim().is_empty() {
            v.push("name", "must not be empty");
        }
        v.range("duration_s", self.duration_s, 1e-3, 86_400.0);
        v.section("mount", |v| self.mount.validate(v));
        v.section("robot", |v| {
            let r = &self.robot;
            finite_all(v, "start", &r.start);
            v.range("speed_mps", r.speed_mps, 0.0, MAX_ROBOT_SPEED_MPS);
            for (i, p) in r.path.iter().enumerate() {
                finite_all(v, &format!("path[{i}]"), p);
            }
            v.section("noise", |v| {
                v.range("odometry_scale", r.noise.odometry_scale, 0.0, 0.5);
                v.range("gyro_drift_dps", r.noise.gyro_drift_dps, 0.0, 10.0);
                v.range("tilt_sigma_deg", r.noise.tilt_sigma_deg, 0.0, 10.0);
            });
        });
        let limits = self.turntable_limits();
        for (i, seg) in self.turntable.iter().enumerate() {
            v.section(&format!("turntable[{i}]"), |v| seg.check(&limits, v));
        }
        v.section("scanner", |v| {
            let s = &self.scanner;
            if ![0.25, 0.5, 1.0].contains(&s.resolution_deg) {
                v.push("resolution_deg", format!("{} is not one of 0.25, 0.5, 1.0", s.resolution_deg));
            }
            v.range("pulse_noise_rate", s.pulse_noise_rate, 0.0, 1.0);
            v.range("crc_error_rate", s.crc_error_rate, 0.0, 1.0);
            if !(s.max_range_m.is_finite() && s.max_range_m > 0.0 && s.max_range_m <= LMS_MAX_RANGE_M) {
                v.push(
                    "max_range_m",
                    format!("{} is outside (0, {LMS_MAX_RANGE_M}] (the LMS291's range)", s.max_range_m),
                );
            }
            v.range("beam_jitter_deg", s.beam_jitter_deg, 0.0, 1.0);
        });
        for (i, b) in self.boxes.iter().enumerate() {
            v.section(&format!("box[{i}]"), |v| {
                finite_all(v, "center", &b.center);
                for (k, x) in b.size.iter().enumerate() {
                    if !(x.is_finite() && *x > 0.0) {
                        v.push("size", format!("size[{k}] = {x} must be a finite length > 0"));
                    }
                }
                v.range("yaw_deg", b.yaw_deg, -360.0, 360.0);
                v.range("reflectivity", b.reflectivity, 0.0, 1.0);
            });
        }
        for (i, c) in self.cylinders.iter().enumerate() {
            v.section(&format!("cylinder[{i}]"), |v| {
                finite_all(v, "center", &c.center);
                v.positive("radius_m", c.radius_m);
                v.positive("height_m", c.height_m);
                v.range("reflectivity", c.reflectivity, 0.0, 1.0);
            });
        }
        for (i, w) in self.walls.iter().enumerate() {
            v.section(&format!("wall[{i}]"), |v| {
                finite_all(v, "from", &w.from);
                finite_all(v, "to", &w.to);
                if (w.to[0] - w.from[0]).hypot(w.to[1] - w.from[1]) < 1e-6 {
                    v.push("to", "must differ from `from` (a wall needs a length)");
                }
                v.positive("height_m", w.height_m);
                v.positive("thickness_m", w.thickness_m);
                v.range("reflectivity", w.reflectivity, 0.0, 1.0);
            });
        }
        for (i, p) in self.pedestrians.iter().enumerate() {
            v.section(&format!("pedestrian[{i}]"), |v| {
                if p.path.is_empty() {
                    v.push("path", "needs at least one point");
                }
                for (k, q) in p.path.iter().enumerate() {
                    finite_all(v, &format!("path[{k}]"), q);
                }
                v.range("speed_mps", p.speed_mps, 0.0, 10.0);
                v.positive("radius_m", p.radius_m);
                v.positive("height_m", p.height_m);
                v.range("reflectivity", p.reflectivity, 0.0, 1.0);
            });
        }
        v.section("ground", |v| {
            v.range("slope_deg", self.ground.slope_deg, -MAX_SLOPE_DEG, MAX_SLOPE_DEG);
            v.range("slope_dir_deg", self.ground.slope_dir_deg, -360.0, 360.0);
        });
    }
}

/// Positions: finite and within the world the map can hold
/// (`tilt3d_config::limits::WORLD_LIMIT_M`); a robot that starts 6e7 m
/// away would map nothing and still exit 0.
fn finite_all(v: &mut Violations, key: &str, values: &[f64]) {
    use tilt3d_config::limits::WORLD_LIMIT_M;
    if values.iter().any(|x| !x.is_finite() || x.abs() > WORLD_LIMIT_M) {
        let shown: Vec<String> = values.iter().map(|&x| tilt3d_config::validate::Num(x).to_string()).collect();
        v.push(key, format!("[{}] must be finite and within ±{} m", shown.join(", "), WORLD_LIMIT_M));
    }
}

/// Which `[[turntable]]` entry a parse error points at: serde reports an
/// error inside an internally tagged entry at the entry's header line.
fn turntable_entry_at(text: &str, e: &toml::de::Error) -> Option<usize> {
    let start = e.span()?.start.min(text.len());
    let line_start = text[..start].rfind('\n').map_or(0, |p| p + 1);
    let line = text[line_start..].lines().next().unwrap_or("");
    if line.trim() != "[[turntable]]" {
        return None;
    }
    Some(text[..line_start].lines().filter(|l| l.trim() == "[[turntable]]").count())
}

/// Precise message for a bad `[[turntable]]` entry.
///
/// The segments are an internally tagged enum, which serde buffers before it
/// picks the variant: its errors point at the entry's header and a wrong type
/// does not name its key. Each entry is checked again here against the
/// fields of its kind, and the error names `turntable[i].key` and its line.
fn diagnose_turntable(text: &str, entry: usize) -> Option<String> {
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct HoldFields {
        kind: String,
        pan_deg: f64,
        pitch_deg: f64,
        duration_s: f64,
    }
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct NodFields {
        kind: String,
        pan_deg: f64,
        pitch_min_deg: f64,
        pitch_max_deg: f64,
        duration_s: f64,
        speed_dps: Option<f64>,
    }
    #[derive(Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct SweepFields {
        kind: String,
        pitch_deg: f64,
        pan_min_deg: f64,
        pan_max_deg: f64,
        duration_s: f64,
        speed_dps: Option<f64>,
    }
    let doc: toml::Table = toml::from_str(text).ok()?;
    let entries = doc.get("turntable")?.as_array()?;
    for (i, e) in entries.iter().enumerate().filter(|(i, _)| *i == entry) {
        let table = e.as_table()?;
        let snippet = toml::to_string(table).ok()?;
        let kind = table.get("kind").and_then(|k| k.as_str()).unwrap_or("");
        let result = match kind {
            "hold" => toml::from_str::<HoldFields>(&snippet).map(drop),
            "nod" => toml::from_str::<NodFields>(&snippet).map(drop),
            "sweep" => toml::from_str::<SweepFields>(&snippet).map(drop),
            _ => {
                let key = format!("turntable[{i}].kind");
                let at = locate_key(text, &key).map(|n| format!(" (line {n})")).unwrap_or_default();
                return Some(format!("{key}{at}: {kind:?} is not one of \"hold\", \"nod\", \"sweep\""));
            }
        };
        let Err(e) = result else { continue };
        // The key is the one written on the line the error points at, unless
        // the error is about the whole entry (a missing field).
        let key = match e.span() {
            Some(span) if !e.message().starts_with("missing field") => {
                let line_start = snippet[..span.start.min(snippet.len())].rfind('\n').map_or(0, |p| p + 1);
                snippet[line_start..].split(['=', '\n']).next().map(|k| k.trim().to_string()).filter(|k| !k.is_empty())
            }
            _ => None,
        };
        let dotted = match &key {
            Some(k) => format!("turntable[{i}].{k}"),
            None => format!("turntable[{i}]"),
        };
        let at = locate_key(text, &dotted).map(|n| format!(" (line {n})")).unwrap_or_default();
        return Some(format!("{dotted}{at}: {}", e.message()));
    }
    None
}

/// Rewrites each "  key: reason" line as "  key (line N): reason" where the
/// key (or, failing that, its table) is written in `text`.
fn annotate_with_lines(text: &str, listed: &str) -> String {
    listed
        .lines()
        .map(|line| {
            let trimmed = line.trim_start();
            let Some((key, reason)) = trimmed.split_once(": ") else {
                return line.to_string();
            };
            match locate_key(text, key) {
                Some(n) => format!("  {key} (line {n}): {reason}"),
                None => format!("  {key}: {reason}"),
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// The 1-based line where a dotted key (`turntable[1].pitch_deg`,
/// `robot.noise.gyro_drift_dps`, `box[0].size`) is written in a TOML text in
/// the usual one-key-per-line layout; falls back to the line of the key's
/// table (`[[turntable]]` number 1) when the key itself is not written.
pub fn locate_key(text: &str, dotted: &str) -> Option<usize> {
    let dotted = strip_index_suffix(dotted);
    let mut table = String::new();
    let mut array_counts: Vec<(String, usize)> = Vec::new();
    let mut table_line = None;
    let (target_table, _) = dotted.rsplit_once('.').unwrap_or(("", dotted));
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if let Some(name) = line.strip_prefix("[[").and_then(|l| l.split("]]").next()) {
            let name = resolve_table(name.trim(), &array_counts);
            let idx = match array_counts.iter_mut().find(|(n, _)| *n == name) {
                Some((_, c)) => {
                    *c += 1;
                    *c - 1
                }
                None => {
                    array_counts.push((name.clone(), 1));
                    0
                }
            };
            table = format!("{name}[{idx}]");
        } else if let Some(name) = line.strip_prefix('[').and_then(|l| l.split(']').next()) {
            table = resolve_table(name.trim(), &array_counts);
        } else if let Some((key, _)) = line.split_once('=') {
            let key = key.trim();
            if key.is_empty() || key.starts_with('#') {
                continue;
            }
            let full = if table.is_empty() { key.to_string() } else { format!("{table}.{key}") };
            if full == dotted {
                return Some(i + 1);
            }
            continue;
        } else {
            continue;
        }
        if table == dotted {
            return Some(i + 1);
        }
        if table == target_table && table_line.is_none() {
            table_line = Some(i + 1);
        }
    }
    table_line
}

/// `path[3]` names an element of the array written at `path`.
fn strip_index_suffix(key: &str) -> &str {
    match key.rsplit_once('.') {
        Some((_, last)) if last.ends_with(']') && last.contains('[') => {
            let cut = key.len() - (last.len() - last.find('[').unwrap_or(last.len()));
            &key[..cut]
        }
        None if key.ends_with(']') && !key.ends_with("]]") && !key.contains('.') => {
            // A top-level array element such as `turntable[1]` stays as it is.
            key
        }
        _ => key,
    }
}

/// Turns a header `a.b` into the table path, with the current index of any
/// prefix that is an array of tables (`[box.x]` after `[[box]]` → `box[2].x`).
fn resolve_table(name: &str, arrays: &[(String, usize)]) -> String {
    let mut out = String::new();
    let mut plain = String::new();
    for part in name.split('.') {
        let part = part.trim();
        if !plain.is_empty() {
            plain.push('.');
            out.push('.');
        }
        plain.push_str(part);
        out.push_str(part);
        if let Some((_, c)) = arrays.iter().find(|(n, _)| *n == plain) {
            out.push_str(&format!("[{}]", c.saturating_sub(1)));
        }
    }
    // The last component of a `[[...]]` header gets its index from the caller.
    if let Some((_, c)) = arrays.iter().find(|(n, _)| *n == plain) {
        let suffix = format!("[{}]", c.saturating_sub(1));
        if out.ends_with(&suffix) {
            out.truncate(out.len() - suffix.len());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_bundled_scenario_parses() {
        for (name, text) in BUNDLED {
            let s = Scenario::from_toml_str(text, name).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(s.name, *name);
        }
    }

    #[test]
    fn defaults_follow_interfaces_md() {
        let s = Scenario::from_toml_str("name = \"x\"\nduration_s = 2.0\n", "t").unwrap();
        assert_eq!(s.seed, 0);
        assert_eq!(s.scanner.resolution_deg, 0.5);
        assert!(s.scanner.noise && s.scanner.mixed_pixels);
        assert_eq!(s.scanner.pulse_noise_rate, 0.001);
        assert_eq!(s.scanner.max_range_m, 80.0);
        assert_eq!(s.scanner.crc_error_rate, 0.0);
        assert_eq!(s.mount.d1_m, 0.025);
        assert_eq!(s.robot.speed_mps, 0.0);
        assert_eq!(s.program().len(), 1);
        assert_eq!(s.scanner.value_count(), 361);
        assert_eq!(s.scanner.interlace(), 2);
    }

    #[test]
    fn extension_keys_are_optional_with_the_documented_defaults() {
        // Shapes written to the contract alone (no `reflectivity` but on the
        // box, no `beam_jitter_deg`) parse, and echo like the contract's box.
        let text = "name = \"x\"\nduration_s = 2.0\n[[box]]\ncenter = [2.0, 0.3]\nsize = [0.3, 0.3, 0.1]\n\
                    [[cylinder]]\ncenter = [3.0, -0.5]\nradius_m = 0.055\nheight_m = 0.4\n\
                    [[wall]]\nfrom = [5.0, -2.0]\nto = [5.0, 2.0]\nheight_m = 1.0\nthickness_m = 0.1\n\
                    [[pedestrian]]\npath = [[6.0, -3.0], [6.0, 3.0]]\nspeed_mps = 1.0\nradius_m = 0.25\nheight_m = 1.7\n";
        let s = Scenario::from_toml_str(text, "t").unwrap();
        assert_eq!(s.boxes[0].reflectivity, 0.5);
        assert_eq!(s.cylinders[0].reflectivity, 0.5);
        assert_eq!(s.walls[0].reflectivity, 0.5);
        assert_eq!(s.pedestrians[0].reflectivity, 0.5);
        assert_eq!(s.scanner.beam_jitter_deg, 0.1);
        let s =
            Scenario::from_toml_str("name = \"x\"\nduration_s = 2.0\n[scanner]\nbeam_jitter_deg = 0.0\n", "t").unwrap();
        assert_eq!(s.scanner.beam_jitter_deg, 0.0);
    }

    #[test]
    fn locate_key_finds_array_entries_and_subtables() {
        let text = "name = \"a\"\n[robot.noise]\ngyro_drift_dps = 1\n[[turntable]]\nkind = \"hold\"\n\
                    [[turntable]]\nkind = \"nod\"\npitch_min_deg = -60\n[[box]]\ncenter = [1, 2]\n";
        assert_eq!(locate_key(text, "name"), Some(1));
        assert_eq!(locate_key(text, "robot.noise.gyro_drift_dps"), Some(3));
        assert_eq!(locate_key(text, "turntable[1].pitch_min_deg"), Some(8));
        assert_eq!(locate_key(text, "turntable[1]"), Some(6));
        // A key that is not written falls back to its table's header.
        assert_eq!(locate_key(text, "turntable[0].duration_s"), Some(4));
        assert_eq!(locate_key(text, "box[0].center"), Some(10));
        assert_eq!(locate_key(text, "robot.path[2]"), None);
    }
}
