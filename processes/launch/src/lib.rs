//! `tilt3d-launch`: the process group on a simulated world, for development
//! and the README's main command.
//!
//! It starts `tilt3d-sim online` (the virtual LMS291, turntable and base on
//! pseudo-terminals) and the four robot processes against those devices,
//! prefixes their logs, restarts a process that dies (with backoff), prints a
//! live status line, and at the end of the scenario (or on Ctrl-C) stops the
//! group in order, so the mapper writes its map export, then renders the
//! picture and writes a summary.

pub mod plan;
pub mod run;
pub mod status;
pub mod supervisor;
