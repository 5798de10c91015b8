//! When to ask for the next scan: the 40 ms query cycle, phase-locked to
//! the mirror.
//!
//! The LMS291 answers a request with the scan that completes next after it
//! (docs/lms2xx-protocol.md §4.4), and scans complete on a grid of `interlace`
//! mirror revolutions: 26.67 ms at 0.5° (docs/system.md §1). The host cycle of
//! 40 ms is not a multiple of that grid, so successive requests meet the
//! mirror at different phases and wait different times for their scan. A
//! request that lands just after a completion waits a whole grid period, and
//! with the 14.6 ms transfer its reply ends after the next request was due
//! (26.67 + 14.6 > 40 ms): the cycle slips and the scan rate drops below
//! 25 Hz.
//!
//! [`QuerySchedule`] keeps the requests on a fixed `cycle` grid but locks
//! that grid's phase to the completions the replies reveal: the request that
//! comes closest before a completion leads it by [`QuerySchedule::lead_ns`].
//! The lead splits the cycle's slack between two margins: a request later
//! than its completion by more than the lead waits a whole grid period
//! more, and the request that waits longest (lead + grid − smallest gap
//! between the visited phases) plus the reply's tail (transfer and response
//! latency) must end inside the cycle. Both margins meet the same kind of
//! delay: a request is late by one timer wake-up of this process, a reply
//! by the device's response and the read wake-ups along its transfer. The
//! reply keeps [`REPLY_SHARE_OF_SLACK`] (half) of the slack and the lead is
//! the rest, a split measured rather than argued: on the simulator (10-minute bench runs, this 2-vCPU VM) the
//! slips that remained came from either side, requests 3.3–5.4 ms late and
//! replies 6–13 ms late, and a 3 / 9 ms split slipped no less than the even
//! one (idle at SCHED_OTHER: 9 against 13 and 20; with the real-time
//! settings under a CPU hog: 3 against 0). At 40 ms / 26.67 ms the requests
//! alternate between two phases 13.33 ms apart; with the 14.6 ms transfer
//! the slack is 12 ms, the lead 6 ms, the requests wait 6 ms and 19.3 ms for
//! their scans, and the replies end 20.6 ms and 34 ms after their requests:
//! 6 ms of margin on either side. Every slip is logged with which side was
//! late.
//!
//! The lock corrects at most [`MAX_SLEW_NS`] per cycle, so one late reply
//! (a stamp delayed by load) cannot throw the phase; it re-aligns in one
//! step only at the start and after a slip (a reply that ended after the
//! next request was due), which it counts.

/// Share of the cycle's slack kept for a late reply; the rest is the lead,
/// the margin for a late request (see the module doc).
pub const REPLY_SHARE_OF_SLACK: f64 = 0.5;

/// Largest phase correction per cycle while locked.
pub const MAX_SLEW_NS: u64 = 500_000;

/// A completion observed later than the grid moves the grid by only this
/// fraction of the difference (see [`QuerySchedule::track_grid`]).
const LATE_GAIN: i128 = 32;

/// Requests ahead considered when finding the phases the cycle visits: the
/// visited phases of cycle / grid ratios in use (40 / 26.67 ms: 2 phases;
/// 40 / 13.33 ms: 1) repeat well within it.
const PHASES_CONSIDERED: u64 = 12;

/// The query cycle's clock. Pure: the driver feeds it times, it answers when
/// to send.
#[derive(Debug, Clone)]
pub struct QuerySchedule {
    cycle_ns: u64,
    grid_ns: u64,
    lead_ns: u64,
    next_request_ns: Option<u64>,
    /// A completion on the mirror grid (the last reply's last beam).
    completion_ns: Option<u64>,
    locked: bool,
    slips: u64,
}

