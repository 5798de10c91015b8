//! `tilt3d-viz` — the live Foxglove view and MCAP recording of a tilt3d group.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context as _, Result, bail};
use clap::Parser;
use tilt3d_viz::{LiveServer, RecordOptions, Recording, StampClock, VizChannels};

/// Observes the tilt3d process group (read-only, like tilt3d-status) and
/// serves what it sees to the Foxglove app over the Foxglove WebSocket
/// protocol (open `ws://127.0.0.1:8765` in Foxglove: "Open connection"), and
/// records the same channels, plus every raw wire message, into an MCAP
/// file with --record. SIGINT/SIGTERM finish the file cleanly.
#[derive(Parser, Debug)]
#[command(version, about)]
struct Cli {
    /// Robot configuration the group runs with (its [ipc] section names the
    /// group; it is stored in the recording).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Address of the WebSocket server, host:port (port 0: any free port).
    #[arg(long, default_value = "127.0.0.1:8765")]
    bind: String,
    /// Record into this MCAP file (created or truncated).
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
    /// No WebSocket server (record only).
    #[arg(long)]
    no_server: bool,
    /// If the server cannot bind (address in use), go on recording without
    /// it instead of exiting (the launcher's choice: the recording matters more).
    #[arg(long)]
    server_optional: bool,
    /// Write MCAP chunks uncompressed (default: lz4).
    #[arg(long)]
    no_compression: bool,
}

fn split_bind(bind: &str) -> Result<(String, u16)> {
    let (host, port) = bind.rsplit_once(':').with_context(|| format!("--bind {bind:?}: expected host:port"))?;
    let port: u16 = port.parse().with_context(|| format!("--bind {bind:?}: bad port {port:?}"))?;
    Ok((host.trim_start_matches('[').trim_end_matches(']').to_string(), port))
}

fn main() -> std::process::ExitCode {
    tilt3d_common::cli::exit_code(run())
}

fn run() -> Result<()> {
    let cli = Cli::parse();
    // SIGINT/SIGTERM before the iceoryx2 node exists (which then takes them
    // over) must still end with a finished recording, not a killed process.
    tilt3d_common::signals::install_termination();
    tilt3d_common::logging::init("viz", "info,iceoryx2_bb_loggers=warn");
    if cli.no_server && cli.record.is_none() {
        bail!("--no-server without --record has nothing to do");
    }
    let cfg = tilt3d_common::load_config(cli.config.as_deref())?;
    // The TOML the processes run with, verbatim when given (recording.rs contract).
    let robot_toml = match &cli.config {
        Some(p) => std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
        None => cfg.to_toml(),
    };
    let ctx = foxglove::Context::new();
    let clock = StampClock::measure();
    let opts = RecordOptions { compress: !cli.no_compression, ..RecordOptions::default() };
    let recording = match &cli.record {
        Some(path) => Some(Recording::create(path, &ctx, &robot_toml, clock, &opts)?),
        None => None,
    };
    let server = if cli.no_server {
        None
    } else {
        let (host, port) = split_bind(&cli.bind)?;
        match LiveServer::start(&ctx, &host, port) {
            Ok(s) => Some(s),
            Err(e) if cli.server_optional && recording.is_some() => {
                tracing::warn!(error = %e, "no live view for this run; recording only");
                None
            }
            Err(e) => return Err(e.into()),
        }
    };
    let mut channels = VizChannels::new(&ctx, &cfg, clock)?;

    // A killed viz still leaves a readable prefix: flush the chunk every few seconds.
    let mut last_flush = Instant::now();
    let result = tilt3d_viz::live::run(
        &cfg,
        &mut channels,
        |_| {
            if last_flush.elapsed() >= Duration::from_secs(5) {
                last_flush = Instant::now();
                if let Some(r) = &recording
                    && let Err(e) = r.flush()
                {
                    tracing::error!(error = %e, "recording flush failed");
                }
            }
        },
        || server.as_ref().map(LiveServer::client_count).unwrap_or(0),
    );
    let k = channels.counters();
    tracing::info!(
        scans = k.scans,
        tiles = k.tiles,
        verdicts = k.verdicts,
        point_clouds = k.point_clouds,
        bad_poses = k.bad_poses,
        "stopping"
    );
    if let Some(s) = server {
        s.stop();
    }
    drop(channels);
    if let Some(r) = recording {
        let path = r.finish()?;
        tracing::info!(path = %path.display(), "recording finished");
    }
    let c = result?;
    if c.scans.lost + c.tiles.lost + c.verdicts.lost > 0 {
        tracing::warn!(
            lost_scans = c.scans.lost,
            lost_tiles = c.tiles.lost,
            lost_verdicts = c.verdicts.lost,
            lost_table = c.table.lost,
            lost_poses = c.poses.lost,
            "viz fell behind: messages were lost"
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bind_addresses_split_and_bad_ones_are_named() {
        assert_eq!(split_bind("127.0.0.1:8765").unwrap(), ("127.0.0.1".to_string(), 8765));
        assert_eq!(split_bind("[::1]:0").unwrap(), ("::1".to_string(), 0));
        assert!(split_bind("localhost").unwrap_err().to_string().contains("localhost"));
        assert!(split_bind("h:99999").unwrap_err().to_string().contains("99999"));
    }
}
