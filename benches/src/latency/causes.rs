//! Why each missed deadline happened, named from what the run recorded
//! beside it: the VM's steal before it ([`super::system::StealLog`]), the
//! counters the group's heartbeats carried around it (the scanner driver's
//! CRC failures, short telegrams and timeouts; the virtual LMS291's host
//! overruns and its own late wake-ups), and what the stamps say was late
//! ([`MissKind`]). Pure: the rules are unit-tested here.
//!
//! The rules, first match wins:
//! 1. **host steal**: the VM lost at least as much CPU time in the second
//!    before the miss as the miss was late (the rule: the host, not
//!    us);
//! 2. **device overrun**: the virtual LMS291 lost bytes to a full host
//!    buffer around it;
//! 3. **crc**: the driver dropped a telegram around it (CRC, cut short, no
//!    reply in time);
//! 4. **simulator starved**: the device's own thread woke late around it
//!    (the stand-in for hardware, which a real LMS291 never is);
//! 5. **late wake-up**: none of those: one of our processes woke late (the
//!    kind says which side: the scanner's request, the driver's reads, the
//!    mapper's tile).

use std::collections::BTreeMap;

use serde::Serialize;

use super::collector::{Miss, MissKind};

/// Counters the rules read, by heartbeat role.
pub const WATCHED: [(&str, &str); 6] = [
    ("scanner", "crc_failures"),
    ("scanner", "short_telegrams"),
    ("scanner", "reply_timeouts"),
    ("scanner", "ack_timeouts"),
    ("sim", "lms_bytes_overrun"),
    ("sim", "lms_late_wakeups"),
];

/// The watched counters over the run, from the heartbeats.
#[derive(Debug, Default)]
pub struct CounterLog {
    /// (role, counter) → (heartbeat stamp, value), in stamp order.
    series: BTreeMap<(&'static str, &'static str), Vec<(u64, u64)>>,
}

impl CounterLog {
    /// One heartbeat of `role` stamped `stamp_ns`.
    pub fn record<'a>(&mut self, role: &str, stamp_ns: u64, counters: impl Iterator<Item = (&'a str, u64)>) {
        for (name, value) in counters {
            if let Some(&key) = WATCHED.iter().find(|(r, n)| *r == role && *n == name) {
                let s = self.series.entry(key).or_default();
                if s.last().is_none_or(|&(t, _)| t <= stamp_ns) {
                    s.push((stamp_ns, value));
                }
            }
        }
    }

    /// How much `role.name` rose over `[from_ns, to_ns]`: from the last
    /// heartbeat at or before `from_ns` (or the first one) to the first at
    /// or after `to_ns` (or the last one). 0 when nothing was recorded.
    pub fn increase(&self, role: &str, name: &str, from_ns: u64, to_ns: u64) -> u64 {
        let Some(s) = self.series.iter().find(|((r, n), _)| *r == role && *n == name).map(|(_, s)| s) else {
            return 0;
        };
        let (Some(first), Some(last)) = (s.first(), s.last()) else { return 0 };
        let before = s.iter().rev().find(|(t, _)| *t <= from_ns).unwrap_or(first);
        let after = s.iter().find(|(t, _)| *t >= to_ns).unwrap_or(last);
        after.1.saturating_sub(before.1)
    }
}

/// The cause a missed deadline is put down to (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MissCause {
    HostSteal,
    DeviceOverrun,
    Crc,
    SimulatorStarved,
    LateWakeup,
}

impl MissCause {
    pub const ALL: [MissCause; 5] =
        [Self::HostSteal, Self::DeviceOverrun, Self::Crc, Self::SimulatorStarved, Self::LateWakeup];

    pub fn label(self) -> &'static str {
        match self {
            Self::HostSteal => "host steal",
            Self::DeviceOverrun => "device overrun",
            Self::Crc => "crc",
            Self::SimulatorStarved => "simulator starved",
            Self::LateWakeup => "late wake-up",
        }
    }
}

/// One missed deadline with its cause, as the report lists it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NamedMiss {
    /// Seconds into the measurement.
    pub at_s: f64,
    pub kind: MissKind,
    pub late_ms: f64,
    /// VM steal in the second before it, ms (None: no steal log).
    pub steal_1s_before_ms: Option<f64>,
    pub cause: MissCause,
    /// What the cause rests on.
    pub evidence: String,
}

