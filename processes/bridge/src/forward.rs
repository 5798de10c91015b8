//! What the bridge forwards and what it drops, without IPC or network: rate
//! limits per key and the counters that record every drop.

use tilt3d_shared_types::NAME_BYTES;

/// At most one sample per `period_ns` on a schedule that does not drift: a
/// stream of 25 Hz samples limited to 5 Hz forwards every fifth, even when
/// each arrives a little early or late.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RateLimit {
    period_ns: u64,
    next_ns: Option<u64>,
}

impl RateLimit {
    /// `hz` ≤ 0 (or not finite) forwards nothing.
    pub fn new(hz: f64) -> Self {
        let period_ns = if hz.is_finite() && hz > 0.0 { (1e9 / hz).round().max(1.0) as u64 } else { u64::MAX };
        Self { period_ns, next_ns: None }
    }

    pub fn is_off(&self) -> bool {
        self.period_ns == u64::MAX
    }

    /// Whether a sample arriving at `now_ns` may go; if so, the next slot is booked.
    pub fn allow(&mut self, now_ns: u64) -> bool {
        if self.is_off() {
            return false;
        }
        match self.next_ns {
            Some(next) if now_ns < next => false,
            Some(next) => {
                // Keep the grid unless the stream paused for more than a
                // period: then restart it from this sample (no burst to catch up).
                let behind = now_ns - next;
                self.next_ns =
                    Some(if behind < self.period_ns { next + self.period_ns } else { now_ns + self.period_ns });
                true
            }
            None => {
                self.next_ns = Some(now_ns + self.period_ns);
                true
            }
        }
    }
}

impl RateLimit {
    /// As [`Self::allow`], but only once the opening is `grace_ns` old: a
    /// held sample gives the next fresh one that much time to go out in its
    /// place (the bridge uses one cycle), so the newest goes first.
    pub fn allow_after(&mut self, now_ns: u64, grace_ns: u64) -> bool {
        match self.next_ns {
            Some(next) if now_ns < next.saturating_add(grace_ns) => false,
            _ => self.allow(now_ns),
        }
    }
}

/// Most processes whose heartbeats are limited separately; the rest share
/// one limit (a group has 6–8 processes).
pub const HEARTBEAT_ROLES: usize = 16;

/// Heartbeats are limited per process (role), so that one chatty process
/// cannot starve the others' reports. Fixed capacity: no allocation.
#[derive(Debug, Clone)]
pub struct PerRoleLimit {
    hz: f64,
    roles: [([u8; NAME_BYTES], RateLimit); HEARTBEAT_ROLES],
    used: usize,
    shared: RateLimit,
}

impl PerRoleLimit {
    pub fn new(hz: f64) -> Self {
        Self {
            hz,
            roles: [([0; NAME_BYTES], RateLimit::new(hz)); HEARTBEAT_ROLES],
            used: 0,
            shared: RateLimit::new(hz),
        }
    }

    pub fn allow(&mut self, role: &[u8; NAME_BYTES], now_ns: u64) -> bool {
        if let Some((_, l)) = self.roles[..self.used].iter_mut().find(|(r, _)| r == role) {
            return l.allow(now_ns);
        }
        if self.used < HEARTBEAT_ROLES {
            self.roles[self.used] = (*role, RateLimit::new(self.hz));
            self.used += 1;
            return self.roles[self.used - 1].1.allow(now_ns);
        }
        self.shared.allow(now_ns)
    }
}

/// Latest-value limiting: a sample the rate limit holds back waits in one
/// slot, a newer one replaces it, and the slot goes out at the limit's next
/// opening. So a map tile or verdict stream limited to 5 Hz still delivers
/// the newest state, the last one of a run included, never a stale one.
/// The slot is allocated once (a tile is 30 kB), not per sample.
#[derive(Debug)]
pub struct LatestSlot<T: Copy> {
    slot: Box<T>,
    full: bool,
}

impl<T: Copy + bytemuck::Zeroable> Default for LatestSlot<T> {
    fn default() -> Self {
        Self { slot: Box::new(T::zeroed()), full: false }
    }
}

impl<T: Copy> LatestSlot<T> {
    /// Holds `v`; true when it replaced a held sample (which is then never sent).
    pub fn hold(&mut self, v: &T) -> bool {
        *self.slot = *v;
        std::mem::replace(&mut self.full, true)
    }

    /// Empties the slot (a newer sample went out); true when one was held.
    pub fn clear(&mut self) -> bool {
        std::mem::replace(&mut self.full, false)
    }

