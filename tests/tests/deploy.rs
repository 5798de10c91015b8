//! The deployment files are usable as shipped: the example and simulation
//! configurations load, and systemd accepts the units.

use std::process::Command;

use tilt3d_config::RobotConfig;
use tilt3d_tests::{bin, workspace_root};

#[test]
fn example_and_sim_configs_load() {
    let root = workspace_root();
    for f in ["deploy/robot.example.toml", "deploy/sim/robot-sim.toml"] {
        let c = RobotConfig::load(&root.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert_eq!(c.scanner.cycle_ms, 40, "{f}");
    }
    // The example's [bridge.ros2] documents the defaults: they must agree.
    let c = RobotConfig::load(&root.join("deploy/robot.example.toml")).unwrap();
    assert_eq!(c.bridge.ros2, tilt3d_config::Ros2Config::default());
}

#[test]
fn systemd_accepts_the_units() {
    let analyze =
        which("systemd-analyze").expect("systemd-analyze is missing: .ci/run installs Debian's systemd package");
    let units = workspace_root().join("deploy/systemd");
    let dir = tempfile::tempdir().unwrap();
    // The units name /usr/local/bin; point them at this build's binaries so
    // verify checks real executables.
    let bindir = bin("tilt3d-scanner").parent().unwrap().to_path_buf();
    let mut names = Vec::new();
    for e in std::fs::read_dir(&units).unwrap() {
        let p = e.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().to_string();
        let text = std::fs::read_to_string(&p).unwrap().replace("/usr/local/bin", &bindir.display().to_string());
        std::fs::write(dir.path().join(&name), text).unwrap();
        names.push(dir.path().join(&name));
    }
    assert!(names.len() >= 5, "four services and the target");
    let out = Command::new(analyze).arg("verify").arg("--man=no").args(&names).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    // verify also complains about the host's own units in a container; only
    // lines about our files count.
    let ours: Vec<&str> = stderr.lines().filter(|l| l.contains("tilt3d")).collect();
    assert!(out.status.success() || ours.is_empty(), "systemd-analyze verify:\n{stderr}");
    assert!(ours.is_empty(), "systemd-analyze verify:\n{}", ours.join("\n"));
}

fn which(name: &str) -> Option<std::path::PathBuf> {
    std::env::var_os("PATH")?.to_str()?.split(':').map(|d| std::path::Path::new(d).join(name)).find(|p| p.exists())
}
