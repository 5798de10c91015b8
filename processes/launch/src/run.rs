//! One launched run: simulator + process group, status, orderly stop,
//! picture and summary.

use std::ffi::OsString;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use tilt3d_common::ipc::Ipc;

use crate::plan::LaunchPlan;
use crate::status::GroupStatus;
use crate::supervisor::{ProcessSpec, Supervisor, SupervisorEvent};

/// The robot processes, in start order (producers first, so the mapper
/// finds their history when it attaches).
pub const ROBOT_PROCESSES: [&str; 4] = ["turntable", "pose", "scanner", "mapper"];

/// Stop order: the data producers first, so the mapper has everything when
/// it flushes its last scan and writes the export; then the recorder and the
/// bridge, which have the mapper's last tile by then; the simulator last.
const STOP_ORDER: [&str; crate::plan::GROUP_PROCESSES.len()] =
    ["scanner", "turntable", "pose", "mapper", "viz", "bridge", "sim"];

/// Where the workspace binaries are: beside this executable.
pub fn sibling_binary(name: &str) -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
        .unwrap_or_else(|| PathBuf::from("."))
        .join(name)
}

/// What a run produced.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RunSummary {
    pub scenario: String,
    pub scenario_file: String,
    pub run_dir: String,
    pub wall_time_s: f64,
    pub interrupted: bool,
    pub restarts: std::collections::BTreeMap<String, u32>,
    pub scanner: std::collections::BTreeMap<String, u64>,
    pub mapper: std::collections::BTreeMap<String, u64>,
    pub verdicts_received: u64,
    pub map_export: String,
    pub map_png: Option<String>,
    /// The run's MCAP recording (`tilt3d-viz`), when one was made.
    pub recording: Option<String>,
    /// The mapper's own end-of-run statistics (latency percentiles, counts).
    pub mapper_stats: Option<serde_json::Value>,
    /// The bridge's last heartbeat counters (forwarded, dropped, bytes), when it ran.
    pub bridge: Option<std::collections::BTreeMap<String, u64>>,
}