    pub fn is_full(&self) -> bool {
        self.full
    }

    /// The held sample, emptying the slot.
    pub fn take(&mut self) -> Option<&T> {
        self.clear().then_some(&*self.slot)
    }
}

/// Per-stream record of the bridge's work.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StreamCounters {
    /// Samples handed to Zenoh.
    pub forwarded: u64,
    /// Samples the rate limit kept from going out: superseded in the latest-value
    /// slot by a newer one (tiles, verdicts, poses, table, scans) or, for
    /// heartbeats, dropped.
    pub dropped_rate: u64,
    /// Samples Zenoh refused to take (the put failed).
    pub dropped_link: u64,
    /// Samples that could not become this output's message (a NaN pose for
    /// TF, an unknown range unit for a LaserScan).
    pub refused: u64,
    /// Payload bytes handed to Zenoh.
    pub bytes: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn a_25_hz_stream_limited_to_5_hz_forwards_every_fifth_despite_jitter() {
        let mut l = RateLimit::new(5.0);
        let mut s = 0x9e37_79b9_7f4a_7c15u64;
        let mut passed = 0;
        for i in 0..2500u64 {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            // ±3 ms of arrival jitter around the 40 ms cycle.
            let jitter = (s % (6 * MS)) as i64 - 3 * MS as i64;
            let t = (1_000 * MS + i * 40 * MS) as i64 + jitter;
            passed += u64::from(l.allow(t as u64));
        }
        // 100 s at 5 Hz: 500, within one per restart of the grid.
        assert!((495..=501).contains(&passed), "{passed}");
    }

    #[test]
    fn a_pause_restarts_the_schedule_without_a_burst() {
        let mut l = RateLimit::new(10.0);
        assert!(l.allow(0));
        assert!(!l.allow(50 * MS));
        assert!(l.allow(100 * MS));
        // Two seconds of silence, then samples every 10 ms: one now, the next 100 ms later.
        assert!(l.allow(2_100 * MS));
        assert!(!l.allow(2_110 * MS));
        assert!(!l.allow(2_190 * MS));
        assert!(l.allow(2_200 * MS));
    }

    #[test]
    fn a_held_sample_waits_a_grace_after_the_opening_then_goes() {
        let mut l = RateLimit::new(5.0);
        assert!(l.allow(0));
        // Opening at 200 ms: not for the held one before 240 ms …
        assert!(!l.allow_after(210 * MS, 40 * MS));
        // … while a fresh sample takes it at once.
        let mut fresh = l;
        assert!(fresh.allow(210 * MS));
        assert!(l.allow_after(240 * MS, 40 * MS));
        assert!(!l.allow_after(300 * MS, 40 * MS), "the slot is booked: next at 400 ms");
    }

    #[test]
    fn a_zero_rate_forwards_nothing() {
        for hz in [0.0, -1.0, f64::NAN] {
            let mut l = RateLimit::new(hz);
            assert!(l.is_off());
            assert!(!l.allow(0) && !l.allow(u64::MAX));
        }
    }

    #[test]
    fn the_latest_held_sample_goes_out_and_the_ones_it_replaced_are_counted() {
        let mut slot = LatestSlot::<u64>::default();
        assert_eq!(slot.take(), None);
        assert!(!slot.hold(&1), "the first held sample replaces nothing");
        assert!(slot.hold(&2));
        assert!(slot.hold(&3));
        assert_eq!(slot.take(), Some(&3));
        assert_eq!(slot.take(), None, "taken once");
        assert!(!slot.hold(&4));
        assert!(slot.clear(), "a newer sample went out directly: 4 was superseded");
        assert_eq!(slot.take(), None);
    }

    #[test]
    fn heartbeats_are_limited_per_role() {
        let mut l = PerRoleLimit::new(1.0);
        let name = |s: &str| tilt3d_shared_types::fixed_name(s);
        assert!(l.allow(&name("scanner"), 0));
        assert!(l.allow(&name("mapper"), 10 * MS), "another role has its own slot");
        assert!(!l.allow(&name("scanner"), 500 * MS));
        assert!(l.allow(&name("scanner"), 1_000 * MS));
        // Beyond the table's capacity the rest share one limit.
        for i in 0..HEARTBEAT_ROLES {
            l.allow(&name(&format!("role{i}")), 0);
        }
        assert!(l.allow(&name("late-a"), 5_000 * MS));
        assert!(!l.allow(&name("late-b"), 5_000 * MS));
    }
}
