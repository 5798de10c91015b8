//! Virtual hardware for tests and the simulator: devices that speak the real
//! serial protocols on pseudo-terminals, so the robot's own drivers talk to
//! them exactly as they would to the real scanner, motion controller and base.
//!
//! The devices take their physics from the simulator through the traits of
//! [`truth`]; tests plug in fixed patterns. Robot processes never depend on
//! this crate.
//!
//! - [`lms291`]: the SICK LMS291 (docs/lms2xx-protocol.md).
//! - [`stepper`]: the pan/tilt turntable's pulse-output motion controller.
//! - [`base`]: the robot base's wheel odometry, gyro and tilt sensor.
//! - [`host_line`]: the serial line as a real host has it: receive buffer,
//!   overruns, USB adapter latency.
//! - [`truth`]: what the devices ask of the world (ranges, table and base
//!   motion).
//! - [`pty`]: the pty pair, its symlink and the device thread with fault
//!   switches (disappear / reappear / mute / garbage) every device uses.

pub mod base;
pub mod host_line;
pub mod lms291;
pub mod pty;
pub mod stepper;
pub mod truth;

pub use truth::{BaseTruth, BaseTruthSample, Echo, RangeSource, ScanTiming, TurntableTruth};
