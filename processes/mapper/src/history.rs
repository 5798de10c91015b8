//! Timestamped histories of turntable and pose samples, so every beam gets
//! the table angles and the robot pose of its own time (system.md §2: the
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

use tilt3d_shared_types::{PoseStamped, TurntableState, pose_flags, turntable_faults, turntable_flags};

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

/// Wraps an angle in degrees to (−180, 180].
pub fn wrap_deg(a: f64) -> f64 {
    let r = a.rem_euclid(360.0);
    if r > 180.0 { r - 360.0 } else { r }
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
        // Pan is limited to ±150° (system.md §2): it never wraps.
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
}

impl<T: Sample> History<T> {
    /// `capacity` samples (rounded up to a power of two; allocated now,
    /// never again); states more than `max_age_ns` apart or old are not
    /// interpolated/held.
    pub fn new(capacity: usize, max_age_ns: u64) -> Self {
        let cap = capacity.max(2).next_power_of_two();
        Self { buf: Vec::with_capacity(cap), mask: cap - 1, head: 0, len: 0, max_age_ns }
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

    /// The state at `t_ns` by the rules of the module documentation.
    pub fn at(&self, t_ns: u64) -> Result<T::At, StateMiss> {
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
        // Binary search for the last sample with stamp ≤ t (exists: oldest ≤ t).
        let (mut lo, mut hi) = (0usize, self.len - 1); // stamp(lo) ≤ t < stamp(hi)
        while hi - lo > 1 {
            let mid = (lo + hi) / 2;
            if self.get(mid).stamp_ns() <= t_ns {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let (a, b) = (self.get(lo), self.get(hi));
        if t_ns == a.stamp_ns() {
            return Ok(a.at());
        }
        let span = b.stamp_ns() - a.stamp_ns();
        if span > self.max_age_ns {
            return Err(StateMiss::Gap);
        }
        let f = (t_ns - a.stamp_ns()) as f64 / span as f64;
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
