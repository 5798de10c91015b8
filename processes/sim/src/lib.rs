//! tilt3d-sim: simulated worlds for the tilt3d robot.
//!
//! - [`scenario`]: the scenario file (docs/interfaces.md), strict parsing and
//!   validation, the bundled example scenarios;
//! - [`world`]: ground, boxes, cylinders, walls, pedestrians and exact ray casting;
//! - [`frames`]: the frame chain of docs/system.md §4 (Eq. 1, 2, 6, 7) as ground truth;
//! - [`motion`]: the true base motion ([`tilt3d_sim_devices::BaseTruth`]) and an
//!   ideal turntable profile ([`tilt3d_sim_devices::TurntableTruth`]);
//! - [`sensor`]: the LMS291 error model ([`tilt3d_sim_devices::RangeSource`])
//!   and the per-beam ground truth;
//! - [`rng`]: one seeded random stream per purpose;
//! - [`online`]: the world in real time behind the process group, on ptys;
//! - [`offline`]: the whole robot in simulated time, and [`metrics`]: its
//!   scoring against the ground truth.

pub mod frames;
pub mod metrics;
pub mod motion;
pub mod offline;
pub mod online;
pub mod rng;
pub mod scenario;
pub mod sensor;
pub mod world;

pub use scenario::{Scenario, ScenarioError};