impl QuerySchedule {
    /// A schedule for requests every `cycle_ns`, scans completing every
    /// `grid_ns` (interlace × one mirror revolution), a reply ending
    /// `reply_tail_ns` after its scan completed (response latency and
    /// transfer).
    pub fn new(cycle_ns: u64, grid_ns: u64, reply_tail_ns: u64) -> Self {
        let grid_ns = grid_ns.max(1);
        Self {
            cycle_ns,
            grid_ns,
            lead_ns: Self::lead_for(cycle_ns, grid_ns, reply_tail_ns),
            next_request_ns: None,
            completion_ns: None,
            locked: false,
            slips: 0,
        }
    }

    /// The lead: the request's share of the slack between the longest
    /// reply and the end of the cycle (the reply keeps
    /// [`REPLY_SHARE_OF_SLACK`]), at most half the smallest gap between the
    /// grid phases that requests every `cycle_ns` visit.
    fn lead_for(cycle_ns: u64, grid_ns: u64, reply_tail_ns: u64) -> u64 {
        let mut phases: Vec<u64> = (0..PHASES_CONSIDERED).map(|k| (k * cycle_ns) % grid_ns).collect();
        phases.sort_unstable();
        phases.dedup_by(|a, b| a.abs_diff(*b) < 1_000);
        let wrap = grid_ns - phases.last().copied().unwrap_or(0) + phases.first().copied().unwrap_or(0);
        let smallest_gap = phases.windows(2).map(|w| w[1] - w[0]).chain(std::iter::once(wrap)).min().unwrap_or(grid_ns);
        let longest_wait_beyond_lead = grid_ns.saturating_sub(smallest_gap.min(grid_ns) % grid_ns);
        let longest_wait_beyond_lead = if phases.len() == 1 { 0 } else { longest_wait_beyond_lead };
        let slack = cycle_ns.saturating_sub(longest_wait_beyond_lead + reply_tail_ns);
        let request_share = ((1.0 - REPLY_SHARE_OF_SLACK) * slack as f64) as u64;
        request_share.min(smallest_gap / 2).max(1)
    }

    /// The lead the lock keeps before the nearest completion.
    pub fn lead_ns(&self) -> u64 {
        self.lead_ns
    }

    /// Cycles that slipped: a reply ended after the next request was due.
    pub fn slips(&self) -> u64 {
        self.slips
    }

    /// Whether the cycle's phase is locked to the mirror.
    pub fn is_locked(&self) -> bool {
        self.locked
    }

    /// When to send the next request, given the time `now`: the planned
    /// time, or `now` at the start and after a slip (no burst to catch up).
    pub fn request_at(&self, now_ns: u64) -> u64 {
        match self.next_request_ns {
            Some(t) if t > now_ns => t,
            _ => now_ns,
        }
    }

    /// When the next request is planned, once one has been sent.
    pub fn next_request_ns(&self) -> Option<u64> {
        self.next_request_ns
    }

    /// The request went out at `sent_ns`.
    pub fn sent(&mut self, sent_ns: u64) {
        self.next_request_ns = Some(sent_ns + self.cycle_ns);
    }

    /// A reply ended at `now_ns`; its scan's last beam was measured at
    /// `completion_ns` (a point of the mirror grid), and its request went
    /// out at `request_ns`. Re-aims the next request.
    pub fn completed(&mut self, completion_ns: u64, request_ns: u64, now_ns: u64) {
        // An earlier grid is evidence, not noise (see `track_grid`): follow
        // it in one step rather than by the slew limit.
        let (anchor, trusted_jump) = self.track_grid(completion_ns, request_ns);
        let Some(next) = self.next_request_ns else { return };
        if next <= now_ns {
            // The reply overran its cycle: re-align from now in one step.
            if self.locked {
                self.slips += 1;
            }
            self.locked = false;
        }
        let base = next.max(now_ns);
        // Shifting the requests later by s shortens every wait by s.
        let wait = self.smallest_wait_ns(base, anchor);
        let error = wait as i64 - self.lead_ns as i64;
        let shift = if self.locked && !trusted_jump {
            error.clamp(-(MAX_SLEW_NS as i64), MAX_SLEW_NS as i64)
        } else if self.locked || error >= 0 {
            error
        } else {
            // Never earlier than planned when aligning: go one grid later.
            error + self.grid_ns as i64
        };
        self.next_request_ns = Some(base.saturating_add_signed(shift));
        self.locked = true;
    }

