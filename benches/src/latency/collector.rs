//! Per-stage latencies of the running group, computed from the stamps the
//! wire types carry (all CLOCK_MONOTONIC, one clock for the whole group):
//! pure, so every rule here is unit-tested without IPC.
//!
//! Stages:
//! - scanner: `host_receive_stamp_ns` (last telegram byte in) →
//!   `publish_stamp_ns` of each ScanPacket;
//! - iceoryx2 hop: a message's publish stamp → this bench's subscriber woken
//!   (for scans, tiles and verdicts);
//! - mapper: the scan that let the DAF judge a scan arrives → the tile (and
//!   verdict) built from it is published. The DAF needs scan i+1 to judge
//!   scan i (docs/system.md §7), so a tile carries scan i's receive stamp
//!   (`GridTile::scan_receive_stamp_ns`) but cannot be made before scan i+1
//!   arrived; that deliberate one-scan delay is reported on its own
//!   (`daf_delay`) and the mapper's own time is measured from scan i+1;
//! - the 40 ms cycle (docs/system.md §1): in query mode the period between
//!   successive requests (`ScanPacket::request_stamp_ns`) and its deviation
//!   from the configured cycle; a cycle's deadline is its next request: a
//!   deadline is missed when the query loop slipped (period > cycle +
//!   tolerance), when the tile the mapper made on receiving the cycle's scan
//!   was published after the next request was due, or when a scan was
//!   lost. Without request stamps (streaming), receive stamps stand in.
//! - the reply wait: request → last byte of its scan (the mirror and the
//!   wire, not our code: reported, never a stage of ours).

use serde::Serialize;
use tilt3d_common::stats::LatencyHistogram;
use tilt3d_shared_types::{FlatnessVerdict, GridTile, ScanPacket};

use crate::stats::StageSummary;

/// Scans remembered for the mapper's DAF look-up: > 1 s at 25 Hz.
const RECENT_SCANS: usize = 64;
/// Missed deadlines whose time is kept (for the steal log); more are counted only.
const MISS_TIMES: usize = 4096;

/// Event counts of a run (not latencies).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Counts {
    /// Scans seen at all (including history and the warm-up).
    pub scans_seen: u64,
    /// Scans, tiles and verdicts recorded (published after the warm-up).
    pub scans: u64,
    pub tiles: u64,
    pub verdicts: u64,
    /// Cycles that missed their deadline: the loop slipped, the mapper's
    /// tile came after the next request, or the scan was lost (one per gap).
    pub missed_deadlines: u64,
    /// Of those, tiles published after their cycle's next request.
    pub late_tiles: u64,
    /// Scans missing from the sequence (CRC drops, timeouts).
    pub lost_scans: u64,
    /// The scanner's sequence went back: it was restarted.
    pub scanner_restarts: u64,
    /// Stamps that were zero or out of order (a stage that does not stamp).
    pub bad_stamps: u64,
    /// Tiles and verdicts whose next scan was unknown or later than their
    /// publication: measured from their own scan, no DAF delay recorded.
    pub without_daf_successor: u64,
    /// Shortest and longest recorded cycle period, ns (0 when none).
    pub period_min_ns: u64,
    pub period_max_ns: u64,
}

/// What a missed deadline was, as the stamps show it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MissKind {
    /// The request went out late though the reply before it had ended in
    /// time: the scanner process woke late.
    RequestLate,
    /// The reply before the request ended after the request was due: the
    /// device, the line or the driver's reads were late.
    ReplyLate,
    /// The mapper published the cycle's tile after the next request was due.
    TileLate,
    /// Scans missing from the sequence (dropped by the driver).
    ScanLost,
}

/// One missed deadline.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Miss {
    /// When it was detected (CLOCK_MONOTONIC ns).
    pub at_ns: u64,
    /// How much later than its deadline, ns (a lost scan: the cycles lost).
    pub late_ns: u64,
    pub kind: MissKind,
}

/// One stage in the report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Stage {
    pub name: &'static str,
    pub what: &'static str,
    #[serde(flatten)]
    pub summary: StageSummary,
}

