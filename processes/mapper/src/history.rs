//! Timestamped histories of turntable and pose samples, so every beam gets
//! the table angles and the robot pose of its own time (docs/system.md §2: the
//! table turns up to 0.43° within one scan; Eq. 2 and Eq. 6 take the state
//! at the beam's `beam_stamp_ns`).
//!
//! Fixed capacity ring buffers, allocated once. Rules (never a guess):
//! - a sample with a non-finite field, a pose without `VALID`, a table state
//!   with `DEVICE_LOST`, or a stamp not after the newest sample is refused
//!   ([`PushError`], counted by the caller);
//! - a beam between two samples gets their linear interpolation (heading
//!   along the shorter arc), unless the samples are more than
//!   `max_state_age_ns` apart: then the state there is unknown ([`StateMiss::Gap`]);
//! - a beam after the newest sample gets that sample only if it is at most
//!   `max_state_age_ns` old **and** reports the device still (zero rates, or
//!   the pose's `STATIONARY` flag): holding a still state is exact, holding a
//!   moving one would be a guess ([`StateMiss::NotYet`]);
//! - a beam before the oldest kept sample is [`StateMiss::TooOld`].

use tilt3d_shared_types::{PoseStamped, TurntableState, pose_flags, turntable_faults, turntable_flags, wrap_deg};

/// Why a sample was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PushError {
    #[error("sample has a non-finite field")]
    NonFinite,
    #[error("sample is flagged invalid by its producer")]
    Invalid,
    #[error("sample stamp {stamp_ns} is not after the newest {newest_ns}")]
    OutOfOrder { stamp_ns: u64, newest_ns: u64 },
}

/// Why no state exists for an instant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StateMiss {
    Empty,
    TooOld,
    NotYet,
    Gap,
}

/// Table angles at one instant (degrees, degrees per second).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableAt {
    pub pan_deg: f64,
    pub pitch_deg: f64,
    pub pan_rate_dps: f64,
    pub pitch_rate_dps: f64,
}

/// The robot pose at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseAt {
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
    /// Heading in (−180, 180].
    pub heading_deg: f64,
    pub pitch_deg: f64,
    pub roll_deg: f64,
    pub speed_mps: f64,
    pub yaw_rate_dps: f64,
}

/// What a history stores and how two samples blend.
pub trait Sample: Copy {
    type At: Copy;
    fn stamp_ns(&self) -> u64;
    fn check(&self) -> Result<(), PushError>;
    fn at(&self) -> Self::At;
    /// `a` blended towards `b` by `f` ∈ [0, 1].
    fn lerp(a: &Self, b: &Self, f: f64) -> Self::At;
    /// Whether holding this sample for a later instant is exact.
    fn is_still(&self) -> bool;
}

/// `v as f64`, through the signed conversion (one instruction on x86-64,
/// the same rounding of the same integer) whenever `v` fits it.
#[inline]
fn u64_to_f64(v: u64) -> f64 {
    match i64::try_from(v) {
        Ok(i) => i as f64,
        Err(_) => v as f64,
    }
}

fn lerp(a: f64, b: f64, f: f64) -> f64 {
    a + (b - a) * f
}

impl Sample for TurntableState {
    type At = TableAt;
    fn stamp_ns(&self) -> u64 {
        self.stamp_ns
    }
    fn check(&self) -> Result<(), PushError> {
        if ![self.pan_deg, self.pitch_deg, self.pan_rate_dps, self.pitch_rate_dps].iter().all(|v| v.is_finite()) {
            return Err(PushError::NonFinite);
        }
        if self.fault_bits & turntable_faults::DEVICE_LOST != 0 {
            return Err(PushError::Invalid);
        }
        Ok(())
    }
    fn at(&self) -> TableAt {
        TableAt {
            pan_deg: self.pan_deg,
            pitch_deg: self.pitch_deg,
            pan_rate_dps: self.pan_rate_dps,
            pitch_rate_dps: self.pitch_rate_dps,
        }
    }
    fn lerp(a: &Self, b: &Self, f: f64) -> TableAt {
        // Pan is limited to ±150° (docs/system.md §2): it never wraps.
        TableAt {
            pan_deg: lerp(a.pan_deg, b.pan_deg, f),
            pitch_deg: lerp(a.pitch_deg, b.pitch_deg, f),
            pan_rate_dps: lerp(a.pan_rate_dps, b.pan_rate_dps, f),
            pitch_rate_dps: lerp(a.pitch_rate_dps, b.pitch_rate_dps, f),
        }
    }
    fn is_still(&self) -> bool {
        self.pan_rate_dps == 0.0 && self.pitch_rate_dps == 0.0 && self.flags & turntable_flags::MOVING == 0
    }
}

