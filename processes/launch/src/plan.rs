//! The launch plan: which world, which robot configuration, where the run
//! writes, how restarts back off. One TOML file (deploy/sim/launch.toml).

use std::path::{Path, PathBuf};

use serde::Deserialize;
use tilt3d_config::{RobotConfig, Validate, Violations, resolve_relative};

/// Every process the launcher can start, by role (the names `extra_args`
/// and the logs use).
pub const GROUP_PROCESSES: [&str; 7] = ["sim", "scanner", "turntable", "pose", "mapper", "viz", "bridge"];

/// Restart policy for a process that died.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RestartPolicy {
    /// First delay before a restart, ms; doubles per consecutive death.
    pub min_backoff_ms: u64,
    pub max_backoff_ms: u64,
    /// A process that ran this long counts as healthy again (backoff resets), s.
    pub healthy_after_s: f64,
}

impl Default for RestartPolicy {
    fn default() -> Self {
        Self { min_backoff_ms: 200, max_backoff_ms: 5000, healthy_after_s: 10.0 }
    }
}

/// The live view and recording of a run (`tilt3d-viz`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VizLaunch {
    /// Start `tilt3d-viz` with the group.
    pub enabled: bool,
    /// Record the run into `<out_dir>/<scenario>/run.mcap`.
    pub record: bool,
    /// Serve the live Foxglove WebSocket view. If the address is taken (say,
    /// by another run), the run goes on recording without it (logged).
    pub server: bool,
    /// `host:port` of the live view; port 0 = any free port (tests that run
    /// several groups at once).
    pub bind: String,
}

impl Default for VizLaunch {
    fn default() -> Self {
        Self { enabled: true, record: true, server: true, bind: "127.0.0.1:8765".to_string() }
    }
}

/// The group's streams over Zenoh (`tilt3d-bridge`; its link, robot id and
/// rates are the robot configuration's `[bridge]` section).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeLaunch {
    /// Start `tilt3d-bridge` with the group (restarted like a robot process).
    pub enabled: bool,
}

/// The launch file as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaunchFile {
    /// Scenario file, relative to the launch file.
    pub scenario: PathBuf,
    /// Robot configuration the processes get, relative to the launch file.
    pub robot_config: PathBuf,
    /// Output root, relative to the launch file; the run writes `<out_dir>/<scenario name>/`.
    pub out_dir: PathBuf,
    /// Seconds to keep running after the scenario's duration before shutting down.
    #[serde(default = "default_extra_time")]
    pub extra_time_s: f64,
    /// Seconds the simulated robot waits at its start pose for the group to
    /// attach before the scenario starts.
    #[serde(default = "default_start_delay")]
    pub start_delay_s: f64,
    /// Give the run its own iceoryx2 root path and prefix (true unless the
    /// group must be reachable by outside tools at the configured ones).
    #[serde(default = "default_true")]
    pub isolate_ipc: bool,
    /// Period of the status line, ms.
    #[serde(default = "default_status_ms")]
    pub status_period_ms: u64,
    #[serde(default)]
    pub restart: RestartPolicy,
    /// Extra command-line arguments per process (`sim`, `scanner`,
    /// `turntable`, `pose`, `mapper`), e.g. `mapper = ["--inject-delay-ms", "25"]`.
    #[serde(default)]
    pub extra_args: std::collections::BTreeMap<String, Vec<String>>,
    #[serde(default)]
    pub viz: VizLaunch,
    #[serde(default)]
    pub bridge: BridgeLaunch,
}

fn default_extra_time() -> f64 {
    1.0
}
fn default_start_delay() -> f64 {
    2.0
}
fn default_true() -> bool {
    true
}
fn default_status_ms() -> u64 {
    1000
}

