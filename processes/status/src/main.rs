//! `tilt3d-status` — which tilt3d processes run, and their health counters.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Result;
use clap::Parser;
use tilt3d_common::ipc::Ipc;
use tilt3d_status::{StatusCollector, to_json, to_table};

/// Lists the running tilt3d processes of a group (from iceoryx2's node list)
/// with each one's latest heartbeat counters, refreshing in place. The group
/// is the `[ipc]` root path and prefix of the robot configuration.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Cli {
    /// Robot configuration (its [ipc] section names the group).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Print once and exit.
    #[arg(long)]
    once: bool,
    /// With --once: JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Refresh period, ms (10 … 60 000).
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(10..=60_000))]
    period_ms: u64,
}

fn main() -> std::process::ExitCode {
    tilt3d_common::cli::exit_code(run())
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    tilt3d_common::logging::init("status", "warn");
    let cfg = tilt3d_common::load_config(cli.config.as_deref())?;
    let ipc = Ipc::new("status", &cfg.ipc)?;
    let mut collector = StatusCollector::new(&ipc)?;
    if cli.once {
        // One heartbeat period lets every process report at least once.
        std::thread::sleep(Duration::from_millis(cfg.ipc.heartbeat_ms + 100));
        let procs = collector.snapshot(&ipc);
        if cli.json {
            println!("{}", serde_json::to_string_pretty(&to_json(&procs))?);
        } else {
            print!("{}", to_table(&procs));
        }
        return Ok(());
    }
    while ipc.node().wait(Duration::from_millis(cli.period_ms)).is_ok() {
        let procs = collector.snapshot(&ipc);
        // Clear the screen and redraw in place.
        print!("\x1b[H\x1b[2J{}", to_table(&procs));
    }
    Ok(())
}
