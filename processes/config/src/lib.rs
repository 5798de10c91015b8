//! The robot's configuration: one TOML file, every section with the
//! defaults of docs/system.md, strictly parsed (`deny_unknown_fields`: a typo is
//! an error that names the key and its line) and validated (an out-of-range
//! value is an error that names the dotted key).
//!
//! Each section lives in its own module so that the crate that uses it owns
//! its documentation; the whole file is [`RobotConfig`].

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

mod bridge;
pub mod limits;
mod mapping;
mod mount;
mod process;
mod ros2;
mod scanner;
mod turntable;
pub mod validate;

pub use bridge::{BridgeConfig, BridgeRates, ROBOT_ID_MAX, ZenohLink, ZenohMode, check_locator, check_robot_id};
pub use mapping::{
    BlindAreaPolicy, CheckpointPolicy, DafConfig, EdgeFilterConfig, FilterConfig, FilterKind, FlatnessConfig,
    GridConfig, MapperConfig, SigmaPolicy, SmoothingConfig,
};
pub use mount::MountConfig;
pub use process::{IpcConfig, LogConfig, PoseConfig, RealtimeConfig, RealtimePolicy};
pub use ros2::{Ros2Config, Ros2Frames, Ros2Rates, TraversabilityConfig, check_namespace};
pub use scanner::{AcquisitionMode, ScannerConfig, ScannerUnit};
pub use turntable::{TurntableConfig, TurntableLimits, TurntableSegment};
pub use validate::{ConfigError, Validate, Violations};

/// The whole robot configuration file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct RobotConfig {
    pub mount: MountConfig,
    pub scanner: ScannerConfig,
    pub turntable: TurntableConfig,
    pub pose: PoseConfig,
    pub daf: DafConfig,
    pub filter: FilterConfig,
    pub grid: GridConfig,
    pub smoothing: SmoothingConfig,
    pub flatness: FlatnessConfig,
    pub mapper: MapperConfig,
    pub ipc: IpcConfig,
    pub log: LogConfig,
    pub realtime: RealtimeConfig,
    pub bridge: BridgeConfig,
}

impl Validate for RobotConfig {
    fn validate(&self, v: &mut Violations) {
        v.section("mount", |v| self.mount.validate(v));
        v.section("scanner", |v| self.scanner.validate(v));
        v.section("turntable", |v| self.turntable.validate(v));
        v.section("pose", |v| self.pose.validate(v));
        v.section("daf", |v| self.daf.validate(v));
        v.section("filter", |v| self.filter.validate(v));
        v.section("grid", |v| self.grid.validate(v));
        v.section("smoothing", |v| self.smoothing.validate(v));
        v.section("flatness", |v| self.flatness.validate(v));
        v.section("mapper", |v| self.mapper.validate(v));
        v.section("ipc", |v| self.ipc.validate(v));
        v.section("realtime", |v| self.realtime.validate(v));
        v.section("bridge", |v| self.bridge.validate(v));
    }
}

impl RobotConfig {
    /// Parses and validates a configuration from TOML text. `origin` names
    /// the source in error messages (usually the file path).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let cfg: RobotConfig = toml::from_str(text)
            .map_err(|e| ConfigError::Parse { origin: origin.to_string(), message: e.to_string() })?;
        cfg.validated(origin)
    }

    /// Reads, parses and validates a configuration file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| ConfigError::Read { path: path.to_path_buf(), message: e.to_string() })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// The file at `path`, or the built-in defaults when `path` is `None`.
    pub fn load_or_default(path: Option<&Path>) -> Result<Self, ConfigError> {
        match path {
            Some(p) => Self::load(p),
            None => Ok(Self::default()),
        }
    }

    /// Runs [`Validate`] and turns violations into an error.
    pub fn validated(self, origin: &str) -> Result<Self, ConfigError> {
        let mut v = Violations::default();
        self.validate(&mut v);
        v.into_result(origin)?;
        Ok(self)
    }

    /// The configuration as TOML (for `--print-config` and the example file).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_default()
    }
}

