//! `tilt3d-ros2`: tilt3d's map as ROS 2 messages, without a transport
//! (docs/ros2.md). `tilt3d-bridge` puts them on Zenoh as a node on
//! `rmw_zenoh`; `tilt3d-replay --rosbag2` writes them into a rosbag2 bag.
//!
//! - [`cdr`]: the encoding; [`msgs`]: the messages from the group's wire types;
//! - [`graph`]: rmw_zenoh's keys, tokens, QoS strings, type hashes, attachment;
//! - [`cost`]: traversability, the graded cost of the costmap;
//! - [`layers`]: the tile as grid cells, the elevation scaling, the TF chain;
//! - [`bag`]: rosbag2 bags of those messages (MCAP, `ros2` profile).

pub mod bag;
pub mod cdr;
pub mod cost;
pub mod graph;
pub mod layers;
pub mod msgs;
