//! `tilt3d-bridge`: the process group's streams beyond this computer, over
//! Zenoh (Eclipse; what ROS 2's `rmw_zenoh` runs on). On the robot the group
//! talks through iceoryx2 shared memory; an operator's laptop, navigation on
//! another board or a fleet server subscribe to the bridge's keys instead.
//!
//! - [`wire`]: the key of each stream (`tilt3d/<robot>/map/tile`, …), the
//!   encoding that names each sample's type and wire version, and the
//!   checked decode every receiver uses;
//! - [`forward`]: rate limits per key and the counters of what was dropped;
//! - [`session`]: a Zenoh session from the `[bridge.zenoh]` settings;
//! - [`commands`]: turntable commands from Zenoh, through the group's own
//!   command service (off by default);
//! - [`ros2`]: the map as a ROS 2 node on `rmw_zenoh` sees it (off by default);
//! - [`run`]: the loop (iceoryx2 WaitSet in, Zenoh publishers out).

pub mod commands;
pub mod error;
pub mod forward;
pub mod ros2;
pub mod run;
pub mod session;
pub mod sink;
pub mod wire;

pub use error::BridgeError;
pub use run::{BridgeReport, run};
