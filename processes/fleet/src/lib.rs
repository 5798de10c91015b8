//! `tilt3d-fleet`: the off-board map server of several robots. It subscribes
//! to every robot's map tiles over Zenoh (`tilt3d/*/map/tile`, published by
//! each robot's `tilt3d-bridge`), merges them into one site map with the
//! robots' own grid code, and serves it: the map export of
//! docs/interfaces.md and `map.png` (periodically and at exit), region
//! queries (`tilt3d/fleet/map?region=x0,y0,x1,y1`), the robots' status
//! (`tilt3d/fleet/robots`, and `robots.json`), and a Foxglove live view.
//!
//! - [`config`]: the server's TOML file (Zenoh link, robots and their site transforms);
//! - [`site`]: a robot's map frame in the site frame;
//! - [`merge`]: tiles into the site map by inverse mapping, regions out;
//! - [`robots`]: who is live, silent, back or restarted;
//! - [`view`]: the fleet in Foxglove (each robot's newest tile in the site frame);
//! - [`run`]: the loop.

pub mod config;
pub mod merge;
pub mod robots;
pub mod run;
pub mod site;
pub mod view;

pub use config::FleetConfig;
pub use run::{FleetError, RunOptions, run};
