//! tilt3d-turntable: drives the pan/tilt table through its program, publishes
//! `TurntableState` at the controller's tick rate (≥ 200 Hz) and serves
//! `TurntableCommand` requests. The logic lives in the library; this is the
//! loop around it.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use clap::Parser;
use tilt3d_common::clock::{monotonic_ns, sleep_until_ns};
use tilt3d_common::heartbeat::HeartbeatPublisher;
use tilt3d_common::ipc::Ipc;
use tilt3d_shared_types::{TurntableCommand, TurntableReply, TurntableState, services};
use tilt3d_turntable::program_file::load_program;
use tilt3d_turntable::{ControllerSettings, SerialMotionController, TurntableController};

const ROLE: &str = "turntable";

/// Runs the turntable controller process.
#[derive(Debug, Parser)]
#[command(name = "tilt3d-turntable", version, about)]
struct Args {
    /// Robot configuration file (TOML); built-in defaults when absent.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Run the `[[turntable]]` program of this file (e.g. a scenario)
    /// instead of the configured one.
    #[arg(long, value_name = "FILE")]
    program: Option<PathBuf>,
    /// Serial device of the motion controller (overrides `turntable.device`).
    #[arg(long)]
    device: Option<PathBuf>,
    /// Start idle (hold the current angles) instead of running the program.
    #[arg(long)]
    idle: bool,
}

fn main() -> std::process::ExitCode {
    tilt3d_common::cli::exit_code(run())
}

fn run() -> anyhow::Result<()> {
    let args = Args::parse();
    let cfg = tilt3d_config::RobotConfig::load_or_default(args.config.as_deref())?;
    tilt3d_common::logging::init(ROLE, &cfg.log.filter);
    let rt = tilt3d_common::realtime::apply(ROLE, &cfg.realtime);
    let tc = &cfg.turntable;
    let program = match &args.program {
        Some(p) => load_program(p, &tc.limits)?,
        None => tc.program.clone(),
    };
    let device_path = args.device.clone().unwrap_or_else(|| tc.device.clone());
    tracing::info!(device = %device_path.display(), segments = program.len(), realtime = ?rt, "turntable starting");

    let ipc = Ipc::new(ROLE, &cfg.ipc)?;
    let mut states = ipc.producer::<TurntableState>(services::TURNTABLE_STATE)?;
    let server = ipc
        .request_response::<TurntableCommand, TurntableReply>(services::TURNTABLE_COMMAND)?
        .server_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("service {}: server: {e:?}", services::TURNTABLE_COMMAND))?;
    let mut heartbeat = HeartbeatPublisher::new(&ipc)?;

    let ack_timeout = Duration::from_millis(tc.ack_timeout_ms);
    let device = SerialMotionController::open(&device_path, tc.baud, ack_timeout).unwrap_or_else(|e| {
        tracing::warn!(error = %e, "motion controller not there yet; retrying");
        SerialMotionController::connect_later(&device_path, tc.baud, ack_timeout)
    });
    let settings = ControllerSettings::from_config(tc);
    let mut ctl = TurntableController::new(settings, tc.limits, program, !args.idle, device)
        .context("the turntable program is invalid")?;

    let mut next_ns = monotonic_ns();
    let mut waiting_logged = false;
    while !ipc.shutdown_requested() {
        loop {
            match server.receive() {
                Ok(Some(request)) => {
                    let reply = ctl.handle_command(request.payload());
                    if let Err(e) = request.send_copy(reply) {
                        tracing::warn!(error = ?e, "cannot answer a turntable command");
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!(error = ?e, "turntable command receive failed");
                    break;
                }
            }
        }
        let state = ctl.step(monotonic_ns());
        // Until the controller has answered, the angles are not known (and
        // not 0°: after a restart the table is where its counts say).
        if ctl.position_known() {
            states.publish(&state)?;
        } else if !waiting_logged && state.fault_bits != 0 {
            waiting_logged = true;
            tracing::warn!(
                fault_bits = state.fault_bits,
                "no answer from the motion controller yet: no state published until it answers"
            );
        }
        let c = ctl.counters();
        let d = ctl.device().decode_stats();
        heartbeat.tick(&[
            ("ticks", c.ticks),
            ("acks", c.acks),
            ("timeouts", c.timeouts),
            ("resyncs", c.resyncs),
            ("device_lost", c.device_lost),
            ("reconnects", c.reconnects),
            ("cmd_accepted", c.commands_accepted),
            ("cmd_refused", c.commands_refused),
            ("device_refusals", c.device_refusals),
            ("device_rx_errors", c.device_rx_errors),
            ("rx_bad_crc", d.bad_crc),
            ("rx_garbage_bytes", d.garbage_bytes),
            ("stale_acks", ctl.device().stale_acks()),
            ("fault_bits", u64::from(state.fault_bits)),
        ])?;
        next_ns += settings.tick_ns;
        let now = monotonic_ns();
        if now > next_ns + 20 * settings.tick_ns {
            // Far behind (the device blocked us for 100 ms): restart the
            // schedule instead of bursting ticks to catch up. Shorter delays
            // are caught up, keeping the average rate; the controller's
            // queue feedback absorbs the burst.
            next_ns = now;
        }
        sleep_until_ns(next_ns);
    }
    tracing::info!("turntable stopping");
    Ok(())
}
