//! `tilt3d-mapper` — the mapper/analyzer process: wakes on each scan,
//! maps it with the turntable and pose history already queued, and
//! publishes the local map tile and the front-strip verdict every cycle.

mod node;
mod resume;

use std::path::PathBuf;

use anyhow::Result;
use clap::Parser;

/// Mapper/analyzer of the tilt3d group. Subscribes to `tilt3d/scan`,
/// `tilt3d/turntable/state` and `tilt3d/pose`; publishes `tilt3d/map/tile`
/// (GridTile) and `tilt3d/map/flatness` (FlatnessVerdict) once per scan.
/// Writes a checkpoint every `mapper.checkpoint_period_s` and at exit, and
/// resumes from it when restarted. Writes the map export
/// (`mapper.export_dir`) at exit and on SIGUSR1. SIGINT/SIGTERM stop it.
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Cli {
    /// Robot configuration file (TOML); built-in defaults without it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Keep the per-beam decisions of up to this many scans and write them
    /// next to the map export at exit (interfaces.md "Beam decisions"); 0 = off.
    #[arg(long, default_value_t = 0)]
    beam_log_scans: usize,
    /// Start with an empty map even if a checkpoint exists.
    #[arg(long)]
    fresh: bool,
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let cfg = tilt3d_common::config::RobotConfig::load_or_default(cli.config.as_deref())?;
    tilt3d_common::logging::init("mapper", &cfg.log.filter);
    tilt3d_common::realtime::apply("mapper", &cfg.realtime);
    tilt3d_common::signals::install_usr1();
    node::run(&cfg, node::Options { beam_log_scans: cli.beam_log_scans, fresh: cli.fresh })
}