/// Collects the stages from the messages the bench receives.
pub struct StageCollector {
    cycle_ns: u64,
    tolerance_ns: u64,
    record_from_ns: u64,
    scanner: LatencyHistogram,
    hop_scan: LatencyHistogram,
    hop_tile: LatencyHistogram,
    hop_verdict: LatencyHistogram,
    mapper_tile: LatencyHistogram,
    mapper_verdict: LatencyHistogram,
    daf_delay: LatencyHistogram,
    scan_to_tile: LatencyHistogram,
    cycle_period: LatencyHistogram,
    cycle_deviation: LatencyHistogram,
    reply_wait: LatencyHistogram,
    counts: Counts,
    /// (seq, receive stamp, cycle start: request stamp or receive stamp).
    recent: [(u64, u64, u64); RECENT_SCANS],
    recent_len: usize,
    recent_next: usize,
    /// (seq, cycle start, receive stamp) of the last scan.
    last_scan: Option<(u64, u64, u64)>,
    /// The missed deadlines, up to [`MISS_TIMES`].
    misses: Vec<Miss>,
    /// (publish stamp, latency) of the `mapper_tile` samples over
    /// [`TAIL_NS`], up to [`TAIL_SAMPLES`]: the tail the bench sets against
    /// the VM's steal time.
    tail: Vec<(u64, u64)>,
}

/// `mapper_tile` samples above this are the tail (the p99.9 budget).
pub const TAIL_NS: u64 = 1_000_000;
/// Tail samples kept (allocated up front).
pub const TAIL_SAMPLES: usize = 4096;

/// `later − earlier` when both are set and in order.
fn span(earlier: u64, later: u64) -> Option<u64> {
    (earlier > 0 && later >= earlier).then(|| later - earlier)
}

impl StageCollector {
    /// `record_from_ns`: messages stamped earlier (history, start-up) only
    /// feed the look-ups and the cycle's sequence tracking.
    pub fn new(cycle_ns: u64, tolerance_ns: u64, record_from_ns: u64) -> Self {
        Self {
            cycle_ns,
            tolerance_ns,
            record_from_ns,
            scanner: LatencyHistogram::new(),
            hop_scan: LatencyHistogram::new(),
            hop_tile: LatencyHistogram::new(),
            hop_verdict: LatencyHistogram::new(),
            mapper_tile: LatencyHistogram::new(),
            mapper_verdict: LatencyHistogram::new(),
            daf_delay: LatencyHistogram::new(),
            scan_to_tile: LatencyHistogram::new(),
            cycle_period: LatencyHistogram::new(),
            cycle_deviation: LatencyHistogram::new(),
            reply_wait: LatencyHistogram::new(),
            counts: Counts::default(),
            recent: [(0, 0, 0); RECENT_SCANS],
            recent_len: 0,
            recent_next: 0,
            last_scan: None,
            misses: Vec::with_capacity(MISS_TIMES),
            tail: Vec::with_capacity(TAIL_SAMPLES),
        }
    }

    /// (publish stamp, latency) of the `mapper_tile` samples over [`TAIL_NS`]
    /// (the first [`TAIL_SAMPLES`]).
    pub fn tail(&self) -> &[(u64, u64)] {
        &self.tail
    }

    /// One missed deadline, detected at `at_ns`.
    fn missed(&mut self, at_ns: u64, late_ns: u64, kind: MissKind) {
        self.counts.missed_deadlines += 1;
        if self.misses.len() < MISS_TIMES {
            self.misses.push(Miss { at_ns, late_ns, kind });
        }
    }

    /// The missed deadlines, in order (the first [`MISS_TIMES`]).
    pub fn misses(&self) -> &[Miss] {
        &self.misses
    }

    pub fn counts(&self) -> Counts {
        self.counts
    }

    /// The receive stamp of scan `seq`, if it is among the recent ones.
    pub fn scan_receive_ns(&self, seq: u64) -> Option<u64> {
        self.recent_of(seq).map(|(r, _)| r)
    }

    /// (receive stamp, cycle start) of scan `seq`, if it is among the recent ones.
    fn recent_of(&self, seq: u64) -> Option<(u64, u64)> {
        self.recent[..self.recent_len].iter().find(|(s, _, _)| *s == seq).map(|&(_, r, c)| (r, c))
    }