fn wait_for_links(links: &[PathBuf], timeout: Duration, sup: &mut Supervisor) -> Result<()> {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if links.iter().all(|l| l.exists()) {
            return Ok(());
        }
        for e in sup.poll() {
            if let SupervisorEvent::Exited { name, status, .. } = e {
                bail!("{name} exited ({status}) before its devices appeared; see its log above");
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let missing: Vec<String> = links.iter().filter(|l| !l.exists()).map(|l| l.display().to_string()).collect();
    bail!("the simulator's devices did not appear within {} s: {}", timeout.as_secs(), missing.join(", "))
}

fn report(e: &SupervisorEvent) {
    match e {
        SupervisorEvent::Started { name, pid } => tracing::info!(process = %name, pid, "started"),
        SupervisorEvent::Exited { name, status, restart_in_ms: Some(ms) } => {
            tracing::warn!(process = %name, %status, restart_in_ms = ms, "process died; restarting")
        }
        SupervisorEvent::Exited { name, status, restart_in_ms: None } => {
            tracing::info!(process = %name, %status, "stopped")
        }
        SupervisorEvent::StartFailed { name, error } => tracing::error!(process = %name, %error, "cannot start"),
    }
}

/// Runs the plan to the end of its scenario (or Ctrl-C).
pub fn run(plan: &LaunchPlan) -> Result<RunSummary> {
    plan.check()?;
    let started = Instant::now();
    // A rerun starts from a clean map, devices and iceoryx2 root.
    for sub in ["map", "dev", "logs"] {
        let _ = std::fs::remove_dir_all(plan.run_dir.join(sub));
    }
    let _ = std::fs::remove_file(&plan.robot.mapper.checkpoint_path);
    // A new run's pose starts at the scenario's start, not where the last
    // run's dead reckoning ended (restarts within this run resume from it).
    let _ = std::fs::remove_file(&plan.robot.pose.state_path);
    // No stale recording from an earlier run survives this one.
    let _ = std::fs::remove_file(plan.recording_path());
    tilt3d_files::ensure_dir(&plan.device_dir())?;
    tilt3d_files::ensure_dir(&plan.run_dir.join("logs"))?;
    tilt3d_files::ensure_dir(&plan.robot.ipc.root_path)?;
    let cfg_path = plan.robot_config_path();
    tilt3d_files::write_atomic(&cfg_path, plan.robot.to_toml().as_bytes())?;

    let ipc = Ipc::new("launcher", &plan.robot.ipc)?;
    let mut status = GroupStatus::new(&ipc)?;
    let mut sup = Supervisor::new(plan.restart, &plan.run_dir.join("logs"));

    let dev = plan.device_dir();
    let links = [dev.join("lms291"), dev.join("turntable"), dev.join("base")];
    let extra = |name: &str| -> Vec<OsString> {
        plan.extra_args.get(name).map(|a| a.iter().map(OsString::from).collect()).unwrap_or_default()
    };
    let mut sim_args: Vec<OsString> = vec![
        "online".into(),
        plan.scenario_path.clone().into(),
        "--lms-link".into(),
        links[0].clone().into(),
        "--turntable-link".into(),
        links[1].clone().into(),
        "--base-link".into(),
        links[2].clone().into(),
        "--start-delay-s".into(),
        plan.start_delay_s.to_string().into(),
        // The launcher ends the run (after its extra time), not the simulator.
        "--forever".into(),
        // The simulator stands in for hardware that is never starved of
        // CPU: it takes the `sim` real-time priority, and its devices'
        // counters go on the group's heartbeat.
        "--config".into(),
        cfg_path.clone().into(),
    ];
    sim_args.extend(extra("sim"));
    report(&sup.add(ProcessSpec {
        name: "sim".into(),
        program: sibling_binary("tilt3d-sim"),
        args: sim_args,
        restart: false,
    }));
    wait_for_links(&links, Duration::from_secs(10), &mut sup)?;

    // The observer first: it subscribes before the producers start, so the
    // recording begins with the run. Never restarted: a restart would
    // truncate the recording it made so far.
    if plan.viz.enabled {
        let mut args: Vec<OsString> = vec!["--config".into(), cfg_path.clone().into()];
        if plan.viz.record {
            args.push("--record".into());
            args.push(plan.recording_path().into());
        }
        if plan.viz.server {
            args.extend(["--bind".into(), plan.viz.bind.clone().into(), "--server-optional".into()]);
        } else {
            args.push("--no-server".into());
        }
        args.extend(extra("viz"));
        report(&sup.add(ProcessSpec {
            name: "viz".into(),
            program: sibling_binary("tilt3d-viz"),
            args,
            restart: false,
        }));
    }

    for name in ROBOT_PROCESSES {
        let mut args: Vec<OsString> = vec!["--config".into(), cfg_path.clone().into()];
        match name {
            // The scenario's [[turntable]] program drives the table.
            "turntable" => {
                args.push("--program".into());
                args.push(plan.scenario_path.clone().into());
            }
            // Dead reckoning starts at the robot's start pose.
            "pose" => {
                let [x, y, h] = plan.start_pose;
                args.push("--start".into());
                args.push(format!("{x},{y},{h}").into());
            }
            "mapper" => {
                // The beam decisions of the whole run (docs/interfaces.md), next to the export.
                let scans = ((plan.duration_s + plan.start_delay_s + plan.extra_time_s + 5.0) * 30.0) as usize;
                args.push("--beam-log-scans".into());
                args.push(scans.to_string().into());
            }
            _ => {}
        }
        args.extend(extra(name));
        report(&sup.add(ProcessSpec {
            name: name.into(),
            program: sibling_binary(&format!("tilt3d-{name}")),
            args,
            restart: true,
        }));
    }

    // An observer like viz, but restarted: it keeps no state of its own.
    if plan.bridge.enabled {
        let mut args: Vec<OsString> = vec!["--config".into(), cfg_path.clone().into()];
        args.extend(extra("bridge"));
        report(&sup.add(ProcessSpec {
            name: "bridge".into(),
            program: sibling_binary("tilt3d-bridge"),
            args,
            restart: true,
        }));
    }

    let run_for = Duration::from_secs_f64(plan.start_delay_s + plan.duration_s + plan.extra_time_s);
    let period = Duration::from_millis(plan.status_period_ms);
    let tty = std::io::IsTerminal::is_terminal(&std::io::stderr());
    let mut interrupted = false;
    let mut total_restarts = 0u32;
    while started.elapsed() < run_for {
        // Sleeps one status period; returns early on SIGINT/SIGTERM.
        if ipc.node().wait(period).is_err() {
            interrupted = true;
            tracing::info!("interrupted: stopping the group");
            break;
        }
        for e in sup.poll() {
            report(&e);
            if let SupervisorEvent::Exited { name, restart_in_ms: None, .. } = &e
                && name == "sim"
            {
                tracing::error!("the simulator stopped: ending the run");
                interrupted = true;
            }
            if matches!(e, SupervisorEvent::Started { .. }) {
                total_restarts += 1;
            }
        }
        if interrupted {
            break;
        }
        status.update();
        let line = status.line(started.elapsed().as_secs_f64(), total_restarts);
        let mut err = std::io::stderr().lock();
        if tty {
            let _ = write!(err, "\r\x1b[2K{line}");
        } else {
            let _ = writeln!(err, "{line}");
        }
    }
    status.update();
    eprintln!();
    for e in sup.shutdown(&STOP_ORDER, Duration::from_secs(10)) {
        report(&e);
    }

    let export = plan.robot.mapper.export_dir.clone();
    let png = plan.run_dir.join("map.png");
    let rendered = render(&export, &png, &plan.scenario_name);
    let mapper_stats = std::fs::read_to_string(export.join("mapper_stats.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok());
    let counters = |role: &str| -> std::collections::BTreeMap<String, u64> {
        let mut m = std::collections::BTreeMap::new();
        for name in [
            "scans",
            "crc_errors",
            "timeouts",
            "reconnects",
            "cells",
            "obstacle_cells",
            "latency_p50_us",
            "latency_p99_us",
            "dropped_state",
            "overruns",
        ] {
            if let Some(v) = status.counter(role, name) {
                m.insert(name.to_string(), v);
            }
        }
        m
    };
    let summary = RunSummary {
        scenario: plan.scenario_name.clone(),
        scenario_file: plan.scenario_path.display().to_string(),
        run_dir: plan.run_dir.display().to_string(),
        wall_time_s: started.elapsed().as_secs_f64(),
        interrupted,
        restarts: sup.restarts().into_iter().collect(),
        scanner: counters("scanner"),
        mapper: counters("mapper"),
        verdicts_received: status.verdicts_seen(),
        map_export: export.display().to_string(),
        map_png: rendered.then(|| png.display().to_string()),
        recording: plan.recording_path().exists().then(|| plan.recording_path().display().to_string()),
        mapper_stats,
        bridge: plan.bridge.enabled.then(|| status.counters_of("bridge")),
    };
    let summary_path = plan.run_dir.join("summary.json");
    drop(status);
    drop(ipc);
    if plan.robot.ipc.root_path.starts_with(std::env::temp_dir()) {
        let _ = std::fs::remove_dir_all(&plan.robot.ipc.root_path);
    }
    tilt3d_files::write_atomic(&summary_path, serde_json::to_string_pretty(&summary)?.as_bytes())?;
    Ok(summary)
}

fn render(export: &Path, png: &Path, title: &str) -> bool {
    if !export.join("meta.json").exists() {
        tracing::error!(export = %export.display(), "the mapper wrote no map export; no picture");
        return false;
    }
    let status = std::process::Command::new(sibling_binary("tilt3d-render"))
        .arg(export)
        .arg("--out")
        .arg(png)
        .arg("--title")
        .arg(title)
        .status();
    match status {
        Ok(s) if s.success() => true,
        Ok(s) => {
            tracing::error!(%s, "tilt3d-render failed");
            false
        }
        Err(e) => {
            tracing::error!(error = %e, "cannot run tilt3d-render");
            false
        }
    }
}
