//! The feeding rule that makes the map a function of the recorded data, not
//! of when samples happened to arrive: **before scan s is fed to
//! [`Mapper::process_scan`] (which maps the held scan s − 1, Eq. 10), the
//! histories hold exactly the turntable and pose samples stamped at or
//! before `s.last_beam_stamp_ns`, pushed in their stream order.**
//!
//! Why that bound: scan s − 1's beams all lie before scan s's first beam,
//! so every beam has its state pair once samples up to `s.last_beam_stamp_ns`
//! are in (≥ 26 ms past the last beam: ≥ 2 pose samples at 100 Hz); and
//! the scanner publishes scan s ~15 ms after its last beam, so in the live
//! group those samples have been published by the time the scan arrives.
//!
//! The live mapper queues the samples it receives in a [`StateGate`] and
//! releases them by the rule; `tilt3d-replay` queues a recording's samples
//! in the same gate. The gate counts the two ways a live run can still
//! depart from the rule, so a replay knows whether exact reproduction is to
//! be expected: a sample that arrived after a scan whose bound covers it
//! ([`GateCounters::late_samples`]), and a scan fed while the histories
//! already held samples past its bound ([`GateCounters::early_release_scans`]:
//! released by a full queue, after seconds without scans).

use std::collections::VecDeque;

use tilt3d_shared_types::{FlatnessVerdict, GridTile, PoseStamped, ScanPacket, TurntableState};

use crate::history::Sample;
use crate::pipeline::{Mapper, ScanReport};

/// Samples queued per stream by default: 5 s of turntable states at 200 Hz.
pub const DEFAULT_QUEUE_SAMPLES: usize = 1024;

/// How often a run departed from the feeding rule.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GateCounters {
    /// Samples stamped at or before the bound of a scan already fed.
    pub late_samples: u64,
    /// Of those, the ones the scan mapped at that feed may have needed: its
    /// stream had then nothing newer than that scan's last beam, so its last
    /// beams (and the cut pose) were looked up without them. Only these can
    /// make the live map differ from a replay.
    pub late_samples_needed: u64,
    /// Scans fed while the histories held samples stamped past their bound.
    pub early_release_scans: u64,
    /// Samples released early because their queue was full.
    pub queue_overflows: u64,
}

/// One stream's queue and the newest stamp released from it.
#[derive(Debug)]
struct Stream<T> {
    queue: VecDeque<T>,
    released_ns: u64,
}

impl<T: Sample> Stream<T> {
    fn new(capacity: usize) -> Self {
        Self { queue: VecDeque::with_capacity(capacity), released_ns: 0 }
    }

    /// Queues `s`, counting it late if the bound applied last covers it;
    /// returns the oldest sample when the queue was full (to release now).
    fn queue(&mut self, s: &T, capacity: usize, bound_ns: u64, mapped_ns: u64, c: &mut GateCounters) -> Option<T> {
        if bound_ns > 0 && s.stamp_ns() <= bound_ns {
            c.late_samples += 1;
            c.late_samples_needed += u64::from(self.released_ns < mapped_ns);
        }
        let overflow = if self.queue.len() >= capacity { self.queue.pop_front() } else { None };
        if let Some(old) = &overflow {
            c.queue_overflows += 1;
            self.released_ns = self.released_ns.max(old.stamp_ns());
        }
        self.queue.push_back(*s);
        overflow
    }

    /// The next queued sample stamped at or before `bound_ns`, taken out.
    fn release_next(&mut self, bound_ns: u64) -> Option<T> {
        let s = self.queue.front().filter(|s| s.stamp_ns() <= bound_ns).copied()?;
        self.queue.pop_front();
        self.released_ns = self.released_ns.max(s.stamp_ns());
        Some(s)
    }
}

/// Queues turntable and pose samples and releases them into a [`Mapper`]
/// by the rule of the module documentation.
#[derive(Debug)]
pub struct StateGate {
    table: Stream<TurntableState>,
    poses: Stream<PoseStamped>,
    capacity: usize,
    /// The bound of the last scan fed (0 before the first).
    bound_ns: u64,
    /// Last beam of the last scan fed, and of the one before it: the scan
    /// the last feed mapped (Eq. 10's one-scan delay).
    last_fed_ns: u64,
    mapped_ns: u64,
    counters: GateCounters,
}

impl Default for StateGate {
    fn default() -> Self {
        Self::with_capacity(DEFAULT_QUEUE_SAMPLES)
    }
}

