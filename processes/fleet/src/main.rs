//! `tilt3d-fleet` — several robots' maps merged into one site map, over Zenoh.

use std::path::PathBuf;

use anyhow::Result;
use clap::Parser;

/// Subscribes to tilt3d/*/map/tile (each robot's tilt3d-bridge), merges the
/// tiles of the robots listed in the configuration into one map of the site
/// (each robot's map frame placed by its `site` transform), and writes the
/// map export (elevation.npy, obstacle.npy, meta.json), map.png and
/// robots.json into out_dir, every export_period_s and at exit. Answers
/// tilt3d/fleet/map?region=x0,y0,x1,y1 with the region's tiles and publishes
/// the robots' status on tilt3d/fleet/robots, and shows the fleet in Foxglove
/// (view_bind, default ws://127.0.0.1:8766). By default a Zenoh router on
/// tcp/0.0.0.0:7447, so robots connect to it. SIGINT/SIGTERM stop it.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Cli {
    /// The fleet configuration (TOML; see processes/fleet/src/config.rs and
    /// deploy/fleet.example.toml).
    config: PathBuf,
    /// Override zenoh.listen (repeatable), e.g. tcp/0.0.0.0:7447.
    #[arg(long)]
    listen: Vec<String>,
    /// Override out_dir.
    #[arg(long)]
    out_dir: Option<PathBuf>,
    /// The robots run on this host: record each tile's mapper → fleet latency
    /// in robots.json (tile_latency_us: p50, p99, max, count).
    #[arg(long)]
    same_host: bool,
}

fn main() -> std::process::ExitCode {
    tilt3d_common::cli::exit_code(run())
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    tilt3d_common::signals::install_termination();
    tilt3d_common::logging::init("fleet", "info,zenoh=warn");
    let mut cfg = tilt3d_fleet::FleetConfig::load(&cli.config)?;
    if !cli.listen.is_empty() {
        cfg.zenoh.listen = cli.listen;
    }
    if let Some(o) = cli.out_dir {
        cfg.out_dir = std::env::current_dir()?.join(o);
    }
    // The overrides meet the same checks as the file.
    let cfg = cfg.validated("the command line (--listen/--out-dir)")?;
    tilt3d_fleet::run(&cfg, Some(&cli.config), tilt3d_fleet::RunOptions { same_host: cli.same_host })?;
    Ok(())
}
