//! The files a latency run hands to `tilt3d-launch`: a scenario long enough
//! for the measurement, the robot configuration (the group's iceoryx2 root
//! and prefix, and for `rt` the project's real-time settings) and the
//! launch file that ties them together.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use tilt3d_config::{RealtimeConfig, RobotConfig};

/// How the simulated robot moves during the measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Motion {
    /// Back and forth over 4 m at 0.25 m/s (experiment 4 speed, docs/system.md §11).
    Drive,
    /// Standing still.
    Still,
}

/// Length of one leg of the back-and-forth drive, m.
const LEG_M: f64 = 4.0;
/// Cruise speed, m/s.
const SPEED_MPS: f64 = 0.25;

/// A scenario (docs/interfaces.md format) of `duration_s` seconds: the obstacle
/// course's kind of world (boxes of 3–20 cm, a cylinder, a pedestrian)
/// packed into 4 m, the scanner held at −45° pitch.
pub fn scenario_toml(name: &str, duration_s: f64, motion: Motion) -> String {
    let motion_lines = match motion {
        Motion::Drive => {
            let legs = (duration_s * SPEED_MPS / LEG_M).ceil() as usize + 1;
            let points: Vec<String> = (0..legs)
                .map(|i| if i % 2 == 0 { format!("[{LEG_M:.1}, 0.0]") } else { "[0.0, 0.0]".into() })
                .collect();
            format!("speed_mps = {SPEED_MPS}\npath = [{}]\n", points.join(", "))
        }
        Motion::Still => "speed_mps = 0.0\n".to_string(),
    };
    format!(
        "# Written by tilt3d-bench latency: a world that lasts the whole measurement.\n\
         name = \"{name}\"\n\
         duration_s = {duration_s:.1}\n\
         seed = 4\n\n\
         [mount]\nd0_m = 0.60\nd1_m = 0.025\nd2_m = 0.075\n\n\
         [robot]\nstart = [0.0, 0.0, 0.0]\n{motion_lines}\n\
         [robot.noise]\nodometry_scale = 0.005\ngyro_drift_dps = 0.01\ntilt_sigma_deg = 0.05\n\n\
         [[turntable]]\nkind = \"hold\"\npan_deg = 0.0\npitch_deg = -45.0\nduration_s = {duration_s:.1}\n\n\
         [[box]]\ncenter = [1.0, 0.5]\nsize = [0.30, 0.30, 0.03]\n\n\
         [[box]]\ncenter = [1.8, -0.6]\nsize = [0.30, 0.30, 0.05]\n\n\
         [[box]]\ncenter = [2.6, 0.7]\nsize = [0.20, 0.40, 0.08]\nyaw_deg = 30.0\n\n\
         [[box]]\ncenter = [3.4, -0.8]\nsize = [0.40, 0.40, 0.20]\n\n\
         [[cylinder]]\ncenter = [2.2, 0.6]\nradius_m = 0.055\nheight_m = 0.40\n\n\
         [[pedestrian]]\npath = [[3.0, -2.0], [3.0, 2.0]]\nspeed_mps = 0.8\nradius_m = 0.25\nheight_m = 1.70\n"
    )
}

/// The launch file (plan.rs format). `isolate_ipc = false`: the robot
/// configuration already carries the run's own root path and prefix, so the
/// bench knows the group's services before it starts.
/// `bridge`: start `tilt3d-bridge` with the group as robot id `.0`,
/// connecting to the Zenoh endpoint `.1`.
/// `bridge`: robot id, the peer's endpoint, and whether the ROS 2 node runs.
pub fn launch_toml(scenario: &Path, robot_config: &Path, out_dir: &Path, bridge: Option<(&str, &str, bool)>) -> String {
    let mut t = toml::Table::new();
    let p = |x: &Path| toml::Value::String(x.display().to_string());
    t.insert("scenario".into(), p(scenario));
    t.insert("robot_config".into(), p(robot_config));
    t.insert("out_dir".into(), p(out_dir));
    t.insert("extra_time_s".into(), toml::Value::Float(1.0));
    t.insert("isolate_ipc".into(), toml::Value::Boolean(false));
    t.insert("status_period_ms".into(), toml::Value::Integer(1000));
    // The measured group is the robot's: no live view or recording beside it.
    let mut viz = toml::Table::new();
    viz.insert("enabled".into(), toml::Value::Boolean(false));
    t.insert("viz".into(), toml::Value::Table(viz));
    if let Some((robot, endpoint, ros2)) = bridge {
        let mut b = toml::Table::new();
        b.insert("enabled".into(), toml::Value::Boolean(true));
        t.insert("bridge".into(), toml::Value::Table(b));
        let mut args: Vec<toml::Value> =
            ["--robot-id", robot, "--connect", endpoint].map(|a| toml::Value::String(a.into())).into();
        if ros2 {
            args.push(toml::Value::String("--ros2".into()));
        }
        let mut extra = toml::Table::new();
        extra.insert("bridge".into(), toml::Value::Array(args));
        t.insert("extra_args".into(), toml::Value::Table(extra));
    }
    format!("# Written by tilt3d-bench latency.\n{}", toml::to_string(&t).unwrap_or_default())
}

