//! The periodic health report every process publishes on
//! `tilt3d/heartbeat`: role, pid, wire version and named counters.

use tilt3d_shared_types::{Counter, HEARTBEAT_COUNTERS, Heartbeat, WIRE_VERSION, fixed_name, services};

use crate::clock::monotonic_ns;
use crate::ipc::{Ipc, IpcError, Producer};

/// Publishes a [`Heartbeat`] at most once per period.
pub struct HeartbeatPublisher {
    producer: Producer<Heartbeat>,
    role: [u8; tilt3d_shared_types::NAME_BYTES],
    start_stamp_ns: u64,
    period_ns: u64,
    next_due_ns: u64,
    seq: u64,
}

impl HeartbeatPublisher {
    pub fn new(ipc: &Ipc) -> Result<Self, IpcError> {
        let now = monotonic_ns();
        Ok(Self {
            producer: ipc.producer(services::HEARTBEAT)?,
            role: fixed_name(ipc.role()),
            start_stamp_ns: now,
            period_ns: ipc.ipc_config().heartbeat_ms * 1_000_000,
            next_due_ns: now,
            seq: 0,
        })
    }

    /// The period in nanoseconds.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Publishes if a period has passed since the last one. `counters` are
    /// (name, value) pairs; names beyond 24 bytes and counters beyond `HEARTBEAT_COUNTERS` are cut.
    pub fn tick(&mut self, counters: &[(&str, u64)]) -> Result<bool, IpcError> {
        let now = monotonic_ns();
        if now < self.next_due_ns {
            return Ok(false);
        }
        self.next_due_ns = now + self.period_ns;
        self.publish_now(now, counters)?;
        Ok(true)
    }

    /// Publishes now regardless of the period (e.g. at shutdown).
    pub fn publish_now(&mut self, now: u64, counters: &[(&str, u64)]) -> Result<(), IpcError> {
        let seq = self.seq;
        self.seq += 1;
        let role = self.role;
        let start = self.start_stamp_ns;
        self.producer.publish_with(|hb| {
            hb.seq = seq;
            hb.stamp_ns = now;
            hb.start_stamp_ns = start;
            hb.pid = std::process::id();
            hb.wire_version = WIRE_VERSION;
            hb.role = role;
            let n = counters.len().min(HEARTBEAT_COUNTERS);
            hb.counter_count = n as u32;
            for (slot, (name, value)) in hb.counters.iter_mut().zip(counters.iter()) {
                *slot = Counter { name: fixed_name(name), value: *value };
            }
        })?;
        Ok(())
    }
}
