//! The live one-line status of the group, from the heartbeats and the
//! flatness verdicts on iceoryx2.

use std::collections::BTreeMap;

use tilt3d_common::ipc::{Consumer, Ipc, IpcError};
use tilt3d_shared_types::{FlatnessVerdict, Heartbeat, StripState, services};

/// Latest heartbeat per role and the latest verdict.
pub struct GroupStatus {
    heartbeats: Consumer<Heartbeat>,
    verdicts: Consumer<FlatnessVerdict>,
    latest: BTreeMap<String, Heartbeat>,
    verdict: Option<FlatnessVerdict>,
    verdicts_seen: u64,
    last_scans: Option<(u64, u64)>,
    scan_rate_hz: f64,
}

impl GroupStatus {
    pub fn new(ipc: &Ipc) -> Result<Self, IpcError> {
        Ok(Self {
            heartbeats: ipc.consumer(services::HEARTBEAT)?,
            verdicts: ipc.consumer(services::FLATNESS)?,
            latest: BTreeMap::new(),
            verdict: None,
            verdicts_seen: 0,
            last_scans: None,
            scan_rate_hz: 0.0,
        })
    }

    /// Takes in everything queued.
    pub fn update(&mut self) {
        let latest = &mut self.latest;
        let _ = self.heartbeats.drain(|hb| {
            latest.insert(tilt3d_shared_types::name_str(&hb.role).to_string(), *hb);
        });
        let mut v = None;
        let mut n = 0;
        let _ = self.verdicts.drain(|x| {
            v = Some(*x);
            n += 1;
        });
        self.verdicts_seen += n;
        if v.is_some() {
            self.verdict = v;
        }
        if let Some(hb) = self.latest.get("scanner")
            && let Some(scans) = hb.counter("scans")
        {
            if let Some((t0, s0)) = self.last_scans
                && hb.stamp_ns > t0
            {
                self.scan_rate_hz = (scans.saturating_sub(s0)) as f64 / ((hb.stamp_ns - t0) as f64 * 1e-9);
            }
            self.last_scans = Some((hb.stamp_ns, scans));
        }
    }

    /// A counter of a role's latest heartbeat.
    pub fn counter(&self, role: &str, name: &str) -> Option<u64> {
        self.latest.get(role).and_then(|hb| hb.counter(name))
    }

    /// Every counter of a role's latest heartbeat (empty when it sent none).
    pub fn counters_of(&self, role: &str) -> BTreeMap<String, u64> {
        self.latest.get(role).map(|hb| hb.counters().map(|(n, v)| (n.to_string(), v)).collect()).unwrap_or_default()
    }

    pub fn verdicts_seen(&self) -> u64 {
        self.verdicts_seen
    }

    pub fn roles(&self) -> impl Iterator<Item = &str> {
        self.latest.keys().map(String::as_str)
    }

    /// The status line.
    pub fn line(&self, elapsed_s: f64, restarts: u32) -> String {
        let cells = self.counter("mapper", "cells").unwrap_or(0);
        let obstacles = self.counter("mapper", "obstacle_cells").unwrap_or(0);
        let p99_us = self.counter("mapper", "latency_p99_us");
        let strip = match self.verdict.and_then(|v| StripState::from_u8(v.state)) {
            Some(StripState::Free) => "FREE",
            Some(StripState::Obstacle) => "OBSTACLE",
            Some(StripState::Unknown) | None => "unknown",
        };
        let lat = p99_us.map(|us| format!("{:.2} ms", us as f64 / 1000.0)).unwrap_or_else(|| "-".into());
        format!(
            "t={elapsed_s:6.1}s | scans {:5.1} Hz | map {cells} cells, {obstacles} obstacle | strip {strip} | latency p99 {lat} | restarts {restarts}",
            self.scan_rate_hz
        )
    }
}