/// What a systemd unit of deploy/systemd says about scheduling.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct UnitScheduling {
    pub cpus: Vec<usize>,
    /// Present only with `CPUSchedulingPolicy=fifo`.
    pub fifo_priority: Option<i32>,
}

/// Reads `CPUAffinity=`, `CPUSchedulingPolicy=` and `CPUSchedulingPriority=`
/// of a unit file (a space- or comma-separated list and `a-b` ranges for
/// the CPUs, as systemd takes them).
pub fn parse_unit_scheduling(text: &str) -> Result<UnitScheduling, String> {
    let mut out = UnitScheduling::default();
    let mut fifo = false;
    let mut prio = None;
    for line in text.lines().map(str::trim).filter(|l| !l.starts_with('#') && !l.starts_with(';')) {
        let Some((k, v)) = line.split_once('=') else { continue };
        let v = v.trim();
        match k.trim() {
            "CPUAffinity" => {
                out.cpus.clear();
                for item in v.split([' ', ',']).filter(|s| !s.is_empty()) {
                    let bad = || format!("CPUAffinity={v}: {item:?} is not a CPU or a range");
                    match item.split_once('-') {
                        Some((a, b)) => {
                            let (a, b): (usize, usize) = (a.parse().map_err(|_| bad())?, b.parse().map_err(|_| bad())?);
                            if a > b {
                                return Err(bad());
                            }
                            out.cpus.extend(a..=b);
                        }
                        None => out.cpus.push(item.parse().map_err(|_| bad())?),
                    }
                }
            }
            "CPUSchedulingPolicy" => fifo = v.eq_ignore_ascii_case("fifo"),
            "CPUSchedulingPriority" => {
                prio = Some(v.parse::<i32>().map_err(|_| format!("CPUSchedulingPriority={v} is not a number"))?)
            }
            _ => {}
        }
    }
    out.fifo_priority = if fifo { prio } else { None };
    Ok(out)
}

/// deploy/systemd of the source tree this binary was built from.
pub fn default_systemd_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../deploy/systemd")
}

/// deploy/sim/robot-sim.toml of the source tree this binary was built from.
pub fn default_robot_template() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../deploy/sim/robot-sim.toml")
}