    /// One ScanPacket; `wake_ns` is when the bench's subscriber was woken.
    pub fn on_scan(&mut self, p: &ScanPacket, wake_ns: u64) {
        self.counts.scans_seen += 1;
        let recv = p.host_receive_stamp_ns;
        let cycle_start = p.request_stamp_ns().unwrap_or(recv);
        self.recent[self.recent_next] = (p.seq, recv, cycle_start);
        self.recent_next = (self.recent_next + 1) % RECENT_SCANS;
        self.recent_len = (self.recent_len + 1).min(RECENT_SCANS);

        let recording = recv >= self.record_from_ns && recv > 0;
        // Where this scan stands in the sequence: the next one, after a gap,
        // a replay of the last one, or a restarted scanner.
        let step = self.last_scan.map(|(last_seq, last_start, last_recv)| {
            (p.seq.cmp(&last_seq), p.seq.saturating_sub(last_seq), last_start, last_recv)
        });
        match step {
            Some((std::cmp::Ordering::Equal, ..)) => return, // history replayed on reconnect
            Some((std::cmp::Ordering::Less, ..)) => self.counts.scanner_restarts += 1,
            Some((std::cmp::Ordering::Greater, 1, last_start, last_recv)) if recording => {
                self.record_period(last_start, last_recv, cycle_start)
            }
            Some((std::cmp::Ordering::Greater, gap, ..)) if recording && gap > 1 => {
                self.counts.lost_scans += gap - 1;
                self.missed(recv, (gap - 1) * self.cycle_ns, MissKind::ScanLost);
            }
            _ => {}
        }
        self.last_scan = Some((p.seq, cycle_start, recv));
        if !recording {
            return;
        }
        self.counts.scans += 1;
        if let Some(request) = p.request_stamp_ns() {
            self.reply_wait.record_ns(recv - request);
        }
        match span(recv, p.publish_stamp_ns) {
            Some(d) => self.scanner.record_ns(d),
            None => self.counts.bad_stamps += 1,
        }
        match span(p.publish_stamp_ns, wake_ns) {
            Some(d) => self.hop_scan.record_ns(d),
            None => self.counts.bad_stamps += 1,
        }
    }

    /// The cycle from `last_start` (whose reply ended at `last_recv`) to `start`.
    fn record_period(&mut self, last_start: u64, last_recv: u64, start: u64) {
        let Some(period) = span(last_start, start) else {
            self.counts.bad_stamps += 1;
            return;
        };
        self.cycle_period.record_ns(period);
        self.cycle_deviation.record_ns(period.abs_diff(self.cycle_ns));
        if period > self.cycle_ns + self.tolerance_ns {
            // The request waits for the reply before it (query mode): a reply
            // that ended after the request was due delayed it.
            let kind = if last_recv > last_start + self.cycle_ns { MissKind::ReplyLate } else { MissKind::RequestLate };
            self.missed(start, period - self.cycle_ns, kind);
        }
        self.counts.period_min_ns = match self.counts.period_min_ns {
            0 => period,
            m => m.min(period),
        };
        self.counts.period_max_ns = self.counts.period_max_ns.max(period);
    }

    /// The mapper's own time and the DAF delay of an output published at
    /// `stamp_ns` that names scan `scan_seq` (received at `scan_receive_ns`).
    /// An output may name the scan it judged (then its successor, already
    /// received, is what let the DAF judge it) or, as `tilt3d-mapper` does,
    /// the scan whose arrival completed it (then the DAF delay is the period
    /// since its predecessor, the scan it mapped).
    fn mapper_span(&mut self, scan_seq: u64, scan_receive_ns: u64, stamp_ns: u64) -> Option<(u64, Option<u64>)> {
        if let Some(next) = self.scan_receive_ns(scan_seq + 1)
            && next >= scan_receive_ns
            && next <= stamp_ns
        {
            return Some((stamp_ns - next, span(scan_receive_ns, next).or(Some(0))));
        }
        let own = span(scan_receive_ns, stamp_ns)?;
        let daf =
            scan_seq.checked_sub(1).and_then(|p| self.scan_receive_ns(p)).and_then(|prev| span(prev, scan_receive_ns));
        if daf.is_none() {
            self.counts.without_daf_successor += 1;
        }
        Some((own, daf))
    }