/// Names the cause of `miss`. `steal_ms`: the steal in the second before
/// it; `heartbeat_ns`: the heartbeat period (counters arrive up to one period
/// after what they count, so the window reaches one period past the miss).
pub fn name_miss(miss: &Miss, steal_ms: Option<f64>, log: &CounterLog, heartbeat_ns: u64) -> (MissCause, String) {
    const S: u64 = 1_000_000_000;
    let late_ms = miss.late_ns as f64 / 1e6;
    let (from, to) = (miss.at_ns.saturating_sub(S + heartbeat_ns), miss.at_ns + heartbeat_ns);
    let rose = |role: &str, name: &str| log.increase(role, name, from, to);
    if let Some(st) = steal_ms.filter(|&st| st >= late_ms) {
        return (MissCause::HostSteal, format!("{st:.0} ms stolen in the second before, {late_ms:.1} ms late"));
    }
    let overrun = rose("sim", "lms_bytes_overrun");
    if overrun > 0 {
        return (MissCause::DeviceOverrun, format!("{overrun} bytes lost to host overruns around it"));
    }
    let lost: Vec<String> = ["crc_failures", "short_telegrams", "reply_timeouts", "ack_timeouts"]
        .iter()
        .filter_map(|n| Some(rose("scanner", n)).filter(|&v| v > 0).map(|v| format!("{n} +{v}")))
        .collect();
    if !lost.is_empty() {
        return (MissCause::Crc, format!("telegrams lost around it: {}", lost.join(", ")));
    }
    let late_device = rose("sim", "lms_late_wakeups");
    if late_device > 0 {
        return (MissCause::SimulatorStarved, format!("the virtual LMS291 woke late {late_device} times around it"));
    }
    let who = match miss.kind {
        MissKind::RequestLate => "the scanner sent its request late",
        MissKind::ReplyLate => "the reply was read late, the device on time",
        MissKind::TileLate => "the mapper published its tile late",
        MissKind::ScanLost => "a scan went missing with no telegram counted lost",
    };
    let steal = steal_ms.map_or("no steal log".into(), |s| format!("{s:.0} ms steal before it"));
    (MissCause::LateWakeup, format!("{who} ({steal}, {late_ms:.1} ms late)"))
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;
    const S: u64 = 1_000_000_000;

    fn miss(at_ns: u64, late_ms: u64, kind: MissKind) -> Miss {
        Miss { at_ns, late_ns: late_ms * MS, kind }
    }

    fn log_with(role: &str, name: &str, values: &[(u64, u64)]) -> CounterLog {
        let mut log = CounterLog::default();
        for &(t, v) in values {
            log.record(role, t, [(name, v)].into_iter());
        }
        log
    }

    #[test]
    fn increase_is_taken_between_the_heartbeats_around_a_window() {
        let log = log_with("scanner", "crc_failures", &[(10 * S, 1), (11 * S, 1), (12 * S, 3), (13 * S, 3)]);
        assert_eq!(log.increase("scanner", "crc_failures", 11 * S, 12 * S), 2);
        assert_eq!(log.increase("scanner", "crc_failures", 12 * S, 13 * S), 0);
        // Before the first and after the last heartbeat: the ends stand in.
        assert_eq!(log.increase("scanner", "crc_failures", 0, 100 * S), 2);
        assert_eq!(log.increase("scanner", "noise_bytes", 0, 100 * S), 0, "not watched");
        // Counters of other roles are not watched under this one.
        let other = log_with("mapper", "crc_failures", &[(10 * S, 0), (12 * S, 5)]);
        assert_eq!(other.increase("mapper", "crc_failures", 0, 100 * S), 0);
    }

    #[test]
    fn steal_as_long_as_the_lateness_names_the_host() {
        let log = CounterLog::default();
        let m = miss(20 * S, 30, MissKind::RequestLate);
        assert_eq!(name_miss(&m, Some(60.0), &log, S).0, MissCause::HostSteal);
        // Less steal than lateness: not the host's.
        assert_eq!(name_miss(&m, Some(20.0), &log, S).0, MissCause::LateWakeup);
        assert_eq!(name_miss(&m, None, &log, S).0, MissCause::LateWakeup);
    }

    #[test]
    fn counters_rising_around_the_miss_name_it_in_order() {
        let m = miss(20 * S, 30, MissKind::ScanLost);
        let crc = log_with("scanner", "crc_failures", &[(19 * S, 0), (21 * S, 1)]);
        let (cause, why) = name_miss(&m, Some(0.0), &crc, S);
        assert_eq!(cause, MissCause::Crc);
        assert!(why.contains("crc_failures +1"), "{why}");
        // A CRC failure a minute earlier says nothing about this miss.
        let old = log_with("scanner", "crc_failures", &[(10 * S, 0), (11 * S, 1), (21 * S, 1)]);
        assert_eq!(name_miss(&m, Some(0.0), &old, S).0, MissCause::LateWakeup);
        // An overrun comes before the CRC failure it caused.
        let mut both = log_with("scanner", "crc_failures", &[(19 * S, 0), (21 * S, 1)]);
        both.record("sim", 19 * S, [("lms_bytes_overrun", 0)].into_iter());
        both.record("sim", 21 * S, [("lms_bytes_overrun", 40)].into_iter());
        assert_eq!(name_miss(&m, Some(0.0), &both, S).0, MissCause::DeviceOverrun);
        let starved = log_with("sim", "lms_late_wakeups", &[(19 * S, 2), (21 * S, 3)]);
        let m = miss(20 * S, 30, MissKind::ReplyLate);
        assert_eq!(name_miss(&m, Some(0.0), &starved, S).0, MissCause::SimulatorStarved);
    }
}