/// The project's real-time settings, as its systemd units deploy them
/// (deploy/systemd/tilt3d-<role>.service: CPU and SCHED_FIFO priority per
/// role), as a `[realtime]` section. CPUs this machine lacks fold onto the
/// last one it has.
pub fn project_realtime(systemd_dir: &Path, roles: &[&str], nproc: usize) -> Result<RealtimeConfig> {
    let mut rt = RealtimeConfig { enabled: true, lock_memory: true, ..RealtimeConfig::default() };
    for role in roles {
        let path = systemd_dir.join(format!("tilt3d-{role}.service"));
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading the real-time settings of {role} from {}", path.display()))?;
        let unit = parse_unit_scheduling(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let cpus: Vec<usize> = unit.cpus.iter().map(|&c| c.min(nproc.saturating_sub(1))).collect();
        if !cpus.is_empty() {
            rt.cpus.insert(role.to_string(), cpus);
        }
        match unit.fifo_priority {
            Some(p) => {
                rt.fifo_priority.insert(role.to_string(), p);
            }
            None => bail!("{} sets no SCHED_FIFO priority for {role}", path.display()),
        }
    }
    Ok(rt)
}

/// The robot configuration of a run: the template with the run's iceoryx2
/// group and, for `rt`, the real-time section (the other modes run the
/// robot at SCHED_OTHER, whatever the default).
pub fn bench_robot_config(
    mut template: RobotConfig,
    ipc_root: PathBuf,
    prefix: String,
    realtime: Option<RealtimeConfig>,
) -> RobotConfig {
    template.ipc.root_path = ipc_root;
    template.ipc.prefix = prefix;
    template.realtime = realtime.unwrap_or_else(RealtimeConfig::disabled);
    template
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scenario_lasts_the_duration_and_drives_back_and_forth() {
        let text = scenario_toml("bench-latency-idle", 66.0, Motion::Drive);
        let v: toml::Value = toml::from_str(&text).unwrap();
        assert_eq!(v["name"].as_str(), Some("bench-latency-idle"));
        assert_eq!(v["duration_s"].as_float(), Some(66.0));
        assert_eq!(v["turntable"][0]["duration_s"].as_float(), Some(66.0));
        let path = v["robot"]["path"].as_array().unwrap();
        // the path is at least as long as the drive: 66 s × 0.25 m/s = 16.5 m = 4.1 legs
        assert!(path.len() as f64 * LEG_M >= 66.0 * SPEED_MPS, "{}", path.len());
        assert_eq!(path[0].as_array().unwrap()[0].as_float(), Some(4.0));
        assert_eq!(path[1].as_array().unwrap()[0].as_float(), Some(0.0));
        assert!(v.get("box").unwrap().as_array().unwrap().len() >= 4);

        let still: toml::Value = toml::from_str(&scenario_toml("s", 10.0, Motion::Still)).unwrap();
        assert_eq!(still["robot"]["speed_mps"].as_float(), Some(0.0));
        assert!(still["robot"].get("path").is_none());
    }

    #[test]
    fn launch_file_is_accepted_by_the_launcher() {
        let d = tempfile::tempdir().unwrap();
        let scenario = d.path().join("scenario.toml");
        std::fs::write(&scenario, scenario_toml("bench-x", 12.0, Motion::Drive)).unwrap();
        let template = RobotConfig::load(&default_robot_template()).unwrap();
        let root = d.path().join("out/bench-x/iox2");
        let robot = bench_robot_config(template, root.clone(), "t3dbench_1_".into(), None);
        let robot_path = d.path().join("robot.toml");
        std::fs::write(&robot_path, robot.to_toml()).unwrap();
        let launch = d.path().join("launch.toml");
        std::fs::write(
            &launch,
            launch_toml(&scenario, &robot_path, &d.path().join("out"), Some(("bench", "tcp/127.0.0.1:7447", true))),
        )
        .unwrap();

        let plan = tilt3d_launch::plan::LaunchPlan::load(&launch, None, None).unwrap();
        assert_eq!(plan.scenario_name, "bench-x");
        assert_eq!(plan.duration_s, 12.0);
        assert_eq!(plan.run_dir, d.path().join("out/bench-x"));
        // not isolated: the launcher keeps the group the bench chose
        assert_eq!(plan.robot.ipc.root_path, root);
        assert_eq!(plan.robot.ipc.prefix, "t3dbench_1_");
        plan.check().unwrap();
    }

    #[test]
    fn unit_scheduling_lines() {
        let u = parse_unit_scheduling(
            "[Service]\n# CPUAffinity=7\nCPUAffinity=1\nCPUSchedulingPolicy=fifo\nCPUSchedulingPriority=60\n",
        )
        .unwrap();
        assert_eq!(u, UnitScheduling { cpus: vec![1], fifo_priority: Some(60) });
        let u = parse_unit_scheduling("CPUAffinity=0-2 4,5\nCPUSchedulingPriority=10\n").unwrap();
        assert_eq!(u.cpus, [0, 1, 2, 4, 5]);
        assert_eq!(u.fifo_priority, None, "a priority without the fifo policy is not SCHED_FIFO");
        let e = parse_unit_scheduling("CPUAffinity=1-x\n").unwrap_err();
        assert!(e.contains("CPUAffinity=1-x"), "{e}");
        let e = parse_unit_scheduling("CPUSchedulingPriority=high\n").unwrap_err();
        assert!(e.contains("high"), "{e}");
    }

    #[test]
    fn project_realtime_follows_the_deployed_units() {
        let roles = tilt3d_launch::run::ROBOT_PROCESSES;
        let rt = project_realtime(&default_systemd_dir(), &roles, 2).unwrap();
        assert!(rt.enabled);
        // every role has a FIFO priority and a CPU of this 2-CPU machine
        for role in roles {
            let p = rt.fifo_priority[role];
            assert!((1..=99).contains(&p), "{role}: {p}");
            assert!(rt.cpus[role].iter().all(|&c| c < 2), "{role}");
        }
        // on one CPU everything folds onto cpu0
        let one = project_realtime(&default_systemd_dir(), &roles, 1).unwrap();
        assert!(one.cpus.values().all(|c| c == &[0]));
        // the config validates as the processes will load it
        RobotConfig { realtime: rt, ..RobotConfig::default() }.validated("bench").unwrap();
        assert!(project_realtime(Path::new("/nonexistent"), &roles, 2).is_err());
    }
}