    /// One GridTile.
    pub fn on_tile(&mut self, t: &GridTile, wake_ns: u64) {
        if t.stamp_ns < self.record_from_ns {
            return;
        }
        self.counts.tiles += 1;
        match span(t.stamp_ns, wake_ns) {
            Some(d) => self.hop_tile.record_ns(d),
            None => self.counts.bad_stamps += 1,
        }
        match span(t.scan_receive_stamp_ns, t.stamp_ns) {
            Some(d) => self.scan_to_tile.record_ns(d),
            None => self.counts.bad_stamps += 1,
        }
        match self.mapper_span(t.scan_seq, t.scan_receive_stamp_ns, t.stamp_ns) {
            Some((own, daf)) => {
                self.mapper_tile.record_ns(own);
                if own > TAIL_NS && self.tail.len() < TAIL_SAMPLES {
                    self.tail.push((t.stamp_ns, own));
                }
                if let Some(d) = daf {
                    self.daf_delay.record_ns(d);
                }
            }
            None => self.counts.bad_stamps += 1,
        }
        // The tile is the work of the cycle whose scan (i+1) let the DAF
        // judge scan i: it is due before that cycle's next request.
        if let Some((_, start)) = self.recent_of(t.scan_seq + 1)
            && t.stamp_ns > start + self.cycle_ns
        {
            self.counts.late_tiles += 1;
            self.missed(t.stamp_ns, t.stamp_ns - (start + self.cycle_ns), MissKind::TileLate);
        }
    }

    /// One FlatnessVerdict (the DAF delay is recorded from tiles only: one
    /// per scan).
    pub fn on_verdict(&mut self, v: &FlatnessVerdict, wake_ns: u64) {
        if v.stamp_ns < self.record_from_ns {
            return;
        }
        self.counts.verdicts += 1;
        match span(v.stamp_ns, wake_ns) {
            Some(d) => self.hop_verdict.record_ns(d),
            None => self.counts.bad_stamps += 1,
        }
        match self.mapper_span(v.scan_seq, v.scan_receive_stamp_ns, v.stamp_ns) {
            Some((own, _)) => self.mapper_verdict.record_ns(own),
            None => self.counts.bad_stamps += 1,
        }
    }

    /// Every stage with its percentiles, in pipeline order.
    pub fn stages(&self) -> Vec<Stage> {
        let s = |name, what, h: &LatencyHistogram| Stage { name, what, summary: StageSummary::from(h.summary()) };
        vec![
            s("scanner", "last telegram byte in -> ScanPacket published", &self.scanner),
            s("ipc_hop_scan", "ScanPacket published -> bench subscriber woken (864 B)", &self.hop_scan),
            s("mapper_tile", "scan i+1 received -> GridTile of scan i published (no DAF delay)", &self.mapper_tile),
            s("mapper_verdict", "scan i+1 received -> FlatnessVerdict of scan i published", &self.mapper_verdict),
            s("daf_delay", "scan i received -> scan i+1 received (the deliberate one-scan delay)", &self.daf_delay),
            s("scan_to_tile_total", "scan i received -> its GridTile published (all included)", &self.scan_to_tile),
            s("ipc_hop_tile", "GridTile published -> bench subscriber woken (29 KiB)", &self.hop_tile),
            s("ipc_hop_verdict", "FlatnessVerdict published -> bench subscriber woken", &self.hop_verdict),
            s(
                "cycle_period",
                "successive scan requests (query loop; receive stamps when streaming)",
                &self.cycle_period,
            ),
            s("cycle_jitter", "|period - configured cycle|", &self.cycle_deviation),
            s("reply_wait", "request -> last byte of its scan (mirror + wire, the device's time)", &self.reply_wait),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;
    const US: u64 = 1_000;
    const T0: u64 = 1_000 * MS;

    fn scan(seq: u64, recv: u64, publish: u64) -> ScanPacket {
        let mut p = ScanPacket::zeroed();
        p.seq = seq;
        p.host_receive_stamp_ns = recv;
        p.publish_stamp_ns = publish;
        p
    }

    fn tile(scan_seq: u64, scan_recv: u64, stamp: u64) -> Box<GridTile> {
        let mut t: Box<GridTile> = bytemuck::zeroed_box();
        t.scan_seq = scan_seq;
        t.scan_receive_stamp_ns = scan_recv;
        t.stamp_ns = stamp;
        t
    }

    fn summary<'a>(stages: &'a [Stage], name: &str) -> &'a StageSummary {
        &stages.iter().find(|s| s.name == name).unwrap().summary
    }