impl Sample for PoseStamped {
    type At = PoseAt;
    fn stamp_ns(&self) -> u64 {
        self.stamp_ns
    }
    fn check(&self) -> Result<(), PushError> {
        let v = [
            self.x_m,
            self.y_m,
            self.z_m,
            self.heading_deg,
            self.pitch_deg,
            self.roll_deg,
            self.linear_velocity_mps,
            self.angular_velocity_dps,
        ];
        if !v.iter().all(|v| v.is_finite()) {
            return Err(PushError::NonFinite);
        }
        if self.flags & pose_flags::VALID == 0 {
            return Err(PushError::Invalid);
        }
        Ok(())
    }
    fn at(&self) -> PoseAt {
        PoseAt {
            x_m: self.x_m,
            y_m: self.y_m,
            z_m: self.z_m,
            heading_deg: wrap_deg(self.heading_deg),
            pitch_deg: self.pitch_deg,
            roll_deg: self.roll_deg,
            speed_mps: self.linear_velocity_mps,
            yaw_rate_dps: self.angular_velocity_dps,
        }
    }
    fn lerp(a: &Self, b: &Self, f: f64) -> PoseAt {
        // Heading along the shorter arc: 179° → −179° passes through 180°.
        let dh = wrap_deg(b.heading_deg - a.heading_deg);
        PoseAt {
            x_m: lerp(a.x_m, b.x_m, f),
            y_m: lerp(a.y_m, b.y_m, f),
            z_m: lerp(a.z_m, b.z_m, f),
            heading_deg: wrap_deg(a.heading_deg + dh * f),
            pitch_deg: lerp(a.pitch_deg, b.pitch_deg, f),
            roll_deg: lerp(a.roll_deg, b.roll_deg, f),
            speed_mps: lerp(a.linear_velocity_mps, b.linear_velocity_mps, f),
            yaw_rate_dps: lerp(a.angular_velocity_dps, b.angular_velocity_dps, f),
        }
    }
    fn is_still(&self) -> bool {
        self.flags & pose_flags::STATIONARY != 0
            || (self.linear_velocity_mps == 0.0 && self.angular_velocity_dps == 0.0)
    }
}

/// A fixed-capacity history of samples in stamp order.
#[derive(Debug, Clone)]
pub struct History<T: Sample> {
    buf: Vec<T>,
    /// Capacity − 1; the capacity is a power of two so a ring index is a mask.
    mask: usize,
    /// Index of the oldest sample.
    head: usize,
    len: usize,
    max_age_ns: u64,
    /// Changes with every change of the samples (validates [`Cursor`]s).
    generation: u64,
}

/// Where [`History::at_cursor`] found its last instant: the sample pair
/// around it (copied) and its position, valid while the history does not
/// change (checked).
#[derive(Debug, Clone, Copy)]
pub struct Cursor<T: Sample> {
    generation: u64,
    /// Index of the pair's first sample: where the next search starts.
    lo: usize,
    pair: Option<(T, T)>,
}

impl<T: Sample> Default for Cursor<T> {
    fn default() -> Self {
        Self { generation: u64::MAX, lo: 0, pair: None }
    }
}

