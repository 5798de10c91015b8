//! tilt3d-viz: what the robot sees, in the tools robotics engineers use.
//! The group's messages become Foxglove well-known-schema channels (live on
//! the Foxglove WebSocket protocol, recorded into MCAP) plus the raw wire
//! messages a replay needs (shared-types/src/recording.rs).
//!
//! - [`convert`]: pure conversions wire type → Foxglove message (Eq. 1, 2, 6–8);
//! - [`points`]: world points of accepted and DAF-rejected beams;
//! - [`raw`]: the raw channels' schemas and decoding;
//! - [`recording`]: [`VizChannels`] (every channel, one `log_*` per wire
//!   type), [`Recording`] (an MCAP file), [`LiveServer`] (WebSocket);
//! - [`live`]: the read-only observer loop of the `tilt3d-viz` process.
//!
//! Writing a recording without the process group (what replay does):
//!
//! ```no_run
//! # fn demo(cfg: &tilt3d_config::RobotConfig, toml: &str) -> Result<(), tilt3d_viz::VizError> {
//! use tilt3d_viz::{Recording, RecordOptions, StampClock, VizChannels};
//! let ctx = foxglove::Context::new();
//! let clock = StampClock::IDENTITY; // or the recorded offset
//! let rec = Recording::create("out/replay.mcap".as_ref(), &ctx, toml, clock, &RecordOptions::default())?;
//! let mut ch = VizChannels::new(&ctx, cfg, clock)?;
//! // per message, in time order: ch.log_turntable(&s); ch.log_pose(&p); ch.log_scan(&scan);
//! // ch.log_scan_report(report); ch.log_tile(&tile); ch.log_verdict(&v);
//! rec.finish()?;
//! # Ok(()) }
//! ```

pub mod convert;
pub mod live;
pub mod points;
pub mod raw;
pub mod recording;

pub use convert::StampClock;
pub use recording::{ChannelCounters, LiveServer, RecordOptions, Recording, VizChannels, VizError, topics};
