//! Channel contract of a tilt3d MCAP recording: what `tilt3d-viz --record`
//! writes and `tilt3d-replay FILE.mcap` reads.
//!
//! Besides the Foxglove well-known-schema channels (for people), a recording
//! carries every raw wire message the mapper consumed, so replay needs nothing
//! else. A raw channel's message data is the value's bytes exactly as they lie
//! in shared memory (`bytemuck::bytes_of`, little-endian `#[repr(C)]`); its
//! schema name is the iceoryx2 type name (`tilt3d.<Type>.v<WIRE_VERSION>`), so a
//! reader built for another wire version refuses the channel instead of
//! misreading it.

/// MCAP message encoding (and schema encoding) of the raw channels.
pub const RAW_ENCODING: &str = "tilt3d-repr-c";

/// Raw `ScanPacket`s, in the order the scanner published them.
pub const RAW_SCAN_TOPIC: &str = "/tilt3d/raw/scan";
/// Raw `TurntableState`s.
pub const RAW_TURNTABLE_STATE_TOPIC: &str = "/tilt3d/raw/turntable_state";
/// Raw `PoseStamped`s.
pub const RAW_POSE_TOPIC: &str = "/tilt3d/raw/pose";
/// Raw `GridTile`s as the mapper published them (the recorded map).
pub const RAW_MAP_TILE_TOPIC: &str = "/tilt3d/raw/map_tile";
/// Raw `FlatnessVerdict`s.
pub const RAW_FLATNESS_TOPIC: &str = "/tilt3d/raw/flatness";

/// MCAP metadata record holding the robot configuration of the run.
pub const CONFIG_METADATA_NAME: &str = "tilt3d.robot_config";
/// Key in [`CONFIG_METADATA_NAME`] whose value is the robot TOML, verbatim.
pub const CONFIG_METADATA_TOML_KEY: &str = "toml";
