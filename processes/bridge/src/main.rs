//! `tilt3d-bridge` — the group's map, verdicts, poses and health over Zenoh.

use std::path::PathBuf;

use anyhow::Result;
use clap::Parser;

/// Subscribes to the process group's iceoryx2 services and publishes them on
/// Zenoh under `tilt3d/<robot_id>/…` (map/tile, map/flatness, pose,
/// heartbeat; turntable/state and scan when their rates are set), each
/// sample the wire type's bytes with an encoding that names type and wire
/// version. Rates, endpoints and access control come from the [bridge]
/// section of the robot configuration; turntable commands from Zenoh are
/// served only with bridge.commands = true. With bridge.ros2.enabled (or
/// --ros2) the same session also carries a ROS 2 node for rmw_zenoh peers:
/// ~/costmap, ~/elevation, ~/front_strip, ~/scan and /tf. SIGINT/SIGTERM
/// stop it.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Cli {
    /// Robot configuration ([ipc] names the group, [bridge] the link).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override bridge.robot_id.
    #[arg(long)]
    robot_id: Option<String>,
    /// Override bridge.zenoh.connect (repeatable), e.g. tcp/10.0.0.5:7447.
    #[arg(long)]
    connect: Vec<String>,
    /// Override bridge.zenoh.listen (repeatable), e.g. tcp/0.0.0.0:7447.
    #[arg(long)]
    listen: Vec<String>,
    /// Serve turntable commands from Zenoh (as bridge.commands = true).
    #[arg(long)]
    commands: bool,
    /// Publish the map as a ROS 2 node on rmw_zenoh (as bridge.ros2.enabled = true).
    #[arg(long)]
    ros2: bool,
    /// Print the effective [bridge] section and exit.
    #[arg(long)]
    print_config: bool,
}

fn main() -> std::process::ExitCode {
    tilt3d_common::cli::exit_code(run())
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    let mut cfg = tilt3d_config::RobotConfig::load_or_default(cli.config.as_deref())?;
    if let Some(id) = cli.robot_id {
        cfg.bridge.robot_id = id;
    }
    if !cli.connect.is_empty() {
        cfg.bridge.zenoh.connect = cli.connect;
    }
    if !cli.listen.is_empty() {
        cfg.bridge.zenoh.listen = cli.listen;
    }
    cfg.bridge.commands |= cli.commands;
    cfg.bridge.ros2.enabled |= cli.ros2;
    // The overrides go through the same checks as the file.
    let cfg = cfg.validated("the command line (--robot-id/--connect/--listen)")?;
    if cli.print_config {
        print!("{}", toml_section(&cfg));
        return Ok(());
    }
    // Zenoh's own info lines (every link up and down) would drown ours.
    tilt3d_common::logging::init("bridge", &format!("{},zenoh=warn", cfg.log.filter));
    let report = tilt3d_bridge::run(&cfg, cli.config.as_deref())?;
    for (name, c) in &report.streams {
        tracing::info!(
            stream = name,
            forwarded = c.forwarded,
            dropped_rate = c.dropped_rate,
            dropped_link = c.dropped_link,
            refused = c.refused,
            bytes = c.bytes,
            "bridge stopping"
        );
    }
    tracing::info!(lost_ipc = report.lost_ipc, "bridge stopped");
    Ok(())
}

fn toml_section(cfg: &tilt3d_config::RobotConfig) -> String {
    let full = cfg.to_toml();
    let start = full.find("[bridge]").unwrap_or(0);
    full[start..].to_string()
}