    #[test]
    fn scanner_hop_and_cycle_from_stamps() {
        let mut c = StageCollector::new(40 * MS, 5 * MS, T0);
        // 40 ms cycle; the scanner takes 300 µs; the hop 60 µs; scan 3 arrives 47 ms late (> 45).
        let recv = [T0, T0 + 40 * MS, T0 + 80 * MS, T0 + 127 * MS];
        for (i, &r) in recv.iter().enumerate() {
            c.on_scan(&scan(i as u64 + 1, r, r + 300 * US), r + 360 * US);
        }
        let st = c.stages();
        assert_eq!(summary(&st, "scanner").count, 4);
        assert_eq!(summary(&st, "scanner").p50_us, 300);
        assert_eq!(summary(&st, "ipc_hop_scan").max_us, 60);
        assert_eq!(summary(&st, "cycle_period").count, 3);
        assert_eq!(summary(&st, "cycle_jitter").max_us, 7_000);
        let n = c.counts();
        assert_eq!(n.missed_deadlines, 1);
        assert_eq!((n.period_min_ns, n.period_max_ns), (40 * MS, 47 * MS));
        assert_eq!(n.lost_scans, 0);
    }

    fn queried(seq: u64, request: u64, recv: u64) -> ScanPacket {
        let mut p = scan(seq, recv, recv + 100 * US);
        p.reply_wait_us = ((recv - request) / US) as u32;
        p
    }

    #[test]
    fn query_mode_cycle_is_the_request_period_and_late_tiles_miss_it() {
        let mut c = StageCollector::new(40 * MS, 5 * MS, T0);
        // Requests on the 40 ms grid; replies in the two mirror phases
        // (21 and 34 ms): receive periods 53 / 27 ms, yet no missed cycle.
        let mut recv = Vec::new();
        for i in 0..6u64 {
            let request = T0 + i * 40 * MS;
            let r = request + if i % 2 == 0 { 21 * MS } else { 34 * MS };
            recv.push(r);
            c.on_scan(&queried(i + 1, request, r), r + 200 * US);
        }
        assert_eq!(summary(&c.stages(), "cycle_period").max_us, 40_000);
        assert_eq!(summary(&c.stages(), "reply_wait").max_us, 34_000);
        assert_eq!(c.counts().missed_deadlines, 0);
        // Tile of scan 1 made on scan 2 (requested at T0 + 40): in time at
        // +78 ms, late at +81 ms (the next request was due at +80).
        c.on_tile(&tile(1, recv[0], T0 + 78 * MS), T0 + 78 * MS);
        assert_eq!(c.counts().missed_deadlines, 0);
        c.on_tile(&tile(2, recv[1], T0 + 121 * MS), T0 + 121 * MS);
        assert_eq!((c.counts().missed_deadlines, c.counts().late_tiles), (1, 1));
        assert_eq!(c.misses(), [Miss { at_ns: T0 + 121 * MS, late_ns: MS, kind: MissKind::TileLate }]);
    }

    #[test]
    fn a_slipped_cycle_is_named_by_which_side_was_late() {
        let mut c = StageCollector::new(40 * MS, 5 * MS, T0);
        // 1 → 2: the reply of 1 ended 34 ms in, yet request 2 went out 48 ms
        // after request 1: the request was late.
        c.on_scan(&queried(1, T0, T0 + 34 * MS), T0 + 34 * MS);
        // 2 → 3: the reply of 2 ended 47 ms after its request, past the
        // 40 ms when request 3 was due: the reply was late.
        c.on_scan(&queried(2, T0 + 48 * MS, T0 + 95 * MS), T0 + 95 * MS);
        c.on_scan(&queried(3, T0 + 96 * MS, T0 + 130 * MS), T0 + 130 * MS);
        let kinds: Vec<(MissKind, u64)> = c.misses().iter().map(|m| (m.kind, m.late_ns / MS)).collect();
        assert_eq!(kinds, [(MissKind::RequestLate, 8), (MissKind::ReplyLate, 8)]);
    }

    #[test]
    fn gaps_restarts_and_warmup() {
        let mut c = StageCollector::new(40 * MS, 5 * MS, T0);
        // before the warm-up ends: tracked, not recorded
        c.on_scan(&scan(1, T0 - 40 * MS, T0 - 39 * MS), T0 - 39 * MS);
        c.on_scan(&scan(2, T0, T0 + MS), T0 + MS);
        c.on_scan(&scan(2, T0, T0 + MS), T0 + 2 * MS); // history duplicate
        c.on_scan(&scan(5, T0 + 120 * MS, T0 + 121 * MS), T0 + 121 * MS); // 3, 4 lost
        c.on_scan(&scan(1, T0 + 160 * MS, T0 + 161 * MS), T0 + 161 * MS); // restarted
        let n = c.counts();
        assert_eq!(n.scans_seen, 5);
        assert_eq!(n.scans, 3, "warm-up scan and the duplicate are not recorded");
        assert_eq!(n.lost_scans, 2);
        assert_eq!(n.missed_deadlines, 1);
        assert_eq!(c.misses()[0].kind, MissKind::ScanLost);
        assert_eq!(c.misses()[0].late_ns, 80 * MS);
        assert_eq!(n.scanner_restarts, 1);
        // the period 1 → 2 straddles the warm-up start: recorded (2 was received after it)
        assert_eq!(summary(&c.stages(), "cycle_period").count, 1);
    }

