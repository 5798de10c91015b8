//! Plumbing every tilt3d process shares, written once:
//!
//! - [`clock`]: CLOCK_MONOTONIC nanoseconds, the one clock of the group;
//! - [`logging`]: tracing initialisation (env-filter; iceoryx2's own log
//!   through its `tracing` feature, docs/iceoryx2-notes.md §1.14);
//! - [`ipc`]: the iceoryx2 node, the group's services with their QoS
//!   ([`ipc::Qos`]), producers that publish + notify and consumers that wake on
//!   the notification, dead-node cleanup, wire-version errors;
//! - [`heartbeat`]: the periodic health report of a process;
//! - [`load_config`]: the robot configuration with clear errors.
//!
//! SIGINT/SIGTERM: iceoryx2 installs the handlers when the node is created
//! (`SignalHandlingMode::HandleTerminationRequests`); WaitSet loops return
//! on them and other loops ask [`ipc::Ipc::shutdown_requested`].

pub mod cli;
pub mod clock;
pub mod heartbeat;
pub mod ipc;
pub mod logging;
pub mod realtime;
pub mod signals;
pub mod stats;

pub use tilt3d_config as config;
pub use tilt3d_config::RobotConfig;

use std::path::Path;

/// Loads the robot configuration (`None` = built-in defaults) and logs where
/// it came from. The error names the file and the bad key.
pub fn load_config(path: Option<&Path>) -> Result<RobotConfig, tilt3d_config::ConfigError> {
    let cfg = RobotConfig::load_or_default(path)?;
    match path {
        Some(p) => tracing::info!(config = %p.display(), "configuration loaded"),
        None => tracing::info!("no --config given: using built-in defaults"),
    }
    Ok(cfg)
}
