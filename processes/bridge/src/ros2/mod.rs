//! The map as a ROS 2 node on `rmw_zenoh` sees it (`[bridge.ros2]`,
//! docs/ros2.md): the node's Zenoh side. The messages, names, hashes and
//! the costmap are `tilt3d-ros2`'s (no transport in it, so a recording
//! converts to a rosbag2 bag with the same code).

pub mod node;