impl StateGate {
    /// A gate queueing up to `capacity` samples per stream (allocated now;
    /// a full queue releases its oldest sample, counted).
    pub fn with_capacity(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            table: Stream::new(capacity),
            poses: Stream::new(capacity),
            capacity,
            bound_ns: 0,
            last_fed_ns: 0,
            mapped_ns: 0,
            counters: GateCounters::default(),
        }
    }

    /// A gate that never releases early: for replays, which queue a whole
    /// recording before the first scan.
    pub fn unbounded() -> Self {
        Self { capacity: usize::MAX, ..Self::with_capacity(1) }
    }

    pub fn counters(&self) -> &GateCounters {
        &self.counters
    }

    /// Samples queued and not yet released.
    pub fn queued(&self) -> (usize, usize) {
        (self.table.queue.len(), self.poses.queue.len())
    }

    pub fn queue_turntable(&mut self, mapper: &mut Mapper, s: &TurntableState) {
        let (cap, bound, mapped) = (self.capacity, self.bound_ns, self.mapped_ns);
        if let Some(old) = self.table.queue(s, cap, bound, mapped, &mut self.counters) {
            let _ = mapper.push_turntable(&old);
        }
    }

    pub fn queue_pose(&mut self, mapper: &mut Mapper, p: &PoseStamped) {
        let (cap, bound, mapped) = (self.capacity, self.bound_ns, self.mapped_ns);
        if let Some(old) = self.poses.queue(p, cap, bound, mapped, &mut self.counters) {
            let _ = mapper.push_pose(&old);
        }
    }

    /// Releases every queued sample stamped at or before `bound_ns`, in
    /// stream order (a refused sample is counted by the mapper).
    pub fn release_until(&mut self, mapper: &mut Mapper, bound_ns: u64) {
        while let Some(s) = self.table.release_next(bound_ns) {
            let _ = mapper.push_turntable(&s);
        }
        while let Some(p) = self.poses.release_next(bound_ns) {
            let _ = mapper.push_pose(&p);
        }
    }

    /// The newest queued pose the histories would accept, as a planar pose:
    /// where the robot is now, for a verdict when no scan came within the
    /// deadline (releasing the samples for it would break the rule for the
    /// next scan).
    pub fn newest_pose(&self) -> Option<crate::PlanarPose> {
        self.poses.queue.iter().rev().find(|p| p.check().is_ok()).map(|p| crate::PlanarPose {
            x_m: p.x_m,
            y_m: p.y_m,
            heading_deg: p.heading_deg,
        })
    }

    /// Releases everything queued (before the final flush).
    pub fn release_all(&mut self, mapper: &mut Mapper) {
        self.release_until(mapper, u64::MAX);
    }

    /// Releases the samples up to `scan`'s bound, then feeds it; the report
    /// of the previous scan, as [`Mapper::process_scan`].
    pub fn feed_scan<'m>(&mut self, mapper: &'m mut Mapper, scan: &ScanPacket) -> Option<&'m ScanReport> {
        let bound = scan.last_beam_stamp_ns;
        if self.table.released_ns > bound || self.poses.released_ns > bound {
            self.counters.early_release_scans += 1;
        }
        self.release_until(mapper, bound);
        self.bound_ns = self.bound_ns.max(bound);
        self.mapped_ns = self.last_fed_ns;
        self.last_fed_ns = scan.last_beam_stamp_ns;
        mapper.process_scan(scan)
    }
}

/// The pose a cycle's tile and verdict are cut at: the robot at the last
/// beam of the scan just mapped (`mapped_last_beam_ns`, the report's
/// `last_beam_stamp_ns`), else the newest pose. Not the
/// newest pose when a report exists: that one depends on whether the last
/// pose sample before the bound had arrived (15 ms of margin), the pose at
/// the mapped scan's last beam only on samples stamped ≥ 16 ms before the
/// bound (≥ 30 ms of margin); the map itself is one scan old anyway (Eq. 10).
pub fn cut_pose(mapper: &Mapper, mapped_last_beam_ns: Option<u64>) -> Option<crate::PlanarPose> {
    mapped_last_beam_ns.and_then(|t| mapper.pose_at(t)).or_else(|| mapper.latest_pose())
}

/// The local map tile a cycle publishes after feeding `scan`, cut at `cut`
/// (from [`cut_pose`]) and marked as completing `scan`. Without a pose the
/// cells are left as they are: such a tile has no content to trust, live or
/// replayed. `seq` and `stamp_ns` are the publisher's.
pub fn fill_cycle_tile(mapper: &Mapper, cut: Option<&crate::PlanarPose>, scan: &ScanPacket, tile: &mut GridTile) {
    if let Some(p) = cut {
        mapper.fill_local_tile_at(p, tile);
    }
    tile.scan_seq = scan.seq;
    tile.scan_receive_stamp_ns = scan.host_receive_stamp_ns;
}

