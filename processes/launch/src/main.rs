//! `tilt3d-launch` — run the tilt3d process group on a simulated world.

use std::path::PathBuf;

use anyhow::Result;
use clap::Parser;
use tilt3d_launch::plan::LaunchPlan;

/// Starts the simulator (virtual LMS291, turntable and base on
/// pseudo-terminals) and the four robot processes (scanner, turntable, pose,
/// mapper) over iceoryx2, restarts any process that dies, prints a live
/// status line, serves the live Foxglove view (tilt3d-viz, default
/// ws://127.0.0.1:8765) and records the run, and at the end of the scenario
/// or on Ctrl-C stops the group and writes the map export, map.png, run.mcap
/// and summary.json into <out_dir>/<scenario>/. The launch file's [viz]
/// section turns the view and the recording off.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Cli {
    /// Launch file (TOML: scenario, robot_config, out_dir, restart policy).
    /// Default: deploy/sim/launch.toml of the source tree (the bundled
    /// obstacle-course scenario).
    plan: Option<PathBuf>,
    /// Run this scenario file instead of the launch file's.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Write under this directory instead of the launch file's out_dir.
    #[arg(long)]
    out_dir: Option<PathBuf>,
}

/// deploy/sim/launch.toml of the source tree this binary was built from.
fn default_plan() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../deploy/sim/launch.toml")
}

fn main() -> std::process::ExitCode {
    tilt3d_common::cli::exit_code(run())
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    tilt3d_common::logging::init("launch", "info,iceoryx2_bb_loggers=warn");
    let plan =
        LaunchPlan::load(&cli.plan.unwrap_or_else(default_plan), cli.scenario.as_deref(), cli.out_dir.as_deref())?;
    tracing::info!(scenario = %plan.scenario_name, duration_s = plan.duration_s, run_dir = %plan.run_dir.display(), "launching");
    let summary = tilt3d_launch::run::run(&plan)?;
    println!("{}", serde_json::to_string_pretty(&summary)?);
    eprintln!("\nrun directory: {}", summary.run_dir);
    if let Some(png) = &summary.map_png {
        eprintln!("map picture:   {png}");
    }
    if let Some(mcap) = &summary.recording {
        eprintln!("recording:     {mcap} (open in Foxglove)");
    }
    Ok(())
}
