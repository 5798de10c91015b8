//! `tilt3d-bench` — IPC transport and process-group latency measurements.

use std::path::PathBuf;

use anyhow::Result;
use clap::{Parser, Subcommand};
use tilt3d_bench::{default_json_path, latency, transport, write_json};

/// Measures tilt3d's IPC on this machine and writes the results as JSON
/// (with the machine: cores, CPU model, kernel, load).
#[derive(Parser, Debug)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// iceoryx2 vs a Unix socket with serde (and raw bytes) between two
    /// processes: round trip and one way, same core and cross core, for a
    /// ScanPacket, a GridTile and a 300 × 300 map layer.
    Transport(transport::TransportArgs),
    /// Starts the process group on the simulator (tilt3d-launch) and measures
    /// each stage: scanner, iceoryx2 hop, mapper, the 40 ms cycle.
    Latency(latency::LatencyArgs),
    /// The other end of one transport measurement (started by `transport`).
    #[command(hide = true)]
    TransportChild(transport::ChildArgs),
}

fn main() -> std::process::ExitCode {
    tilt3d_common::cli::exit_code(run())
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    // Progress of the bench at info; everyone else (iceoryx2, the common plumbing) at warn.
    tilt3d_common::logging::init("bench", "warn,tilt3d_bench=info,iceoryx2_bb_loggers=error");
    match cli.command {
        Cmd::Transport(args) => {
            let args = args.validated().map_err(anyhow::Error::msg)?;
            let report = transport::run(&args)?;
            finish(&transport::format_table(&report), &report, args.json, "transport")?;
        }
        Cmd::Latency(args) => {
            let args = args.validated().map_err(anyhow::Error::msg)?;
            let report = latency::run(&args)?;
            finish(&latency::format_table(&report), &report, args.json, "latency")?;
        }
        Cmd::TransportChild(args) => transport::child_main(&args)?,
    }
    Ok(())
}

/// Prints the table and writes the JSON (to `json` or the default path).
fn finish(table: &str, report: &impl serde::Serialize, json: Option<PathBuf>, bench: &str) -> Result<()> {
    print!("{table}");
    let path = json.unwrap_or_else(|| default_json_path(bench));
    write_json(&path, report)?;
    println!("json: {}", path.display());
    Ok(())
}
