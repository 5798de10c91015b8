//! `tilt3d-render DIR [--out FILE] [--title TEXT]`: a map export directory
//! (elevation.npy, obstacle.npy, meta.json; optionally robot_path.npy,
//! truth_path.npy, metrics.json) as a PNG.

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;

/// Render a tilt3d map export as a PNG: elevation colours with a legend in
/// cm, obstacles in red, unknown cells grey-checkered, robot path and pose,
/// scale bar in metres.
#[derive(Debug, Parser)]
#[command(name = "tilt3d-render", version)]
struct Args {
    /// The map export directory.
    dir: PathBuf,
    /// Where to write the PNG (default: DIR/map.png).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Title (default: the scenario named in DIR/metrics.json, else the directory name).
    #[arg(long)]
    title: Option<String>,
}

fn main() -> std::process::ExitCode {
    tilt3d_common::cli::exit_code(run())
}

fn run() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    let out = args.out.clone().unwrap_or_else(|| args.dir.join("map.png"));
    tilt3d_render::render_export_dir(&args.dir, &out, args.title.as_deref())
        .with_context(|| format!("rendering {}", args.dir.display()))?;
    tracing::info!(png = %out.display(), "written");
    Ok(())
}
