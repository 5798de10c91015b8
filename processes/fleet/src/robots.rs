//! Which robots are heard from: live, silent, back, restarted. Pure: times
//! come in as arguments, so the rules are tested without a network.

use serde::Serialize;
use tilt3d_common::stats::LatencyHistogram;

/// What a robot is doing, as the fleet sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum RobotState {
    /// Configured, never heard from.
    Unseen,
    /// Tiles arrive.
    Live,
    /// No tile for `silent_after_s`; its map stays as last seen.
    Silent,
}

/// A change worth telling the operator about.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RobotEvent {
    /// First tile from this robot.
    Joined,
    /// Tiles again after silence.
    Back,
    /// No tile for the configured time.
    Silent,
    /// Its tile sequence started over: the robot's mapper restarted.
    Restarted { last_seq: u64, seq: u64 },
}

/// One robot's record.
#[derive(Debug, Clone, Serialize)]
pub struct RobotStatus {
    pub id: String,
    pub state: RobotState,
    /// Tiles merged.
    pub tiles: u64,
    /// Tiles whose sequence number skipped (lost on the way or held back by
    /// the bridge's rate limit: the bridge forwards the newest).
    pub seq_skipped: u64,
    pub restarts: u64,
    /// Seconds since the server started, of the last tile.
    pub last_tile_s: Option<f64>,
    pub last_seq: Option<u64>,
    /// The robot's last position in the site frame: x_m, y_m, heading_deg.
    pub site_pose: Option<[f64; 3]>,
    /// Mapper publish → merged here, µs: p50, p99, max, count (refreshed
    /// once a second). Both stamps are CLOCK_MONOTONIC, so only recorded
    /// for robots on the server's own host (`--same-host`); 0 otherwise.
    pub tile_latency_us: [u64; 4],
    #[serde(skip)]
    latency: LatencyHistogram,
}

/// All robots, with the history of their state changes.
#[derive(Debug, Clone, Serialize)]
pub struct RobotTracker {
    pub robots: Vec<RobotStatus>,
    /// (seconds since start, robot, event), oldest first; bounded.
    pub history: Vec<(f64, String, RobotEvent)>,
    #[serde(skip)]
    silent_after_s: f64,
}

/// Most history entries kept (the oldest are dropped beyond).
pub const HISTORY_MAX: usize = 10_000;

impl RobotTracker {
    pub fn new<'a>(ids: impl IntoIterator<Item = &'a str>, silent_after_s: f64) -> Self {
        let robots = ids
            .into_iter()
            .map(|id| RobotStatus {
                id: id.to_string(),
                state: RobotState::Unseen,
                tiles: 0,
                seq_skipped: 0,
                restarts: 0,
                last_tile_s: None,
                last_seq: None,
                site_pose: None,
                tile_latency_us: [0; 4],
                latency: LatencyHistogram::new(),
            })
            .collect();
        Self { robots, history: Vec::new(), silent_after_s }
    }

    fn record(&mut self, now_s: f64, id: &str, e: RobotEvent) {
        tracing::info!(robot = id, event = ?e, "fleet");
        if self.history.len() >= HISTORY_MAX {
            self.history.remove(0);
        }
        self.history.push((now_s, id.to_string(), e));
    }

    /// A tile with sequence `seq` from robot `index` at `now_s`, `latency_ns`
    /// after its mapper published it (when both clocks are this host's).
    pub fn tile(&mut self, index: usize, seq: u64, now_s: f64, site_pose: [f64; 3], latency_ns: Option<u64>) {
        let Some(r) = self.robots.get_mut(index) else { return };
        if let Some(ns) = latency_ns {
            r.latency.record_ns(ns);
        }
        let mut events = Vec::new();
        match r.state {
            RobotState::Unseen => events.push(RobotEvent::Joined),
            RobotState::Silent => events.push(RobotEvent::Back),
            RobotState::Live => {}
        }
        if let Some(last) = r.last_seq {
            if seq <= last {
                r.restarts += 1;
                events.push(RobotEvent::Restarted { last_seq: last, seq });
            } else {
                r.seq_skipped += seq - last - 1;
            }
        }
        r.state = RobotState::Live;
        r.tiles += 1;
        r.last_tile_s = Some(now_s);
        r.last_seq = Some(seq);
        r.site_pose = Some(site_pose);
        let id = r.id.clone();
        for e in events {
            self.record(now_s, &id, e);
        }
    }

    /// Marks robots silent that sent nothing for `silent_after_s`.
    pub fn check(&mut self, now_s: f64) {
        let mut gone = Vec::new();
        for r in &mut self.robots {
            let h = &r.latency;
            r.tile_latency_us = [h.percentile_us(50.0), h.percentile_us(99.0), h.max_us(), h.count()];
            if r.state == RobotState::Live && r.last_tile_s.is_some_and(|t| now_s - t >= self.silent_after_s) {
                r.state = RobotState::Silent;
                gone.push(r.id.clone());
            }
        }
        for id in gone {
            self.record(now_s, &id, RobotEvent::Silent);
        }
    }

    pub fn index_of(&self, id: &str) -> Option<usize> {
        self.robots.iter().position(|r| r.id == id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn events(t: &RobotTracker, id: &str) -> Vec<RobotEvent> {
        t.history.iter().filter(|(_, r, _)| r == id).map(|(_, _, e)| e.clone()).collect()
    }

    #[test]
    fn a_robot_joins_falls_silent_comes_back_and_restarts() {
        let mut t = RobotTracker::new(["a", "b"], 2.0);
        t.tile(0, 10, 0.0, [0.0; 3], Some(1_000_000));
        t.tile(0, 15, 0.5, [0.0; 3], Some(3_000_000));
        t.check(2.4);
        assert_eq!(t.robots[0].state, RobotState::Live, "2.0 s have not passed since 0.5 s");
        t.check(2.5);
        assert_eq!(t.robots[0].state, RobotState::Silent);
        assert_eq!(t.robots[1].state, RobotState::Unseen, "never heard from is not silent");
        t.tile(0, 40, 6.0, [1.0, 2.0, 3.0], None);
        t.tile(0, 2, 6.2, [1.0, 2.0, 3.0], None);
        assert_eq!(
            events(&t, "a"),
            vec![
                RobotEvent::Joined,
                RobotEvent::Silent,
                RobotEvent::Back,
                RobotEvent::Restarted { last_seq: 40, seq: 2 }
            ]
        );
        let a = &t.robots[0];
        assert_eq!((a.tiles, a.restarts, a.seq_skipped), (4, 1, 4 + 24));
        assert_eq!(a.site_pose, Some([1.0, 2.0, 3.0]));
        t.check(6.3);
        let [p50, _, max, n] = t.robots[0].tile_latency_us;
        assert_eq!(n, 2, "two tiles had a same-host latency");
        assert!((900..=1_100).contains(&p50) && (2_900..=3_100).contains(&max), "{p50} {max}");
        assert!(events(&t, "b").is_empty());
    }
}
