//! iceoryx2 service names of the tilt3d process group.
//!
//! Each data stream is one publish-subscribe service plus an event service
//! of the same name whose notification wakes the consumers
//! (docs/iceoryx2-notes.md §1.8): nobody polls.

/// `ScanPacket`s from `tilt3d-scanner`, one per cycle (25 Hz).
pub const SCAN: &str = "tilt3d/scan";
/// `TurntableState`s from `tilt3d-turntable`, ≥ 200 Hz.
pub const TURNTABLE_STATE: &str = "tilt3d/turntable/state";
/// `TurntableCommand` → `TurntableReply` request-response, served by `tilt3d-turntable`.
pub const TURNTABLE_COMMAND: &str = "tilt3d/turntable/command";
/// `PoseStamped`s from `tilt3d-pose`, ≥ 100 Hz.
pub const POSE: &str = "tilt3d/pose";
/// The local map `GridTile` from `tilt3d-mapper`, once per cycle.
pub const MAP_TILE: &str = "tilt3d/map/tile";
/// The front-strip `FlatnessVerdict` from `tilt3d-mapper`, once per cycle.
pub const FLATNESS: &str = "tilt3d/map/flatness";
/// `Heartbeat`s of every process (one publisher per process).
pub const HEARTBEAT: &str = "tilt3d/heartbeat";

/// Event ids on the event services.
pub mod event_id {
    /// New data was published on the same-name pub/sub service.
    pub const DATA: usize = 1;
    /// A notifier (producer) was created.
    pub const PRODUCER_CREATED: usize = 10;
    /// A notifier was dropped (clean shutdown).
    pub const PRODUCER_DROPPED: usize = 11;
    /// A notifier's process died; emitted by whoever cleaned up its node.
    pub const PRODUCER_DEAD: usize = 12;
}

/// Every pub/sub service of the group, for tools that list them.
pub const ALL: [&str; 6] = [SCAN, TURNTABLE_STATE, POSE, MAP_TILE, FLATNESS, HEARTBEAT];
