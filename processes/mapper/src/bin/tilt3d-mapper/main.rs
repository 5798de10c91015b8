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
    /// next to the map export at exit (docs/interfaces.md "Beam decisions"); 0 = off.
    #[arg(long, default_value_t = 0)]
    beam_log_scans: usize,
    /// Start with an empty map even if a checkpoint exists.
    #[arg(long)]
    fresh: bool,
    /// Fault injection for tests of the overload policy: sleep this long
    /// inside each scan's processing, as a machine beyond its load would.
    #[arg(long, default_value_t = 0.0, value_name = "MS",
          value_parser = |s: &str| tilt3d_config::limits::parse_in(s, 0.0, 1000.0))]
    inject_delay_ms: f64,
}

fn main() -> std::process::ExitCode {
    tilt3d_common::cli::exit_code(run())
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    let mut cfg = tilt3d_common::config::RobotConfig::load_or_default(cli.config.as_deref())?;
    // Relative paths in the file are relative to the file, not to the working directory.
    let base = cli.config.as_deref();
    cfg.mapper.checkpoint_path = tilt3d_common::config::resolve_relative(base, &cfg.mapper.checkpoint_path);
    cfg.mapper.export_dir = tilt3d_common::config::resolve_relative(base, &cfg.mapper.export_dir);
    tilt3d_common::logging::init("mapper", &cfg.log.filter);
    tilt3d_common::realtime::apply("mapper", &cfg.realtime);
    tilt3d_common::signals::install_usr1();
    anyhow::ensure!(
        cli.inject_delay_ms.is_finite() && (0.0..=1000.0).contains(&cli.inject_delay_ms),
        "--inject-delay-ms {} must be within [0, 1000]",
        cli.inject_delay_ms
    );
    node::run(
        &cfg,
        node::Options {
            beam_log_scans: cli.beam_log_scans,
            fresh: cli.fresh,
            inject_delay: std::time::Duration::from_secs_f64(cli.inject_delay_ms / 1000.0),
        },
    )
}