    #[test]
    fn mapper_time_excludes_the_daf_delay() {
        let mut c = StageCollector::new(40 * MS, 5 * MS, T0);
        c.on_scan(&scan(10, T0, T0 + 300 * US), T0 + 400 * US);
        c.on_scan(&scan(11, T0 + 40 * MS, T0 + 40 * MS + 300 * US), T0 + 40 * MS + 400 * US);
        // tile of scan 10, published 2.5 ms after scan 11 arrived
        c.on_tile(&tile(10, T0, T0 + 42_500 * US), T0 + 42_600 * US);
        let st = c.stages();
        assert_eq!(summary(&st, "mapper_tile").p50_us, 2_500);
        assert_eq!(summary(&st, "daf_delay").p50_us, 40_000);
        assert!(summary(&st, "scan_to_tile_total").max_us >= 42_000);
        assert_eq!(summary(&st, "ipc_hop_tile").p50_us, 100);
        assert_eq!(c.counts().without_daf_successor, 0);
    }

    #[test]
    fn mapper_without_a_delay_is_measured_from_its_own_scan() {
        let mut c = StageCollector::new(40 * MS, 5 * MS, T0);
        c.on_scan(&scan(10, T0, T0 + 300 * US), T0 + 400 * US);
        // published 3 ms after its own scan, before scan 11 exists
        let mut v: FlatnessVerdict = bytemuck::Zeroable::zeroed();
        v.scan_seq = 10;
        v.scan_receive_stamp_ns = T0;
        v.stamp_ns = T0 + 3 * MS;
        c.on_verdict(&v, T0 + 3 * MS + 50 * US);
        let st = c.stages();
        assert_eq!(summary(&st, "mapper_verdict").p50_us, 3_000);
        assert_eq!(summary(&st, "daf_delay").count, 0);
        assert_eq!(c.counts().without_daf_successor, 1);
        assert_eq!(c.counts().verdicts, 1);
    }

    #[test]
    fn an_output_naming_the_arriving_scan_gets_the_period_since_its_predecessor() {
        let mut c = StageCollector::new(40 * MS, 5 * MS, T0);
        c.on_scan(&scan(10, T0, T0 + 300 * US), T0 + 400 * US);
        c.on_scan(&scan(11, T0 + 40 * MS, T0 + 40 * MS + 300 * US), T0 + 40 * MS + 400 * US);
        // tilt3d-mapper: the tile made on scan 11's arrival names scan 11.
        c.on_tile(&tile(11, T0 + 40 * MS, T0 + 41 * MS), T0 + 41 * MS);
        let st = c.stages();
        assert_eq!(summary(&st, "mapper_tile").p50_us, 1_000);
        assert_eq!(summary(&st, "daf_delay").p50_us, 40_000);
        assert_eq!(c.counts().without_daf_successor, 0);
    }

    #[test]
    fn zero_stamps_are_counted_not_recorded() {
        let mut c = StageCollector::new(40 * MS, 5 * MS, T0);
        c.on_scan(&scan(1, T0, 0), T0 + MS); // scanner that does not stamp its publication
        let st = c.stages();
        assert_eq!(summary(&st, "scanner").count, 0);
        assert_eq!(summary(&st, "ipc_hop_scan").count, 0);
        assert_eq!(c.counts().bad_stamps, 2);
    }

    #[test]
    fn recent_scans_forget_the_oldest() {
        let mut c = StageCollector::new(40 * MS, 5 * MS, 0);
        for s in 0..(RECENT_SCANS as u64 + 10) {
            c.on_scan(&scan(s, T0 + s * 40 * MS, T0 + s * 40 * MS + 1), T0 + s * 40 * MS + 2);
        }
        assert_eq!(c.scan_receive_ns(0), None);
        assert_eq!(c.scan_receive_ns(RECENT_SCANS as u64 + 9), Some(T0 + (RECENT_SCANS as u64 + 9) * 40 * MS));
    }
}
