//! tilt3d-scanner: runs the LMS291 driver and publishes every scan as a
//! `ScanPacket` on `tilt3d/scan` (plus its event notification), with a
//! heartbeat carrying the driver's counters. Initialisation, the query
//! cycle and all fault recovery are in the library (`Lms291Driver::run`);
//! this is the loop around it. SIGINT/SIGTERM (iceoryx2's handlers) stop it
//! cleanly: the device is returned to on-request mode at 9600 baud.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::Context;
use clap::Parser;
use tilt3d_common::clock::monotonic_ns;
use tilt3d_common::heartbeat::HeartbeatPublisher;
use tilt3d_common::ipc::Ipc;
use tilt3d_scanner::{Lms291Driver, RunEvent};
use tilt3d_shared_types::{ScanPacket, services};

const ROLE: &str = "scanner";

/// Runs the SICK LMS291 and publishes its scans.
#[derive(Debug, Parser)]
#[command(name = "tilt3d-scanner", version, about)]
struct Args {
    /// Robot configuration file (TOML); built-in defaults when absent.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Serial device of the scanner (overrides `scanner.device`).
    #[arg(long, value_name = "PATH")]
    device: Option<PathBuf>,
}

fn main() -> std::process::ExitCode {
    tilt3d_common::cli::exit_code(run())
}

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    let cfg = tilt3d_common::load_config(args.config.as_deref())?;
    tilt3d_common::logging::init(ROLE, &cfg.log.filter);
    let rt = tilt3d_common::realtime::apply(ROLE, &cfg.realtime);
    let mut scanner_cfg = cfg.scanner.clone();
    if let Some(d) = args.device {
        scanner_cfg.device = d;
    }
    tracing::info!(device = %scanner_cfg.device.display(), baud = scanner_cfg.baud, mode = ?scanner_cfg.mode, realtime = ?rt, "scanner starting");

    let ipc = Ipc::new(ROLE, &cfg.ipc)?;
    let mut scans = ipc.producer::<ScanPacket>(services::SCAN)?;
    let mut heartbeat = HeartbeatPublisher::new(&ipc)?;
    let mut driver = Lms291Driver::new(scanner_cfg).context("scanner configuration")?;

    let stop = AtomicBool::new(false);
    let mut publish_failures = 0u64;
    driver.run(&stop, |ev| {
        let counters = match ev {
            RunEvent::Scan { packet, counters } => {
                let published = scans.publish_with(|p| {
                    *p = *packet;
                    p.publish_stamp_ns = monotonic_ns();
                });
                if let Err(e) = published {
                    publish_failures += 1;
                    tracing::warn!(error = %e, seq = packet.seq, "scan not published");
                }
                counters
            }
            RunEvent::Idle { counters } | RunEvent::Fault { counters, .. } => counters,
        };
        if let Err(e) = heartbeat.tick(&counters.named()) {
            tracing::debug!(error = %e, "heartbeat not published");
        }
        if ipc.shutdown_requested() {
            stop.store(true, Ordering::Relaxed);
        }
    });
    let _ = heartbeat.publish_now(monotonic_ns(), &driver.counters().named());
    tracing::info!(published = scans.sent(), publish_failures, counters = ?driver.counters(), "scanner stopped");
    Ok(())
}