/// Resolves a path from the configuration relative to the config file's
/// directory (absolute paths stay as they are).
pub fn resolve_relative(config_path: Option<&Path>, p: &Path) -> PathBuf {
    if p.is_absolute() {
        return p.to_path_buf();
    }
    match config_path.and_then(Path::parent) {
        Some(dir) => dir.join(p),
        None => p.to_path_buf(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_match_system_md() {
        let c = RobotConfig::default().validated("defaults").unwrap();
        assert_eq!(c.mount.d1_m, 0.025);
        assert_eq!(c.mount.d2_m, 0.075);
        assert_eq!(c.daf.v_target_cmps, 100.0);
        assert_eq!(c.smoothing.radius_cells, 2);
        assert_eq!(c.flatness.obstacle_increment, 2);
        assert_eq!(c.flatness.obstacle_cap, 9);
        assert_eq!(c.scanner.cycle_ms, 40);
        assert_eq!(c.turntable.limits.pan_max_speed_dps, 16.0);
        assert_eq!(c.turntable.limits.pitch_max_speed_dps, 8.0);
    }

    #[test]
    fn round_trip_through_toml() {
        let c = RobotConfig::default();
        let text = c.to_toml();
        let back = RobotConfig::from_toml_str(&text, "roundtrip").unwrap();
        assert_eq!(c, back);
    }

    #[test]
    fn unknown_key_is_named_with_its_line() {
        let err = RobotConfig::from_toml_str("[daf]\nv_target_cmps = 100.0\nv_targte = 3\n", "robot.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("v_targte"), "{err}");
        assert!(err.contains("robot.toml"), "{err}");
        assert!(err.contains("line 3"), "{err}");
    }

    #[test]
    fn realtime_policy_is_fifo_or_rr() {
        let c = RobotConfig::from_toml_str("[realtime]\npolicy = \"rr\"\n", "robot.toml").unwrap();
        assert_eq!(c.realtime.policy, RealtimePolicy::Rr);
        assert_eq!(RobotConfig::default().realtime.policy, RealtimePolicy::Fifo);
        let err =
            RobotConfig::from_toml_str("[realtime]\npolicy = \"deadline\"\n", "robot.toml").unwrap_err().to_string();
        assert!(err.contains("policy") && err.contains("line 2"), "{err}");
    }

    #[test]
    fn the_outlier_test_is_off_or_at_least_one_allowance() {
        let parse =
            |k: &str| RobotConfig::from_toml_str(&format!("[filter.edge_aware]\noutlier_factor = {k}\n"), "r.toml");
        assert_eq!(parse("0.0").unwrap().filter.edge_aware.outlier_factor, 0.0);
        assert_eq!(parse("1.5").unwrap().filter.edge_aware.outlier_factor, 1.5);
        for bad in ["0.5", "-1.0", "nan"] {
            let err = parse(bad).unwrap_err().to_string();
            assert!(err.contains("filter.edge_aware.outlier_factor") && err.contains("0 (off)"), "{bad}: {err}");
        }
    }

    #[test]
    fn unknown_section_is_named() {
        let err = RobotConfig::from_toml_str("[dafx]\n", "robot.toml").unwrap_err().to_string();
        assert!(err.contains("dafx"), "{err}");
    }

    #[test]
    fn wrong_type_is_named() {
        let err =
            RobotConfig::from_toml_str("[smoothing]\nradius_cells = \"two\"\n", "r.toml").unwrap_err().to_string();
        assert!(err.contains("radius_cells"), "{err}");
    }

    #[test]
    fn out_of_range_value_names_the_dotted_key() {
        let err = RobotConfig::from_toml_str("[smoothing]\nk = -1.0\n", "r.toml").unwrap_err().to_string();
        assert!(err.contains("smoothing.k"), "{err}");
        let err = RobotConfig::from_toml_str("[scanner]\nbaud = 12345\n", "r.toml").unwrap_err().to_string();
        assert!(err.contains("scanner.baud"), "{err}");
        let err = RobotConfig::from_toml_str("[mount]\nd0_m = nan\n", "r.toml").unwrap_err().to_string();
        assert!(err.contains("mount.d0_m"), "{err}");
    }

    #[test]
    fn every_violation_is_reported_not_just_the_first() {
        let err = RobotConfig::from_toml_str("[smoothing]\nk = -1.0\n[flatness]\nobstacle_cap = 0\n", "r.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("smoothing.k") && err.contains("flatness.obstacle_cap"), "{err}");
    }

    #[test]
    fn turntable_program_out_of_limits_is_refused() {
        let text = "[[turntable.program]]\nkind = \"hold\"\npan_deg = 0.0\npitch_deg = -60.0\nduration_s = 1.0\n";
        let err = RobotConfig::from_toml_str(text, "r.toml").unwrap_err().to_string();
        assert!(err.contains("turntable.program[0].pitch_deg"), "{err}");
    }

    #[test]
    fn relative_paths_resolve_against_the_config_file() {
        let p = resolve_relative(Some(Path::new("/etc/tilt3d/robot.toml")), Path::new("maps"));
        assert_eq!(p, PathBuf::from("/etc/tilt3d/maps"));
        let p = resolve_relative(Some(Path::new("/etc/tilt3d/robot.toml")), Path::new("/var/maps"));
        assert_eq!(p, PathBuf::from("/var/maps"));
    }

    #[test]
    fn load_reports_a_missing_file_by_path() {
        let err = RobotConfig::load(Path::new("/nonexistent/robot.toml")).unwrap_err().to_string();
        assert!(err.contains("/nonexistent/robot.toml"), "{err}");
    }
}