impl<T: Sample> History<T> {
    /// `capacity` samples (rounded up to a power of two; allocated now,
    /// never again); states more than `max_age_ns` apart or old are not
    /// interpolated/held.
    pub fn new(capacity: usize, max_age_ns: u64) -> Self {
        let cap = capacity.max(2).next_power_of_two();
        Self { buf: Vec::with_capacity(cap), mask: cap - 1, head: 0, len: 0, max_age_ns, generation: 0 }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn capacity(&self) -> usize {
        self.mask + 1
    }

    pub fn clear(&mut self) {
        self.generation += 1;
        self.buf.clear();
        self.head = 0;
        self.len = 0;
    }

    fn get(&self, i: usize) -> &T {
        &self.buf[(self.head + i) & self.mask]
    }

    pub fn newest(&self) -> Option<&T> {
        (self.len > 0).then(|| self.get(self.len - 1))
    }

    pub fn oldest(&self) -> Option<&T> {
        (self.len > 0).then(|| self.get(0))
    }

    /// Appends a sample; the oldest is overwritten when full.
    pub fn push(&mut self, s: &T) -> Result<(), PushError> {
        s.check()?;
        if let Some(n) = self.newest()
            && s.stamp_ns() <= n.stamp_ns()
        {
            return Err(PushError::OutOfOrder { stamp_ns: s.stamp_ns(), newest_ns: n.stamp_ns() });
        }
        self.generation += 1;
        let cap = self.mask + 1;
        if self.buf.len() < cap {
            self.buf.push(*s);
            self.len += 1;
        } else if self.len < cap {
            let i = (self.head + self.len) & self.mask;
            self.buf[i] = *s;
            self.len += 1;
        } else {
            self.buf[self.head] = *s;
            self.head = (self.head + 1) & self.mask;
        }
        Ok(())
    }

    /// Index of the last sample with a stamp ≤ `t_ns` (0 when none).
    fn index_at_or_before(&self, t_ns: u64) -> usize {
        let (mut lo, mut hi) = (0usize, self.len);
        while lo < hi {
            let mid = (lo + hi) / 2;
            if self.get(mid).stamp_ns() <= t_ns {
                lo = mid + 1;
            } else {
                hi = mid;
            }
        }
        lo.saturating_sub(1)
    }

    /// A cursor whose search starts at the samples around `t_ns`.
    pub fn cursor_near(&self, t_ns: u64) -> Cursor<T> {
        Cursor { generation: self.generation, lo: self.index_at_or_before(t_ns), pair: None }
    }

    /// The state at `t_ns` by the rules of the module documentation.
    pub fn at(&self, t_ns: u64) -> Result<T::At, StateMiss> {
        self.at_cursor(t_ns, &mut Cursor::default())
    }

    /// [`Self::at`] for instants that mostly increase (the beams of one
    /// mirror revolution): an instant between the pair `cursor` holds is
    /// interpolated at once, otherwise the pair is looked for from the
    /// cursor's position on, and the cursor updated. Same result for any
    /// cursor: the pair around an instant is unique, a cursor past it
    /// restarts the search from the oldest sample, and one from before the
    /// history last changed is not used.
    pub fn at_cursor(&self, t_ns: u64, cursor: &mut Cursor<T>) -> Result<T::At, StateMiss> {
        let current = cursor.generation == self.generation;
        // Inside the pair: oldest ≤ stamp(a) ≤ t < stamp(b) ≤ newest, so
        // the checks below would pass and the search would find this pair.
        if current
            && let Some((a, b)) = &cursor.pair
            && a.stamp_ns() <= t_ns
            && t_ns < b.stamp_ns()
        {
            return self.between(t_ns, a, b);
        }
        if self.len == 0 {
            return Err(StateMiss::Empty);
        }
        let newest = self.get(self.len - 1);
        if t_ns >= newest.stamp_ns() {
            if t_ns == newest.stamp_ns() || (t_ns - newest.stamp_ns() <= self.max_age_ns && newest.is_still()) {
                return Ok(newest.at());
            }
            return Err(StateMiss::NotYet);
        }
        if t_ns < self.get(0).stamp_ns() {
            return Err(StateMiss::TooOld);
        }
        // The last sample with stamp ≤ t (exists: oldest ≤ t < newest), so
        // stamp(lo) ≤ t < stamp(lo + 1).
        let mut lo = if current { cursor.lo } else { 0 };
        if lo >= self.len - 1 || self.get(lo).stamp_ns() > t_ns {
            lo = self.index_at_or_before(t_ns);
        }
        while self.get(lo + 1).stamp_ns() <= t_ns {
            lo += 1;
        }
        let (a, b) = (*self.get(lo), *self.get(lo + 1));
        *cursor = Cursor { generation: self.generation, lo, pair: Some((a, b)) };
        self.between(t_ns, &a, &b)
    }

    /// The state at `t_ns` between consecutive samples `a` and `b`.
    #[inline]
    fn between(&self, t_ns: u64, a: &T, b: &T) -> Result<T::At, StateMiss> {
        if t_ns == a.stamp_ns() {
            return Ok(a.at());
        }
        let span = b.stamp_ns() - a.stamp_ns();
        if span > self.max_age_ns {
            return Err(StateMiss::Gap);
        }
        let f = u64_to_f64(t_ns - a.stamp_ns()) / u64_to_f64(span);
        Ok(T::lerp(a, b, f))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bytemuck::Zeroable;

    fn table(t_ms: u64, pan: f64, pitch: f64, rate: f64) -> TurntableState {
        TurntableState {
            stamp_ns: t_ms * 1_000_000,
            pan_deg: pan,
            pitch_deg: pitch,
            pitch_rate_dps: rate,
            ..TurntableState::zeroed()
        }
    }

    fn pose(t_ms: u64, heading: f64, x: f64) -> PoseStamped {
        PoseStamped {
            stamp_ns: t_ms * 1_000_000,
            heading_deg: heading,
            x_m: x,
            linear_velocity_mps: 0.25,
            flags: pose_flags::VALID,
            ..PoseStamped::zeroed()
        }
    }

    #[test]
    fn interpolates_between_samples_and_refuses_gaps() {
        let mut h = History::<TurntableState>::new(8, 50_000_000);
        h.push(&table(0, 0.0, -45.0, 8.0)).unwrap();
        h.push(&table(5, 0.08, -44.96, 8.0)).unwrap();
        h.push(&table(100, 0.0, -40.0, 8.0)).unwrap();
        let s = h.at(2_500_000).unwrap();
        assert!((s.pitch_deg - -44.98).abs() < 1e-12 && (s.pan_deg - 0.04).abs() < 1e-12);
        // 5 → 100 ms is longer than the 50 ms age limit.
        assert_eq!(h.at(50_000_000), Err(StateMiss::Gap));
        assert_eq!(h.at(5_000_000).unwrap().pitch_deg, -44.96);
    }

    #[test]
    fn moving_state_is_never_extrapolated_but_a_still_one_is_held() {
        let mut h = History::<TurntableState>::new(8, 50_000_000);
        h.push(&table(10, 0.0, -45.0, 8.0)).unwrap();
        assert_eq!(h.at(11_000_000), Err(StateMiss::NotYet));
        assert_eq!(h.at(9_000_000), Err(StateMiss::TooOld));
        let mut h = History::<TurntableState>::new(8, 50_000_000);
        h.push(&table(10, 0.0, -45.0, 0.0)).unwrap();
        assert_eq!(h.at(40_000_000).unwrap().pitch_deg, -45.0);
        assert_eq!(h.at(70_000_000), Err(StateMiss::NotYet), "older than max age");
        assert_eq!(History::<TurntableState>::new(4, 1).at(0), Err(StateMiss::Empty));
    }

    #[test]
    fn heading_interpolates_across_the_wrap() {
        let mut h = History::<PoseStamped>::new(4, 50_000_000);
        h.push(&pose(0, 179.0, 0.0)).unwrap();
        h.push(&pose(10, -179.0, 0.1)).unwrap();
        let p = h.at(5_000_000).unwrap();
        assert!((p.heading_deg.abs() - 180.0).abs() < 1e-9, "{}", p.heading_deg);
        let p = h.at(7_500_000).unwrap();
        assert!((p.heading_deg - -179.5).abs() < 1e-9, "{}", p.heading_deg);
        assert!((p.x_m - 0.075).abs() < 1e-12);
        // Unwrapped input (e.g. 540° = 180°) works the same.
        let mut h = History::<PoseStamped>::new(4, 50_000_000);
        h.push(&pose(0, 350.0, 0.0)).unwrap();
        h.push(&pose(10, 370.0, 0.0)).unwrap();
        assert!((h.at(5_000_000).unwrap().heading_deg - 0.0).abs() < 1e-9);
    }

    #[test]
    fn u64_conversion_is_exact() {
        for v in [0u64, 1, 5_000_000, (1 << 53) + 1, (1 << 63) - 1, 1 << 63, (1 << 63) + 1025, u64::MAX] {
            assert_eq!(u64_to_f64(v).to_bits(), (v as f64).to_bits(), "{v}");
        }
    }

    #[test]
    fn bad_samples_are_refused() {
        let mut h = History::<PoseStamped>::new(4, 50_000_000);
        assert_eq!(h.push(&pose(0, f64::NAN, 0.0)), Err(PushError::NonFinite));
        let mut p = pose(0, 0.0, 0.0);
        p.flags = 0;
        assert_eq!(h.push(&p), Err(PushError::Invalid));
        h.push(&pose(5, 0.0, 0.0)).unwrap();
        assert!(matches!(h.push(&pose(5, 0.0, 0.0)), Err(PushError::OutOfOrder { .. })));
        assert!(h.is_empty() || h.len() == 1);
        let mut t = History::<TurntableState>::new(4, 50_000_000);
        let mut lost = table(0, 0.0, 0.0, 0.0);
        lost.fault_bits = turntable_faults::DEVICE_LOST;
        assert_eq!(t.push(&lost), Err(PushError::Invalid));
        assert_eq!(t.push(&table(0, f64::INFINITY, 0.0, 0.0)), Err(PushError::NonFinite));
    }

    #[test]
    fn cursor_lookups_equal_a_linear_search() {
        const AGE_NS: u64 = 50_000_000;
        let mut h = History::<TurntableState>::new(16, AGE_NS);
        let pitch = |i: u64| -45.0 + i as f64 * 0.01;
        for i in 0..40u64 {
            // 5 ms apart, with one 60 ms gap (no interpolation across it).
            let t = i * 5 + if i >= 30 { 60 } else { 0 };
            h.push(&table(t, i as f64 * 0.3, pitch(i), 2.0)).unwrap();
        }
        // The ring of 16 keeps samples 24..39: 120..145 ms and 210..255 ms.
        let kept: Vec<TurntableState> = (0..h.len()).map(|i| *h.get(i)).collect();
        let reference = |t: u64| -> Result<TableAt, StateMiss> {
            let newest = kept[kept.len() - 1];
            if t >= newest.stamp_ns {
                return if t == newest.stamp_ns { Ok(newest.at()) } else { Err(StateMiss::NotYet) };
            }
            let lo = kept.iter().rposition(|s| s.stamp_ns <= t).ok_or(StateMiss::TooOld)?;
            let (a, b) = (kept[lo], kept[lo + 1]);
            if t == a.stamp_ns {
                return Ok(a.at());
            }
            if b.stamp_ns - a.stamp_ns > AGE_NS {
                return Err(StateMiss::Gap);
            }
            Ok(TurntableState::lerp(&a, &b, (t - a.stamp_ns) as f64 / (b.stamp_ns - a.stamp_ns) as f64))
        };
        for start_ms in [0u64, 122, 137, 145, 150, 230, 1000] {
            let mut c = h.cursor_near(start_ms * 1_000_000);
            for t in (0..=300_000_000u64).step_by(333_333) {
                assert_eq!(h.at_cursor(t, &mut c), reference(t), "cursor from {start_ms} ms, t = {t} ns");
                assert_eq!(h.at(t), reference(t));
            }
            // Decreasing instants too.
            for t in (0..=300_000_000u64).rev().step_by(777_777) {
                assert_eq!(h.at_cursor(t, &mut c), reference(t), "backwards, cursor from {start_ms} ms, t = {t} ns");
            }
        }
        assert_eq!(h.index_at_or_before(0), 0);
        assert_eq!(h.index_at_or_before(121_000_000), 0);
        assert_eq!(h.index_at_or_before(126_000_000), 1);
        assert_eq!(h.index_at_or_before(u64::MAX), 15);
        assert_eq!(h.at(212_500_000).unwrap().pitch_deg, lerp(pitch(30), pitch(31), 0.5));
        assert_eq!(h.at(170_000_000), Err(StateMiss::Gap));
        // A cursor from before the history changed is not trusted: the same
        // stamps with other angles after a clear.
        let mut c = h.cursor_near(0);
        assert_eq!(h.at_cursor(212_500_000, &mut c).unwrap().pitch_deg, lerp(pitch(30), pitch(31), 0.5));
        h.clear();
        h.push(&table(210, 0.0, 1.0, 2.0)).unwrap();
        h.push(&table(215, 0.0, 2.0, 2.0)).unwrap();
        assert_eq!(h.at_cursor(212_500_000, &mut c).unwrap().pitch_deg, 1.5);
    }

    #[test]
    fn ring_keeps_the_newest_capacity_samples() {
        let mut h = History::<TurntableState>::new(4, 50_000_000);
        for i in 0..10u64 {
            h.push(&table(i, i as f64, 0.0, 1.0)).unwrap();
        }
        assert_eq!(h.len(), 4);
        assert_eq!(h.oldest().unwrap().stamp_ns, 6_000_000);
        assert!((h.at(8_500_000).unwrap().pan_deg - 8.5).abs() < 1e-12);
        assert_eq!(h.at(5_000_000), Err(StateMiss::TooOld));
    }
}
