//! The SICK LMS291 on the robot (docs/system.md §1, docs/lms2xx-protocol.md).
//!
//! - [`codec`]: telegrams, CRC, requests and replies, no I/O.
//! - [`stream`]: the streaming decoder (chunks → telegrams / ACK / NAK / rejections).
//! - [`scan`]: a B0 reply → `ScanPacket`.
//! - [`schedule`]: when to send the next request (the 40 ms cycle, phase-locked to the mirror).
//! - [`clock`]: `monotonic_ns` and the per-scan timestamp model.
//! - [`driver`]: the serial driver with initialisation, the query cycle,
//!   fault counting and recovery.

pub mod clock;
pub mod codec;
pub mod driver;
pub mod low_latency;
pub mod scan;
pub mod schedule;
pub mod stream;

pub use clock::monotonic_ns;
pub use driver::{DriverError, Lms291Driver, RunEvent, ScanOutcome, ScannerCounters};
