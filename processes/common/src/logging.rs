//! One tracing initialisation for every process.

use iceoryx2::prelude::{LogLevel, set_log_level};
use tracing_subscriber::EnvFilter;

/// Installs the global tracing subscriber: `RUST_LOG` if set, else
/// `default_filter` (usually `RobotConfig::log.filter`). iceoryx2 filters by
/// its own level before forwarding to tracing (docs/iceoryx2-notes.md §1.14), so
/// its level is raised to Warn unless the filter asks for iceoryx2 debug.
/// Logs go to stderr; calling this twice is harmless.
pub fn init(role: &str, default_filter: &str) {
    let filter =
        std::env::var("RUST_LOG").ok().filter(|s| !s.trim().is_empty()).unwrap_or_else(|| default_filter.to_string());
    let iox_level = if filter.contains("iceoryx2_bb_loggers=debug") || filter.contains("iceoryx2_bb_loggers=trace") {
        LogLevel::Debug
    } else if filter.contains("iceoryx2_bb_loggers=info") {
        LogLevel::Info
    } else {
        LogLevel::Warn
    };
    set_log_level(iox_level);
    let env_filter = EnvFilter::try_new(&filter).unwrap_or_else(|e| {
        eprintln!("{role}: invalid log filter {filter:?} ({e}); using \"info\"");
        EnvFilter::new("info")
    });
    let _ = tracing_subscriber::fmt()
        .with_env_filter(env_filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
}
