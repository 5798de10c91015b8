//! The way out of the bridge for one stream's samples, whatever the output:
//! the group's wire bytes on its own Zenoh key (`crate::run`) or a ROS 2
//! message (`crate::ros2::node`).

/// What became of one sample handed to a [`Sink`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sent {
    /// Handed to Zenoh, this many payload bytes.
    Bytes(usize),
    /// Zenoh refused it (the session is closing).
    LinkDown,
    /// The sample cannot be turned into this output (a NaN pose for TF, an
    /// unknown range unit for a LaserScan): counted, never sent.
    Refused,
}

/// One way out for a stream's samples: the wire bytes on the bridge's own
/// key, or a ROS 2 message (`crate::ros2::node`).
pub trait Sink<T> {
    fn send(&mut self, s: &T) -> Sent;
}