    /// Updates the estimate of the completion grid with one observed
    /// completion and returns it, and whether it moved earlier by more than
    /// the slew limit. Every delay on the way (the device's own scheduling,
    /// the pty, this process waking) makes a reply look *later* than its scan
    /// completed, never earlier: so the grid follows an earlier observation
    /// at once and a later one only by 1/[`LATE_GAIN`] (a lower envelope that
    /// still tracks a real clock drift).
    ///
    /// The observation is compared with the completion its request should
    /// have met (the first on the grid after `request_ns`), not with the
    /// grid modulo its period: a reply read more than half a grid late would
    /// otherwise pass for an earlier grid and throw the phase (seen once in a
    /// 10-minute bench run: a reply read 90 ms late, then four slips while
    /// the lock crept back). A stamp later than half a grid is a delay, never
    /// drift, and moves nothing; a stamp before its own request is not a
    /// completion at all.
    fn track_grid(&mut self, observed_ns: u64, request_ns: u64) -> (u64, bool) {
        let (anchor, jumped_earlier) = match self.completion_ns {
            None => (observed_ns, false),
            Some(a) => {
                let expected = request_ns as i128 + self.wait_on_grid_ns(request_ns, a) as i128;
                let e = observed_ns as i128 - expected;
                if observed_ns <= request_ns || e > self.grid_ns as i128 / 2 {
                    (a, false)
                } else if e < 0 {
                    (observed_ns, e < -(MAX_SLEW_NS as i128))
                } else {
                    ((expected + e / LATE_GAIN) as u64, false)
                }
            }
        };
        self.completion_ns = Some(anchor);
        (anchor, jumped_earlier)
    }

    /// Time from `request_ns` to the first point after it of the grid
    /// through `completion_ns`, in (0, grid].
    fn wait_on_grid_ns(&self, request_ns: u64, completion_ns: u64) -> u64 {
        let behind = (request_ns as i128 - completion_ns as i128).rem_euclid(self.grid_ns as i128) as u64;
        self.grid_ns - behind
    }

    /// The shortest wait for a scan among the requests `base + k · cycle`
    /// (k ≥ 0) on the grid through `completion_ns`.
    fn smallest_wait_ns(&self, base: u64, completion_ns: u64) -> u64 {
        (0..PHASES_CONSIDERED)
            .map(|k| self.wait_on_grid_ns(base + k * self.cycle_ns, completion_ns))
            .min()
            .unwrap_or(self.grid_ns)
    }