/// The front-strip verdict a cycle publishes: at `cut`, else at the newest
/// pose (state `Unknown` with none). `scan` is the scan it completes, if any;
/// `seq` and `stamp_ns` are the publisher's.
pub fn cycle_verdict(mapper: &Mapper, cut: Option<&crate::PlanarPose>, scan: Option<&ScanPacket>) -> FlatnessVerdict {
    let mut v = match cut {
        Some(p) => mapper.front_strip_verdict_at(p),
        None => mapper.front_strip_verdict(),
    };
    if let Some(s) = scan {
        v.scan_seq = s.seq;
        v.scan_receive_stamp_ns = s.host_receive_stamp_ns;
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use bytemuck::Zeroable;
    use tilt3d_config::RobotConfig;
    use tilt3d_shared_types::pose_flags;

    fn pose(t_ms: u64) -> PoseStamped {
        PoseStamped { stamp_ns: t_ms * 1_000_000, flags: pose_flags::VALID, ..PoseStamped::zeroed() }
    }

    fn table(t_ms: u64) -> TurntableState {
        TurntableState { stamp_ns: t_ms * 1_000_000, ..TurntableState::zeroed() }
    }

    fn scan(seq: u64, last_ms: u64) -> ScanPacket {
        let mut s = ScanPacket::zeroed();
        s.seq = seq;
        s.value_count = 181;
        s.resolution_cdeg = 100;
        s.start_angle_cdeg = -9000;
        s.interlace = 1;
        s.field_of_view_deg = 180;
        s.first_beam_stamp_ns = (last_ms - 7) * 1_000_000;
        s.last_beam_stamp_ns = last_ms * 1_000_000;
        s
    }

    #[test]
    fn a_scan_sees_exactly_the_samples_up_to_its_last_beam() {
        let mut mapper = Mapper::new(&RobotConfig::default()).unwrap();
        let mut gate = StateGate::with_capacity(64);
        for t in [0, 10, 20, 30, 40] {
            gate.queue_pose(&mut mapper, &pose(t));
            gate.queue_turntable(&mut mapper, &table(t));
        }
        gate.feed_scan(&mut mapper, &scan(0, 25));
        assert!(mapper.latest_pose().is_some());
        // 0, 10, 20 released; 30 and 40 still queued.
        assert_eq!(gate.queued(), (2, 2));
        assert_eq!(*gate.counters(), GateCounters::default());
        // A sample stamped inside the bound already applied came late; the
        // first scan is only held, nothing was mapped without it.
        gate.queue_pose(&mut mapper, &pose(24));
        assert_eq!(gate.counters().late_samples, 1);
        assert_eq!(gate.counters().late_samples_needed, 0);
        assert_eq!(gate.newest_pose().map(|p| p.x_m), Some(0.0));
        gate.release_all(&mut mapper);
        assert_eq!(gate.queued(), (0, 0));
        assert_eq!(gate.newest_pose(), None);
        // The next scan's bound is before the samples released at 40 ms.
        gate.feed_scan(&mut mapper, &scan(1, 35));
        assert_eq!(gate.counters().early_release_scans, 1);
        assert_eq!(gate.counters().late_samples_needed, 0);
    }

    #[test]
    fn a_late_sample_counts_as_needed_when_its_stream_ended_before_the_mapped_scan() {
        let mut mapper = Mapper::new(&RobotConfig::default()).unwrap();
        let mut gate = StateGate::with_capacity(64);
        for t in [0, 10, 20, 30, 40, 50] {
            gate.queue_turntable(&mut mapper, &table(t));
        }
        for t in [0, 10] {
            gate.queue_pose(&mut mapper, &pose(t));
        }
        gate.feed_scan(&mut mapper, &scan(0, 25));
        // Scan 1 maps scan 0 (last beam 25 ms): poses end at 10 ms.
        gate.feed_scan(&mut mapper, &scan(1, 52));
        gate.queue_turntable(&mut mapper, &table(51));
        assert_eq!(*gate.counters(), GateCounters { late_samples: 1, ..GateCounters::default() });
        gate.queue_pose(&mut mapper, &pose(20));
        assert_eq!(gate.counters().late_samples, 2);
        assert_eq!(gate.counters().late_samples_needed, 1, "the pose stream stopped before 25 ms");
    }

    #[test]
    fn a_full_queue_releases_its_oldest_sample_counted() {
        let mut mapper = Mapper::new(&RobotConfig::default()).unwrap();
        let mut gate = StateGate::with_capacity(2);
        for t in [1, 2, 3] {
            gate.queue_turntable(&mut mapper, &table(t));
        }
        assert_eq!(gate.queued(), (2, 0));
        assert_eq!(gate.counters().queue_overflows, 1);
        gate.feed_scan(&mut mapper, &scan(0, 8));
        assert_eq!(gate.queued(), (0, 0));
        assert_eq!(gate.counters().early_release_scans, 0, "released sample (1 ms) is within the bound");
    }
}
