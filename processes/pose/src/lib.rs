//! The pose process's library: dead reckoning of the robot's pose from the
//! base's wheel odometry, gyro heading and tilt sensor (docs/system.md §4,
//! Eq. 6–7 inputs), the base's serial protocol and its serial backend.
//!
//! - [`protocol`]: the base's 100 Hz sample stream.
//! - [`dead_reckoning`]: pure integration, uncertainty and sample rejection.
//! - [`serial`]: the [`BaseDevice`] trait and its serial-port implementation.
//! - [`state_file`]: the saved dead-reckoning state a restarted process
//!   continues from.
//! - [`PoseEstimator`]: dead reckoning with the base's clock mapped onto
//!   CLOCK_MONOTONIC, as the live process runs it.

pub mod dead_reckoning;
pub mod protocol;
pub mod serial;
pub mod state_file;

pub use dead_reckoning::{
    Anchor, DeadReckoner, DeadReckoningSettings, Discontinuity, PoseCounters, ReckonerSnapshot, Rejection,
    ResumeOutcome, StartPose,
};
pub use protocol::{BaseSample, base_status};
pub use serial::{BaseDevice, BaseError, SerialBase, Timed};
pub use state_file::{StateFileError, StateProblem, StateWriter};

use tilt3d_shared_types::PoseStamped;
use tilt3d_turntable::serial_line::DeviceClock;

/// Dead reckoning fed with timed samples from a live base: each pose is
/// stamped with the host time of the sample's device time (least-delay
/// clock mapping), not with its arrival.
#[derive(Debug, Clone)]
pub struct PoseEstimator {
    reckoner: DeadReckoner,
    clock: DeviceClock,
}

impl PoseEstimator {
    pub fn new(reckoner: DeadReckoner) -> Self {
        Self { reckoner, clock: DeviceClock::default() }
    }

    pub fn reckoner(&self) -> &DeadReckoner {
        &self.reckoner
    }

    /// Books one received sample.
    pub fn on_sample(&mut self, t: &Timed) -> Result<PoseStamped, Rejection> {
        self.clock.observe(t.sample.device_time_us.saturating_mul(1000), t.host_receive_ns);
        let stamp = self.clock.to_host_ns(t.sample.device_time_us.saturating_mul(1000)).unwrap_or(t.host_receive_ns);
        self.reckoner.update(&t.sample, stamp)
    }

    /// The last pose again (for publishing while the base is silent).
    pub fn current(&mut self, valid: bool) -> PoseStamped {
        self.reckoner.pose(valid)
    }
}