    /// For tests and logs: how long the request at `request_ns` waits for
    /// its scan on the grid through the last completion.
    pub fn wait_for_scan_ns(&self, request_ns: u64) -> Option<u64> {
        Some(self.wait_on_grid_ns(request_ns, self.completion_ns?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tilt3d_shared_types::LMS_REVOLUTION_NS;

    const CYCLE: u64 = 40_000_000;
    const GRID: u64 = 2 * LMS_REVOLUTION_NS;
    /// 732 bytes at 500 kbaud (docs/system.md §1).
    const TRANSFER: u64 = 14_640_000;

    /// The virtual device's rule: the reply is the next completion after the
    /// request, then its transfer.
    fn reply(request: u64, epoch: u64) -> (u64, u64) {
        let behind = (request - epoch) % GRID;
        let completion = request + (GRID - behind);
        (completion, completion + TRANSFER)
    }

    fn run(start: u64, epoch: u64, cycles: usize, stamp_jitter: impl Fn(usize) -> i64) -> (QuerySchedule, Vec<u64>) {
        let mut s = QuerySchedule::new(CYCLE, GRID, TRANSFER);
        let mut now = start;
        let mut sent = Vec::new();
        for i in 0..cycles {
            let t = s.request_at(now);
            s.sent(t);
            sent.push(t);
            let (completion, end) = reply(t, epoch);
            now = end;
            s.completed(completion.saturating_add_signed(stamp_jitter(i)), t, now);
        }
        (s, sent)
    }

    #[test]
    fn lead_splits_the_slack_between_request_and_reply() {
        // 40 mod 26.67 = 13.33 ms: two phases, 13.33 ms apart; the longer
        // wait is lead + 13.33 ms, its reply ends 14.64 ms later.
        let s = QuerySchedule::new(CYCLE, GRID, TRANSFER);
        let slack = CYCLE - GRID / 2 - TRANSFER;
        let want = ((1.0 - REPLY_SHARE_OF_SLACK) * slack as f64) as u64;
        assert!(s.lead_ns().abs_diff(want) < 10_000, "{} vs {want}", s.lead_ns());
        // The longest reply keeps its share of the slack before the cycle ends.
        let longest_reply = s.lead_ns() + GRID / 2 + TRANSFER;
        let reply_margin = (REPLY_SHARE_OF_SLACK * slack as f64) as u64;
        assert!((CYCLE - longest_reply).abs_diff(reply_margin) < 30_000);
        // A longer tail (3 ms response latency) leaves less; never more
        // than half the gap between the phases.
        assert!(QuerySchedule::new(CYCLE, GRID, TRANSFER + 3_000_000).lead_ns() < s.lead_ns());
        assert!(QuerySchedule::new(CYCLE, GRID, 0).lead_ns() <= GRID / 4 + 1);
    }

    #[test]
    fn a_naive_cycle_slips_where_the_locked_one_holds_25_hz() {
        // Worst start: the first request just after a completion.
        let epoch = 1_000_000_000;
        let start = epoch + 100_000;
        // Naive: every 40 ms, restarting after an overrun.
        let mut naive_next = start;
        let mut naive_overruns = 0;
        for _ in 0..100 {
            let (_, end) = reply(naive_next, epoch);
            if end > naive_next + CYCLE {
                naive_overruns += 1;
                naive_next = end;
            } else {
                naive_next += CYCLE;
            }
        }
        assert!(naive_overruns > 0, "the naive cycle should slip from this start");

        let (s, sent) = run(start, epoch, 250, |_| 0);
        // After the first alignment every period is the cycle (to the ns
        // the lock trims where 1.5 grids is not exactly 40 ms) and every
        // reply ends inside its cycle.
        for w in sent[2..].windows(2) {
            assert!((w[1] - w[0]).abs_diff(CYCLE) < 1_000, "period {} ns", w[1] - w[0]);
        }
        for &t in &sent[2..] {
            let (_, end) = reply(t, epoch);
            assert!(end - t < CYCLE - 5_000_000, "reply {} ms after its request", (end - t) as f64 * 1e-6);
        }
        assert_eq!(s.slips(), 0);
        assert!(s.is_locked());
        let rate = (sent.len() - 1) as f64 / ((sent[sent.len() - 1] - sent[0]) as f64 * 1e-9);
        assert!((rate - 25.0).abs() < 0.05, "{rate} Hz");
    }

    #[test]
    fn stamp_jitter_of_a_few_ms_neither_slips_nor_drifts() {
        let epoch = 3_000_000_000;
        // ±3 ms of stamp error, alternating and occasionally large.
        let (s, sent) = run(epoch + 5_000_000, epoch, 500, |i| match i % 7 {
            0 => 3_000_000,
            3 => -3_000_000,
            _ => (i as i64 % 3 - 1) * 400_000,
        });
        assert_eq!(s.slips(), 0);
        for &t in &sent[5..] {
            let (_, end) = reply(t, epoch);
            assert!(end - t < CYCLE, "slipped: reply {} ms after request", (end - t) as f64 * 1e-6);
            let wait = s.wait_for_scan_ns(t).unwrap_or(0);
            assert!(wait > 0);
        }
    }

    #[test]
    fn one_sided_delays_larger_than_the_lead_neither_slip_nor_drift() {
        // Replies read late by up to 8 ms (> the 6 ms lead), never early: a
        // lock on the raw stamps would creep late and start missing scans.
        let epoch = 4_000_000_000;
        let (s, sent) = run(epoch + 2_000_000, epoch, 800, |i| match i % 5 {
            0 => 8_000_000,
            2 => 3_000_000,
            _ => (i as i64 % 4) * 500_000,
        });
        assert_eq!(s.slips(), 0);
        for &t in &sent[5..] {
            let (_, end) = reply(t, epoch);
            assert!(end - t < CYCLE - 4_000_000, "reply {} ms after request", (end - t) as f64 * 1e-6);
        }
    }

    /// Runs `cycles` cycles in which the reply of cycle `i` is read late by
    /// `delay(i, wait)` (its stamp and its end alike; `wait` is how long the
    /// request waited for its scan), and returns the slips.
    fn slips_with_delays(start: u64, epoch: u64, cycles: usize, delay: impl Fn(usize, u64) -> u64) -> u64 {
        let mut s = QuerySchedule::new(CYCLE, GRID, TRANSFER);
        let mut now = start;
        for i in 0..cycles {
            let t = s.request_at(now);
            s.sent(t);
            let (c, end) = reply(t, epoch);
            let d = delay(i, c - t);
            now = end + d;
            s.completed(c + d, t, now);
        }
        s.slips()
    }

    #[test]
    fn one_stalled_reply_costs_one_slip_not_a_run_of_them() {
        // Seen on the VM: one reply read ~90 ms late. Its stamp, taken modulo
        // the grid, looks like an earlier grid; trusted, it threw the phase and
        // the next four cycles slipped too.
        let epoch = 5_000_000_000;
        for stall_ms in [60, 75, 90, 100, 110] {
            let slips =
                slips_with_delays(
                    epoch + 1_000_000,
                    epoch,
                    300,
                    |i, _| {
                        if i == 100 { stall_ms * 1_000_000 } else { 0 }
                    },
                );
            assert_eq!(slips, 1, "a {stall_ms} ms stall");
        }
    }

    #[test]
    fn a_short_wait_read_late_by_half_a_grid_does_not_slip() {
        // A request that waited the lead for its scan, read 14–19 ms late: the
        // reply still ends inside the cycle, and its stamp (late by more than
        // half a grid) must not pass for an earlier grid.
        let epoch = 6_000_000_000;
        for late_ms in 1..=19 {
            let slips = slips_with_delays(epoch + 1_000_000, epoch, 300, |i, wait| {
                if i >= 100 && i % 10 == 0 && wait < GRID / 2 { late_ms * 1_000_000 } else { 0 }
            });
            assert_eq!(slips, 0, "short waits read {late_ms} ms late");
        }
    }

    #[test]
    fn a_late_reply_counts_one_slip_and_realigns() {
        let epoch = 2_000_000_000;
        let mut s = QuerySchedule::new(CYCLE, GRID, TRANSFER);
        let mut now = epoch + 1_000_000;
        for _ in 0..10 {
            let t = s.request_at(now);
            s.sent(t);
            let (c, end) = reply(t, epoch);
            now = end;
            s.completed(c, t, now);
        }
        // The process was descheduled for 100 ms before the next request.
        now += 100_000_000;
        let t = s.request_at(now);
        assert_eq!(t, now, "after an overrun the request goes out at once");
        s.sent(t);
        let (c, end) = reply(t, epoch);
        s.completed(c, t, end + 45_000_000); // and its reply was read late
        assert_eq!(s.slips(), 1);
        now = end + 45_000_000;
        for _ in 0..10 {
            let t = s.request_at(now);
            s.sent(t);
            let (c, end) = reply(t, epoch);
            assert!(end - t < CYCLE);
            now = end;
            s.completed(c, t, now);
        }
        assert_eq!(s.slips(), 1);
    }
}
