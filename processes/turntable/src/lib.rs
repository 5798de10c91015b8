//! The turntable controller (docs/system.md §2): it owns the motion profile, the
//! limits and the angle bookkeeping of the pan/tilt table.
//!
//! - [`motion`]: pure planning — per-axis speed/acceleration-limited
//!   profiles, the hold / nod / sweep [`ProgramRunner`], command validation
//!   and pulses per tick ([`MotionPlanner`]). The offline simulator steps it
//!   in simulated time.
//! - [`protocol`]: the serial protocol of the pulse-output motion controller.
//! - [`controller`]: one tick of the controller loop over any
//!   [`MotionController`]: pulses out, acknowledgement in, `TurntableState`.
//! - [`serial`]: the [`MotionController`] over a real serial port.
//! - [`program_file`]: programs from a scenario's `[[turntable]]` array.
//! - [`serial_line`]: framing, CRC and device-clock mapping shared with the
//!   robot base's protocol (`tilt3d-pose`).

pub mod controller;
pub mod motion;
pub mod program_file;
pub mod protocol;
pub mod serial;
pub mod serial_line;

pub use controller::{
    Backlash, ControllerCounters, ControllerSettings, MotionController, MotionError, Received, TurntableController,
};
pub use motion::{AxisProfile, Mode, MotionPlanner, ProgramRunner, Refusal, TickPulses, check_program};
pub use protocol::{Ack, HostCommand, ack_status};
pub use serial::SerialMotionController;