/// Why a launch plan cannot run.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error("cannot read {path}: {message}")]
    Read { path: PathBuf, message: String },
    #[error("invalid launch file {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("invalid launch file {path}:\n{violations}")]
    Invalid { path: PathBuf, violations: String },
    #[error("scenario {path}: {message}")]
    Scenario { path: PathBuf, message: String },
    #[error(transparent)]
    Config(#[from] tilt3d_config::ConfigError),
    #[error("output directory: {0}")]
    OutDir(#[from] tilt3d_files::FileError),
}

/// What the launcher needs to know of the scenario (the simulator owns the
/// full format; these two keys are required by docs/interfaces.md).
#[derive(Debug, Clone, Deserialize)]
struct ScenarioHead {
    name: String,
    duration_s: f64,
    start: [f64; 3],
}

/// A resolved plan: absolute paths, the scenario's name and duration, and
/// the robot configuration the processes will get.
#[derive(Debug, Clone)]
pub struct LaunchPlan {
    pub scenario_path: PathBuf,
    pub scenario_name: String,
    pub duration_s: f64,
    /// The robot's start pose in the world: x_m, y_m, heading_deg.
    pub start_pose: [f64; 3],
    /// Real time the simulator waits before scenario time 0, s.
    pub start_delay_s: f64,
    pub run_dir: PathBuf,
    pub robot: RobotConfig,
    pub extra_time_s: f64,
    pub status_period_ms: u64,
    pub restart: RestartPolicy,
    pub extra_args: std::collections::BTreeMap<String, Vec<String>>,
    pub viz: VizLaunch,
    pub bridge: BridgeLaunch,
}

impl LaunchPlan {
    /// Reads the launch file; `scenario` overrides its scenario (a path).
    pub fn load(path: &Path, scenario: Option<&Path>, out_dir: Option<&Path>) -> Result<Self, PlanError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| PlanError::Read { path: path.to_path_buf(), message: e.to_string() })?;
        let file: LaunchFile =
            toml::from_str(&text).map_err(|e| PlanError::Parse { path: path.to_path_buf(), message: e.to_string() })?;
        let mut v = Violations::default();
        v.range("extra_time_s", file.extra_time_s, 0.0, 600.0);
        v.range("start_delay_s", file.start_delay_s, 0.0, 600.0);
        v.range("status_period_ms", file.status_period_ms as f64, 50.0, 60_000.0);
        v.section("restart", |v| {
            v.range("min_backoff_ms", file.restart.min_backoff_ms as f64, 1.0, 600_000.0);
            if file.restart.max_backoff_ms < file.restart.min_backoff_ms {
                v.push("max_backoff_ms", "must be ≥ min_backoff_ms");
            }
            v.positive("healthy_after_s", file.restart.healthy_after_s);
        });
        for name in file.extra_args.keys() {
            if !GROUP_PROCESSES.contains(&name.as_str()) {
                v.push(
                    &format!("extra_args.{name}"),
                    format!("is not a process of the group ({})", GROUP_PROCESSES.join(", ")),
                );
            }
        }
        v.section("viz", |v| {
            if file.viz.enabled && !file.viz.record && !file.viz.server {
                v.push("enabled", "viz with record = false and server = false has nothing to do");
            }
            let port_ok =
                file.viz.bind.rsplit_once(':').is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok());
            if !port_ok {
                v.push("bind", format!("{:?} is not host:port", file.viz.bind));
            }
        });
        if !v.is_empty() {
            let msg = match v.into_result("") {
                Err(tilt3d_config::ConfigError::Invalid { violations, .. }) => violations,
                _ => String::new(),
            };
            return Err(PlanError::Invalid { path: path.to_path_buf(), violations: msg });
        }

        let scenario_path = match scenario {
            Some(s) => s.to_path_buf(),
            None => resolve_relative(Some(path), &file.scenario),
        };
        let head_text = std::fs::read_to_string(&scenario_path)
            .map_err(|e| PlanError::Scenario { path: scenario_path.clone(), message: e.to_string() })?;
        // Only the two keys the launcher needs; the simulator validates the
        // rest strictly when it loads the same file.
        let head: ScenarioHead = toml::from_str::<toml::Value>(&head_text)
            .map_err(|e| e.to_string())
            .and_then(|v| {
                let name = v.get("name").and_then(|x| x.as_str()).ok_or("missing key `name`")?.to_string();
                let duration_s = v
                    .get("duration_s")
                    .and_then(|x| x.as_float().or_else(|| x.as_integer().map(|i| i as f64)))
                    .ok_or("missing key `duration_s`")?;
                // The robot's start pose seeds dead reckoning (x_m, y_m, heading_deg).
                let start = match v.get("robot").and_then(|r| r.get("start")).and_then(|s| s.as_array()) {
                    Some(a) if a.len() == 3 => {
                        let f = |x: &toml::Value| x.as_float().or_else(|| x.as_integer().map(|i| i as f64));
                        [f(&a[0]).unwrap_or(0.0), f(&a[1]).unwrap_or(0.0), f(&a[2]).unwrap_or(0.0)]
                    }
                    _ => [0.0; 3],
                };
                Ok(ScenarioHead { name, duration_s, start })
            })
            .map_err(|message: String| PlanError::Scenario { path: scenario_path.clone(), message })?;
        if !(head.duration_s.is_finite() && head.duration_s > 0.0) {
            return Err(PlanError::Scenario {
                path: scenario_path,
                message: format!("duration_s = {} must be > 0", head.duration_s),
            });
        }

        let robot_path = resolve_relative(Some(path), &file.robot_config);
        let robot = RobotConfig::load(&robot_path)?;
        let out_root = match out_dir {
            Some(o) => o.to_path_buf(),
            None => resolve_relative(Some(path), &file.out_dir),
        };
        // Absolute, normalised paths: they end up in the children's command
        // lines and config, whatever their working directory.
        tilt3d_files::ensure_dir(&out_root)?;
        let out_root = out_root.canonicalize().unwrap_or(out_root);
        let scenario_path = scenario_path.canonicalize().unwrap_or(scenario_path);
        let run_dir = out_root.join(&head.name);
        let mut plan = LaunchPlan {
            scenario_path,
            scenario_name: head.name,
            duration_s: head.duration_s,
            start_pose: head.start,
            start_delay_s: file.start_delay_s,
            run_dir,
            robot,
            extra_time_s: file.extra_time_s,
            status_period_ms: file.status_period_ms,
            restart: file.restart,
            extra_args: file.extra_args,
            viz: file.viz,
            bridge: file.bridge,
        };
        plan.bind_to_run_dir(file.isolate_ipc);
        Ok(plan)
    }

    /// Points every path of the robot configuration into the run directory:
    /// the simulator's device links, the map export, the checkpoint, the pose
    /// state file, and (when isolated) the iceoryx2 root and prefix.
    fn bind_to_run_dir(&mut self, isolate_ipc: bool) {
        let dev = self.run_dir.join("dev");
        self.robot.scanner.device = dev.join("lms291");
        self.robot.turntable.device = dev.join("turntable");
        self.robot.pose.device = dev.join("base");
        self.robot.mapper.export_dir = self.run_dir.join("map");
        self.robot.mapper.checkpoint_path = self.run_dir.join("mapper.ckpt");
        self.robot.pose.state_path = self.run_dir.join("pose.state");
        if isolate_ipc {
            // A short root: iceoryx2's event sockets live under it, and Unix
            // socket paths are limited to 108 bytes.
            self.robot.ipc.root_path = std::env::temp_dir().join(format!("tilt3d-run-{}", std::process::id()));
            self.robot.ipc.prefix = format!("tilt3d_{}_", std::process::id());
        }
    }

    /// The device directory the simulator creates its links in.
    pub fn device_dir(&self) -> PathBuf {
        self.run_dir.join("dev")
    }

    /// Where `tilt3d-viz` records the run.
    pub fn recording_path(&self) -> PathBuf {
        self.run_dir.join("run.mcap")
    }

    /// Where the generated robot configuration is written for the processes.
    pub fn robot_config_path(&self) -> PathBuf {
        self.run_dir.join("robot.toml")
    }

    /// Validates the bound configuration once more (paths changed).
    pub fn check(&self) -> Result<(), PlanError> {
        let mut v = Violations::default();
        self.robot.validate(&mut v);
        v.into_result(&self.robot_config_path().display().to_string())?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn plan_binds_devices_and_outputs_into_the_run_dir() {
        let d = tempfile::tempdir().unwrap();
        write(d.path(), "world.toml", "name = \"w1\"\nduration_s = 3.5\n[robot]\nstart = [1.0, -2, 45.0]\n");
        write(d.path(), "robot.toml", "[scanner]\nbaud = 38400\n");
        let lf = write(
            d.path(),
            "launch.toml",
            "scenario = \"world.toml\"\nrobot_config = \"robot.toml\"\nout_dir = \"out\"\n",
        );
        let plan = LaunchPlan::load(&lf, None, None).unwrap();
        assert_eq!(plan.scenario_name, "w1");
        assert_eq!(plan.duration_s, 3.5);
        assert_eq!(plan.start_pose, [1.0, -2.0, 45.0]);
        assert_eq!(plan.run_dir, d.path().canonicalize().unwrap().join("out").join("w1"));
        assert_eq!(plan.robot.scanner.baud, 38400, "the robot file's settings survive");
        assert_eq!(plan.robot.scanner.device, plan.run_dir.join("dev/lms291"));
        assert_eq!(plan.robot.mapper.export_dir, plan.run_dir.join("map"));
        assert_eq!(plan.robot.pose.state_path, plan.run_dir.join("pose.state"));
        assert!(plan.robot.ipc.root_path.as_os_str().len() < 40, "socket paths must stay short");
        assert_ne!(plan.robot.ipc.root_path, tilt3d_config::IpcConfig::default().root_path);
        plan.check().unwrap();
    }

    #[test]
    fn unknown_launch_key_is_named() {
        let d = tempfile::tempdir().unwrap();
        let lf = write(
            d.path(),
            "launch.toml",
            "scenario = \"w.toml\"\nrobot_config = \"r.toml\"\nout_dir = \"o\"\nrestrat = 1\n",
        );
        let err = LaunchPlan::load(&lf, None, None).unwrap_err().to_string();
        assert!(err.contains("restrat"), "{err}");
    }

    #[test]
    fn scenario_without_duration_is_refused() {
        let d = tempfile::tempdir().unwrap();
        write(d.path(), "world.toml", "name = \"w1\"\n");
        write(d.path(), "robot.toml", "");
        let lf = write(
            d.path(),
            "launch.toml",
            "scenario = \"world.toml\"\nrobot_config = \"robot.toml\"\nout_dir = \"o\"\n",
        );
        let err = LaunchPlan::load(&lf, None, None).unwrap_err().to_string();
        assert!(err.contains("duration_s") && err.contains("world.toml"), "{err}");
    }

    #[test]
    fn extra_args_for_an_unknown_process_are_named() {
        let d = tempfile::tempdir().unwrap();
        let lf = write(
            d.path(),
            "launch.toml",
            "scenario = \"w.toml\"\nrobot_config = \"r.toml\"\nout_dir = \"o\"\n[extra_args]\nmaper = [\"-v\"]\n",
        );
        let err = LaunchPlan::load(&lf, None, None).unwrap_err().to_string();
        assert!(err.contains("extra_args.maper"), "{err}");
    }

    #[test]
    fn viz_records_by_default_and_bad_viz_settings_are_named() {
        let d = tempfile::tempdir().unwrap();
        write(d.path(), "world.toml", "name = \"w1\"\nduration_s = 3.5\n");
        write(d.path(), "robot.toml", "");
        let head = "scenario = \"world.toml\"\nrobot_config = \"robot.toml\"\nout_dir = \"out\"\n";
        let plan = LaunchPlan::load(&write(d.path(), "a.toml", head), None, None).unwrap();
        assert!(plan.viz.enabled && plan.viz.record && plan.viz.server, "{:?}", plan.viz);
        assert_eq!(plan.viz.bind, "127.0.0.1:8765");
        assert_eq!(plan.recording_path(), plan.run_dir.join("run.mcap"));
        let off = LaunchPlan::load(&write(d.path(), "b.toml", &format!("{head}[viz]\nenabled = false\n")), None, None);
        assert!(!off.unwrap().viz.enabled);
        let err = LaunchPlan::load(&write(d.path(), "c.toml", &format!("{head}[viz]\nbind = \"8765\"\n")), None, None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("viz.bind"), "{err}");
        let err = LaunchPlan::load(
            &write(d.path(), "e.toml", &format!("{head}[viz]\nrecord = false\nserver = false\n")),
            None,
            None,
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("viz.enabled"), "{err}");
    }

    #[test]
    fn bad_backoff_is_named() {
        let d = tempfile::tempdir().unwrap();
        let lf = write(
            d.path(),
            "launch.toml",
            "scenario = \"w.toml\"\nrobot_config = \"r.toml\"\nout_dir = \"o\"\n[restart]\nmin_backoff_ms = 500\nmax_backoff_ms = 100\n",
        );
        let err = LaunchPlan::load(&lf, None, None).unwrap_err().to_string();
        assert!(err.contains("restart.max_backoff_ms"), "{err}");
    }
}
