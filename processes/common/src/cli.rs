//! How a tilt3d binary ends: a user error is one line on stderr naming the
//! bad input (its causes after colons) and exit code 1, never a stack trace
//! (anyhow's Debug output would print one whenever `RUST_BACKTRACE` is set).

use std::fmt::Display;
use std::process::ExitCode;

/// Turns `main`'s result into the process's exit code.
pub fn exit_code<E: Display>(result: Result<(), E>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // `{:#}` prints an anyhow chain as "context: cause: cause".
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
