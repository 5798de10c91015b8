//! Collects the group's state for `tilt3d-status`: living iceoryx2 nodes and
//! the latest heartbeat of each process.

use std::collections::BTreeMap;

use tilt3d_common::clock::monotonic_ns;
use tilt3d_common::ipc::{Consumer, Ipc, IpcError};
use tilt3d_shared_types::{Heartbeat, name_str, services};

/// One process as seen by the status tool.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessView {
    pub role: String,
    pub pid: u32,
    /// Seconds since its last heartbeat (None: no heartbeat seen).
    pub heartbeat_age_s: Option<f64>,
    pub uptime_s: Option<f64>,
    pub wire_version: Option<u32>,
    pub counters: Vec<(String, u64)>,
}

/// Watches heartbeats and the node list.
pub struct StatusCollector {
    heartbeats: Consumer<Heartbeat>,
    latest: BTreeMap<(String, u32), Heartbeat>,
}

impl StatusCollector {
    pub fn new(ipc: &Ipc) -> Result<Self, IpcError> {
        Ok(Self { heartbeats: ipc.consumer(services::HEARTBEAT)?, latest: BTreeMap::new() })
    }

    /// Takes in the queued heartbeats and returns the processes: every living
    /// node of the group, with its heartbeat if one arrived.
    pub fn snapshot(&mut self, ipc: &Ipc) -> Vec<ProcessView> {
        let latest = &mut self.latest;
        let _ = self.heartbeats.drain(|hb| {
            latest.insert((name_str(&hb.role).to_string(), hb.pid), *hb);
        });
        let now = monotonic_ns();
        let mut out = Vec::new();
        let mut nodes = ipc.alive_nodes();
        nodes.sort();
        for (name, pid) in nodes {
            if name == ipc.role() {
                continue;
            }
            let hb = self.latest.get(&(name.clone(), pid));
            out.push(ProcessView {
                role: name,
                pid,
                heartbeat_age_s: hb.map(|h| now.saturating_sub(h.stamp_ns) as f64 * 1e-9),
                uptime_s: hb.map(|h| now.saturating_sub(h.start_stamp_ns) as f64 * 1e-9),
                wire_version: hb.map(|h| h.wire_version),
                counters: hb.map(|h| h.counters().map(|(n, v)| (n.to_string(), v)).collect()).unwrap_or_default(),
            });
        }
        // Heartbeats of processes whose node is gone are dropped: they are dead.
        let alive: Vec<(String, u32)> = out.iter().map(|p| (p.role.clone(), p.pid)).collect();
        self.latest.retain(|k, _| alive.contains(k));
        out
    }
}

/// The processes as JSON (for `--once --json`).
pub fn to_json(procs: &[ProcessView]) -> serde_json::Value {
    serde_json::Value::Array(
        procs
            .iter()
            .map(|p| {
                let counters: serde_json::Map<String, serde_json::Value> =
                    p.counters.iter().map(|(k, v)| (k.clone(), serde_json::Value::from(*v))).collect();
                serde_json::json!({
                    "role": p.role,
                    "pid": p.pid,
                    "heartbeat_age_s": p.heartbeat_age_s,
                    "uptime_s": p.uptime_s,
                    "wire_version": p.wire_version,
                    "counters": counters,
                })
            })
            .collect(),
    )
}

/// The processes as a table for the terminal.
pub fn to_table(procs: &[ProcessView]) -> String {
    let mut s = format!("{:<12} {:>8} {:>8} {:>9}  counters\n", "process", "pid", "uptime", "heartbeat");
    if procs.is_empty() {
        s.push_str("(no tilt3d process is running in this group)\n");
    }
    for p in procs {
        let up = p.uptime_s.map(|u| format!("{u:.0}s")).unwrap_or_else(|| "-".into());
        let hb = p.heartbeat_age_s.map(|a| format!("{a:.1}s ago")).unwrap_or_else(|| "none".into());
        let counters: Vec<String> = p.counters.iter().map(|(k, v)| format!("{k}={v}")).collect();
        s.push_str(&format!("{:<12} {:>8} {:>8} {:>9}  {}\n", p.role, p.pid, up, hb, counters.join(" ")));
    }
    s
}
