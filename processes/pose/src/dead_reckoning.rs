//! Dead reckoning (docs/system.md §4): position from wheel odometry along the
//! heading θ of the gyro and the pitch α of the tilt sensor; roll φ is passed
//! through as measured (the mapper turns it into φ′ with Eq. 7 and builds
//! T_w of Eq. 6).
//!
//! Per accepted sample, with the distance increment Δd and the mid-point
//! heading θ̄ and pitch ᾱ of the step (the robot moves along its body x axis,
//! whose world direction under Eq. 6's Rot(z, θ)·Rot(y, −α) is
//! (cos α cos θ, cos α sin θ, sin α)):
//!
//! ```text
//! x += Δd · cos ᾱ · cos θ̄      y += Δd · cos ᾱ · sin θ̄      z += Δd · sin ᾱ
//! ```
//!
//! Uncertainty grows with what dead reckoning cannot observe: the heading σ
//! with the gyro drift over time (σ_θ = drift · t), the position σ with the
//! odometry's relative error along track (σ_∥ = k · s for path length s) and
//! with the heading error across it (σ_⊥ = Σ |Δd| · σ_θ); the published
//! position σ is √(σ_∥² + σ_⊥²).
//!
//! The published heading is continuous (unwrapped): consecutive poses never
//! jump by 360°, so consumers may interpolate it between two poses directly.
//!
//! Samples that are not finite, out of the sensor's physical range, flagged
//! faulty by the base, or implausible against the previous one (a distance
//! or heading jump the robot cannot make in that time) are rejected and
//! counted; they never move the pose.
//!
//! # Across a restart of the process
//!
//! The base's odometry and gyro are cumulative since *its* power-up, so a
//! restarted process must not take its first sample as the start pose.
//! [`DeadReckoner::snapshot`] is the last pose together with the raw
//! readings it was integrated up to ([`Anchor`]); [`DeadReckoner::resume`]
//! continues from it. The first sample after a resume is checked against the
//! saved readings ([`DeadReckoner::update`]):
//!
//! - the base's clock advanced by the host time that passed (within
//!   [`DeadReckoningSettings::resume_clock_slack_us`] + 1 %) and the distance
//!   and heading changes are ones the robot can make in that time: the same
//!   base, still counting — the gap is integrated as one step with the
//!   mid-point heading and pitch (the formulas above, exact for straight
//!   driving, the chord of the arc when it turned; a turn of more than 180°
//!   within the gap cannot be told from the wrapped gyro heading);
//! - otherwise the base restarted (its counters went back, or its clock does
//!   not fit the time that passed): the saved pose becomes the origin of the
//!   base's new zeros, as for a base restart seen live. Motion while nobody
//!   was listening is then lost, and logged as such.

use tilt3d_config::PoseConfig;
use tilt3d_shared_types::{PoseStamped, pose_flags};

use crate::protocol::{BaseSample, base_status};
use tilt3d_shared_types::wrap_deg;

/// The world pose the dead reckoning starts from (the first sample is
/// taken to be taken there).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StartPose {
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
    /// World heading at the first sample, degrees CCW from world x.
    pub heading_deg: f64,
}

/// Plausibility limits and uncertainty parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeadReckoningSettings {
    /// Relative odometry error (PoseConfig::odometry_sigma_rel).
    pub odometry_sigma_rel: f64,
    /// Gyro drift, deg/s (PoseConfig::gyro_drift_dps).
    pub gyro_drift_dps: f64,
    /// Faster than this between two samples is a glitch, m/s.
    pub max_speed_mps: f64,
    /// Faster turning than this is a glitch, deg/s.
    pub max_yaw_rate_dps: f64,
    /// |pitch| or |roll| above this is a glitch, degrees.
    pub max_tilt_deg: f64,
    /// A device time earlier than the last by more than this is a restarted
    /// base (re-anchor), not a late sample (reject), µs.
    pub restart_backstep_us: u64,
    /// Time constant of the speed filter, s.
    pub speed_filter_s: f64,
    /// After a resume, the base's clock may differ from the host time that
    /// passed by this (+ 1 % of it) and still count as the same base, µs:
    /// the saved stamp and the first new one are each a few ms off, and
    /// bytes the base sent while the process was down may still be queued.
    pub resume_clock_slack_us: u64,
}

impl DeadReckoningSettings {
    pub fn from_config(cfg: &PoseConfig) -> Self {
        Self { odometry_sigma_rel: cfg.odometry_sigma_rel, gyro_drift_dps: cfg.gyro_drift_dps, ..Self::default() }
    }
}

impl Default for DeadReckoningSettings {
    fn default() -> Self {
        Self {
            odometry_sigma_rel: 0.01,
            gyro_drift_dps: 0.01,
            max_speed_mps: 2.0,
            max_yaw_rate_dps: 360.0,
            max_tilt_deg: 60.0,
            restart_backstep_us: 1_000_000,
            speed_filter_s: 0.05,
            resume_clock_slack_us: 1_000_000,
        }
    }
}

/// Why a sample was not used.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Rejection {
    #[error("{0} is not finite")]
    NonFinite(&'static str),
    #[error("{field} = {value} is outside the sensor's range")]
    OutOfRange { field: &'static str, value: f64 },
    #[error("base flags a sensor fault (status {0:#x})")]
    DeviceFault(u32),
    #[error("device time {now_us} µs is not after the previous sample's {last_us} µs")]
    TimeNotIncreasing { now_us: u64, last_us: u64 },
    #[error("distance jumped {delta_m} m in {dt_s} s")]
    DistanceJump { delta_m: f64, dt_s: f64 },
    #[error("heading jumped {delta_deg}° in {dt_s} s")]
    HeadingJump { delta_deg: f64, dt_s: f64 },
}

/// What the dead reckoning has seen, for the heartbeat.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PoseCounters {
    pub accepted: u64,
    pub rejected_non_finite: u64,
    pub rejected_out_of_range: u64,
    pub rejected_device_fault: u64,
    pub rejected_time: u64,
    pub rejected_jump: u64,
    /// Samples lost on the way (gaps in the base's seq).
    pub seq_gaps: u64,
    /// The base restarted (its clock went back): the pose was re-anchored.
    pub device_restarts: u64,
}

impl PoseCounters {
    pub fn rejected(&self) -> u64 {
        self.rejected_non_finite
            + self.rejected_out_of_range
            + self.rejected_device_fault
            + self.rejected_time
            + self.rejected_jump
    }
}

/// The base's raw readings the pose was last integrated up to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Anchor {
    /// The base's sample seq.
    pub seq: u32,
    /// The base's clock, µs since its power-up.
    pub device_time_us: u64,
    /// Cumulative odometry distance since the base's power-up, m.
    pub distance_m: f64,
    /// Gyro heading, unwrapped (continuous across ±180°), degrees.
    pub gyro_deg: f64,
    /// Tilt sensor pitch, degrees.
    pub pitch_deg: f64,
}

/// Everything a restarted process needs to continue the dead reckoning:
/// the last pose and the [`Anchor`] readings it corresponds to (see the
/// module docs, "Across a restart").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReckonerSnapshot {
    /// `PoseStamped::seq` of the last pose.
    pub pose_seq: u64,
    /// Host CLOCK_MONOTONIC time the pose holds at, ns.
    pub stamp_ns: u64,
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
    /// World heading, unwrapped, degrees.
    pub heading_deg: f64,
    pub roll_deg: f64,
    pub speed_mps: f64,
    pub yaw_rate_dps: f64,
    /// Path length so far (the along-track σ grows with it), m.
    pub path_m: f64,
    /// Dead-reckoning time so far (the heading σ grows with it), s.
    pub elapsed_s: f64,
    /// Across-track σ accumulated so far, m.
    pub sigma_cross_m: f64,
    pub anchor: Anchor,
}

/// Why the first sample after a resume does not continue the saved readings.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Discontinuity {
    #[error("the base's clock went back from {saved_us} µs to {now_us} µs (the base restarted)")]
    DeviceClockWentBack { saved_us: u64, now_us: u64 },
    #[error("the host clock went back (the host restarted)")]
    HostClockWentBack,
    #[error("the base's clock advanced {device_s} s while {host_s} s passed (the base restarted)")]
    ClockMismatch { device_s: f64, host_s: f64 },
    #[error("the odometry moved {delta_m} m in {dt_s} s (not the same base readings)")]
    DistanceJump { delta_m: f64, dt_s: f64 },
    #[error("the gyro turned {delta_deg}° in {dt_s} s (not the same base readings)")]
    HeadingJump { delta_deg: f64, dt_s: f64 },
}

/// What the first sample after [`DeadReckoner::resume`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ResumeOutcome {
    /// Same base: the pose moved on by the readings' change over the gap.
    Continued { gap_s: f64, delta_m: f64, turn_deg: f64 },
    /// The readings do not continue: the saved pose is the new origin.
    Reanchored { why: Discontinuity, host_gap_s: f64 },
}

/// The dead-reckoning state.
#[derive(Debug, Clone)]
pub struct DeadReckoner {
    settings: DeadReckoningSettings,
    last: Option<Anchor>,
    /// Resumed from a snapshot, and its first sample is still to come.
    resuming: bool,
    resume_outcome: Option<ResumeOutcome>,
    /// World heading minus unwrapped gyro heading.
    heading_offset_deg: f64,
    x_m: f64,
    y_m: f64,
    z_m: f64,
    heading_deg: f64,
    pitch_deg: f64,
    roll_deg: f64,
    speed_mps: f64,
    yaw_rate_dps: f64,
    path_m: f64,
    elapsed_s: f64,
    sigma_cross_m: f64,
    seq: u64,
    stamp_ns: u64,
    counters: PoseCounters,
}

impl DeadReckoner {
    pub fn new(settings: DeadReckoningSettings, start: StartPose) -> Self {
        Self {
            settings,
            last: None,
            resuming: false,
            resume_outcome: None,
            heading_offset_deg: 0.0,
            x_m: start.x_m,
            y_m: start.y_m,
            z_m: start.z_m,
            heading_deg: start.heading_deg,
            pitch_deg: 0.0,
            roll_deg: 0.0,
            speed_mps: 0.0,
            yaw_rate_dps: 0.0,
            path_m: 0.0,
            elapsed_s: 0.0,
            sigma_cross_m: 0.0,
            seq: 0,
            stamp_ns: 0,
            counters: PoseCounters::default(),
        }
    }

    /// Continues from `snap` (a [`DeadReckoner::snapshot`] of an earlier
    /// process): the pose, its uncertainty and the readings it came from.
    /// The next sample is checked against those readings (module docs).
    pub fn resume(settings: DeadReckoningSettings, snap: &ReckonerSnapshot) -> Self {
        let a = snap.anchor;
        Self {
            settings,
            last: Some(a),
            resuming: true,
            resume_outcome: None,
            heading_offset_deg: snap.heading_deg - a.gyro_deg,
            x_m: snap.x_m,
            y_m: snap.y_m,
            z_m: snap.z_m,
            heading_deg: snap.heading_deg,
            pitch_deg: a.pitch_deg,
            roll_deg: snap.roll_deg,
            speed_mps: snap.speed_mps,
            yaw_rate_dps: snap.yaw_rate_dps,
            path_m: snap.path_m,
            elapsed_s: snap.elapsed_s,
            sigma_cross_m: snap.sigma_cross_m,
            seq: snap.pose_seq,
            stamp_ns: snap.stamp_ns,
            counters: PoseCounters::default(),
        }
    }

    /// The state to save for a restart; `None` before the first accepted
    /// sample (nothing is known that `--start` does not say).
    pub fn snapshot(&self) -> Option<ReckonerSnapshot> {
        let anchor = self.last?;
        Some(ReckonerSnapshot {
            pose_seq: self.seq,
            stamp_ns: self.stamp_ns,
            x_m: self.x_m,
            y_m: self.y_m,
            z_m: self.z_m,
            heading_deg: self.heading_deg,
            roll_deg: self.roll_deg,
            speed_mps: self.speed_mps,
            yaw_rate_dps: self.yaw_rate_dps,
            path_m: self.path_m,
            elapsed_s: self.elapsed_s,
            sigma_cross_m: self.sigma_cross_m,
            anchor,
        })
    }

    /// How the first sample after [`DeadReckoner::resume`] was booked
    /// (`None` before it, and for a reckoner that was not resumed).
    pub fn resume_outcome(&self) -> Option<ResumeOutcome> {
        self.resume_outcome
    }

    pub fn counters(&self) -> PoseCounters {
        self.counters
    }

    /// Path length travelled so far (sum of |Δd|), metres.
    pub fn path_m(&self) -> f64 {
        self.path_m
    }

    /// Checks a sample on its own.
    fn check(&self, s: &BaseSample) -> Result<(), Rejection> {
        for (name, v) in [
            ("distance_m", s.distance_m),
            ("heading_deg", s.heading_deg),
            ("yaw_rate_dps", s.yaw_rate_dps),
            ("pitch_deg", s.pitch_deg),
            ("roll_deg", s.roll_deg),
        ] {
            if !v.is_finite() {
                return Err(Rejection::NonFinite(name));
            }
        }
        if s.status & (base_status::ODOMETRY_FAULT | base_status::GYRO_FAULT | base_status::TILT_FAULT) != 0 {
            return Err(Rejection::DeviceFault(s.status));
        }
        let m = self.settings.max_tilt_deg;
        for (field, value) in [("pitch_deg", s.pitch_deg), ("roll_deg", s.roll_deg)] {
            if value.abs() > m {
                return Err(Rejection::OutOfRange { field, value });
            }
        }
        if s.yaw_rate_dps.abs() > self.settings.max_yaw_rate_dps {
            return Err(Rejection::OutOfRange { field: "yaw_rate_dps", value: s.yaw_rate_dps });
        }
        Ok(())
    }

    fn count(&mut self, r: Rejection) -> Rejection {
        let c = &mut self.counters;
        match r {
            Rejection::NonFinite(_) => c.rejected_non_finite += 1,
            Rejection::OutOfRange { .. } => c.rejected_out_of_range += 1,
            Rejection::DeviceFault(_) => c.rejected_device_fault += 1,
            Rejection::TimeNotIncreasing { .. } => c.rejected_time += 1,
            Rejection::DistanceJump { .. } | Rejection::HeadingJump { .. } => c.rejected_jump += 1,
        }
        tracing::debug!(reason = %r, "base sample rejected");
        r
    }

    /// Integrates one sample taken at host time `stamp_ns` (CLOCK_MONOTONIC,
    /// or simulated time offline) and returns the new pose.
    pub fn update(&mut self, s: &BaseSample, stamp_ns: u64) -> Result<PoseStamped, Rejection> {
        if let Err(r) = self.check(s) {
            return Err(self.count(r));
        }
        if self.resuming {
            self.resuming = false;
            if let Some(saved) = self.last {
                match self.continuity(&saved, s, stamp_ns) {
                    Ok(()) => return Ok(self.integrate_gap(&saved, s, stamp_ns)),
                    Err(why) => {
                        self.reanchor_after_resume(why, stamp_ns);
                        return Ok(self.adopt_zeros(s, stamp_ns));
                    }
                }
            }
        }
        let Some(last) = self.last else {
            // First sample: it defines where the gyro's zero and the odometry's
            // zero sit in the world.
            return Ok(self.adopt_zeros(s, stamp_ns));
        };
        if s.device_time_us <= last.device_time_us {
            if last.device_time_us - s.device_time_us > self.settings.restart_backstep_us {
                // The base restarted: its odometry and gyro zeros moved. Keep
                // the pose, re-anchor the sensors to it.
                tracing::warn!(seq = s.seq, "robot base restarted; dead reckoning re-anchored");
                self.counters.device_restarts += 1;
                return Ok(self.adopt_zeros(s, stamp_ns));
            }
            let r = Rejection::TimeNotIncreasing { now_us: s.device_time_us, last_us: last.device_time_us };
            return Err(self.count(r));
        }
        let dt_s = (s.device_time_us - last.device_time_us) as f64 * 1e-6;
        let delta_m = s.distance_m - last.distance_m;
        if delta_m.abs() > self.settings.max_speed_mps * dt_s + 0.01 {
            return Err(self.count(Rejection::DistanceJump { delta_m, dt_s }));
        }
        let gyro_deg = last.gyro_deg + wrap_deg(s.heading_deg - wrap_deg(last.gyro_deg));
        let dtheta = gyro_deg - last.gyro_deg;
        if dtheta.abs() > self.settings.max_yaw_rate_dps * dt_s + 1.0 {
            return Err(self.count(Rejection::HeadingJump { delta_deg: dtheta, dt_s }));
        }
        let gap = s.seq.wrapping_sub(last.seq).wrapping_sub(1);
        if gap > 0 && gap < u32::MAX / 2 {
            self.counters.seq_gaps += u64::from(gap);
        }
        Ok(self.step(&last, s, gyro_deg, delta_m, dt_s, stamp_ns))
    }

    /// Takes `s`'s odometry and gyro readings to be the current pose (the
    /// start pose, or the pose kept across a restart of the base).
    fn adopt_zeros(&mut self, s: &BaseSample, stamp_ns: u64) -> PoseStamped {
        self.heading_offset_deg = self.heading_deg - s.heading_deg;
        self.anchor(s, s.heading_deg);
        self.stamp_ns = self.stamp_ns.max(stamp_ns);
        self.counters.accepted += 1;
        self.pose(true)
    }

    /// Whether `s`, the first sample after a resume, continues the saved
    /// readings `saved` (module docs, "Across a restart").
    fn continuity(&self, saved: &Anchor, s: &BaseSample, stamp_ns: u64) -> Result<(), Discontinuity> {
        if s.device_time_us <= saved.device_time_us {
            return Err(Discontinuity::DeviceClockWentBack {
                saved_us: saved.device_time_us,
                now_us: s.device_time_us,
            });
        }
        let Some(host_ns) = stamp_ns.checked_sub(self.stamp_ns) else {
            return Err(Discontinuity::HostClockWentBack);
        };
        let device_us = s.device_time_us - saved.device_time_us;
        let host_us = host_ns / 1000;
        let slack_us = self.settings.resume_clock_slack_us + host_us / 100;
        if device_us.abs_diff(host_us) > slack_us {
            return Err(Discontinuity::ClockMismatch {
                device_s: device_us as f64 * 1e-6,
                host_s: host_us as f64 * 1e-6,
            });
        }
        let dt_s = device_us as f64 * 1e-6;
        let delta_m = s.distance_m - saved.distance_m;
        if delta_m.abs() > self.settings.max_speed_mps * dt_s + 0.01 {
            return Err(Discontinuity::DistanceJump { delta_m, dt_s });
        }
        let delta_deg = wrap_deg(s.heading_deg - wrap_deg(saved.gyro_deg));
        if delta_deg.abs() > self.settings.max_yaw_rate_dps * dt_s + 1.0 {
            return Err(Discontinuity::HeadingJump { delta_deg, dt_s });
        }
        Ok(())
    }

    /// Books the first sample after a resume that continues the saved
    /// readings: the whole gap as one step.
    fn integrate_gap(&mut self, saved: &Anchor, s: &BaseSample, stamp_ns: u64) -> PoseStamped {
        let dt_s = (s.device_time_us - saved.device_time_us) as f64 * 1e-6;
        let delta_m = s.distance_m - saved.distance_m;
        let gyro_deg = saved.gyro_deg + wrap_deg(s.heading_deg - wrap_deg(saved.gyro_deg));
        let turn_deg = gyro_deg - saved.gyro_deg;
        let pose = self.step(saved, s, gyro_deg, delta_m, dt_s, stamp_ns);
        self.resume_outcome = Some(ResumeOutcome::Continued { gap_s: dt_s, delta_m, turn_deg });
        tracing::info!(
            gap_ms = (dt_s * 1e3).round(),
            missed_samples = s.seq.wrapping_sub(saved.seq).wrapping_sub(1),
            delta_m,
            turn_deg,
            x_m = pose.x_m,
            y_m = pose.y_m,
            heading_deg = pose.heading_deg,
            "dead reckoning resumed: the base's readings continued across the gap"
        );
        pose
    }

    /// The first sample after a resume does not continue the saved
    /// readings: the saved pose becomes the origin of the base's new zeros.
    fn reanchor_after_resume(&mut self, why: Discontinuity, stamp_ns: u64) {
        let host_gap_s = stamp_ns.saturating_sub(self.stamp_ns) as f64 * 1e-9;
        tracing::warn!(
            reason = %why,
            host_gap_ms = (host_gap_s * 1e3).round(),
            x_m = self.x_m,
            y_m = self.y_m,
            heading_deg = self.heading_deg,
            "dead reckoning resumed at the saved pose as the new origin; motion during the gap is lost"
        );
        self.counters.device_restarts += 1;
        self.resume_outcome = Some(ResumeOutcome::Reanchored { why, host_gap_s });
        self.last = None;
        self.speed_mps = 0.0;
    }

    /// Integrates one checked step from `last` to `s` (module docs).
    fn step(
        &mut self,
        last: &Anchor,
        s: &BaseSample,
        gyro_deg: f64,
        delta_m: f64,
        dt_s: f64,
        stamp_ns: u64,
    ) -> PoseStamped {
        let theta_mid = (last.gyro_deg + gyro_deg) / 2.0 + self.heading_offset_deg;
        let alpha_mid = (last.pitch_deg + s.pitch_deg) / 2.0;
        let (st, ct) = theta_mid.to_radians().sin_cos();
        let (sa, ca) = alpha_mid.to_radians().sin_cos();
        self.x_m += delta_m * ca * ct;
        self.y_m += delta_m * ca * st;
        self.z_m += delta_m * sa;

        self.elapsed_s += dt_s;
        self.path_m += delta_m.abs();
        let sigma_theta_rad = (self.settings.gyro_drift_dps * self.elapsed_s).to_radians();
        self.sigma_cross_m += delta_m.abs() * sigma_theta_rad;

        let k = (dt_s / self.settings.speed_filter_s).min(1.0);
        self.speed_mps += k * (delta_m / dt_s - self.speed_mps);
        self.yaw_rate_dps = s.yaw_rate_dps;
        self.anchor(s, gyro_deg);
        self.stamp_ns = self.stamp_ns.max(stamp_ns);
        self.counters.accepted += 1;
        self.pose(true)
    }

    fn anchor(&mut self, s: &BaseSample, gyro_deg: f64) {
        self.last = Some(Anchor {
            seq: s.seq,
            device_time_us: s.device_time_us,
            distance_m: s.distance_m,
            gyro_deg,
            pitch_deg: s.pitch_deg,
        });
        self.heading_deg = gyro_deg + self.heading_offset_deg;
        self.pitch_deg = s.pitch_deg;
        self.roll_deg = s.roll_deg;
    }

    /// The current pose. `valid` = odometry is being received (the caller
    /// clears it when the base has gone silent).
    pub fn pose(&mut self, valid: bool) -> PoseStamped {
        self.seq += 1;
        let sigma_along = self.settings.odometry_sigma_rel * self.path_m;
        let mut flags = 0;
        if valid && self.last.is_some() {
            flags |= pose_flags::VALID;
        }
        if self.speed_mps.abs() < 0.005 && self.yaw_rate_dps.abs() < 0.5 {
            flags |= pose_flags::STATIONARY;
        }
        PoseStamped {
            seq: self.seq,
            stamp_ns: self.stamp_ns,
            x_m: self.x_m,
            y_m: self.y_m,
            z_m: self.z_m,
            heading_deg: self.heading_deg,
            pitch_deg: self.pitch_deg,
            roll_deg: self.roll_deg,
            linear_velocity_mps: self.speed_mps,
            angular_velocity_dps: self.yaw_rate_dps,
            position_sigma_m: sigma_along.hypot(self.sigma_cross_m),
            heading_sigma_deg: self.settings.gyro_drift_dps * self.elapsed_s,
            flags,
            _reserved: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT_US: u64 = 10_000;

    fn sample(i: u32, distance_m: f64, heading_deg: f64, pitch_deg: f64) -> BaseSample {
        BaseSample {
            seq: i,
            device_time_us: 1_000 + u64::from(i) * DT_US,
            distance_m,
            heading_deg: wrap_deg(heading_deg),
            yaw_rate_dps: 0.0,
            pitch_deg,
            roll_deg: 0.0,
            status: 0,
        }
    }

    fn reckoner(start: StartPose) -> DeadReckoner {
        DeadReckoner::new(DeadReckoningSettings::default(), start)
    }

    fn stamp(i: u32) -> u64 {
        5_000_000_000 + u64::from(i) * DT_US * 1000
    }

    #[test]
    fn straight_line_at_30_degrees() {
        // 0.25 m/s for 8 s along a gyro heading of 30° (gyro zero at world 0).
        let mut r = reckoner(StartPose { heading_deg: 30.0, ..Default::default() });
        let mut last = None;
        for i in 0..=800u32 {
            let d = 0.25 * f64::from(i) * 0.01;
            last = Some(r.update(&sample(i, d, 30.0, 0.0), stamp(i)).unwrap());
        }
        let p = last.unwrap();
        // 2 m along 30°: (1.7321, 1.0).
        assert!((p.x_m - 3f64.sqrt()).abs() < 1e-9, "{p:?}");
        assert!((p.y_m - 1.0).abs() < 1e-9, "{p:?}");
        assert!(p.z_m.abs() < 1e-12);
        assert!((p.linear_velocity_mps - 0.25).abs() < 1e-6);
        assert_eq!(p.stamp_ns, stamp(800));
        assert_ne!(p.flags & pose_flags::VALID, 0);
        assert_eq!(p.flags & pose_flags::STATIONARY, 0);
        // σ: 1 % of 2 m along track, growing.
        assert!(p.position_sigma_m >= 0.02 && p.position_sigma_m < 0.021, "{}", p.position_sigma_m);
        assert!((p.heading_sigma_deg - 0.08).abs() < 1e-9);
    }

    #[test]
    fn quarter_circle_turn_ends_where_geometry_says() {
        // Radius 1 m, 90° left turn from heading 0 over 2 s: ends at (1, 1),
        // heading 90°; the gyro zero is arbitrary (starts at 170°, wraps).
        let mut r = reckoner(StartPose::default());
        let n = 2000u32;
        let mut p = None;
        for i in 0..=n {
            let f = f64::from(i) / f64::from(n);
            let turn = 90.0 * f;
            let mut s = sample(i, std::f64::consts::FRAC_PI_2 * f, 170.0 + turn, 0.0);
            s.device_time_us = 1_000 + u64::from(i) * 1_000;
            s.yaw_rate_dps = 45.0;
            p = Some(r.update(&s, stamp(i)).unwrap());
        }
        let p = p.unwrap();
        assert!((p.x_m - 1.0).abs() < 1e-5, "{p:?}");
        assert!((p.y_m - 1.0).abs() < 1e-5, "{p:?}");
        assert!((p.heading_deg - 90.0).abs() < 1e-9, "{p:?}");
        assert_eq!(p.angular_velocity_dps, 45.0);
    }

    #[test]
    fn slope_climbs_distance_times_sin_pitch() {
        // 3 m up a 10° slope: z = 3 sin 10° = 0.5209 m, x = 3 cos 10° = 2.9544 m.
        let mut r = reckoner(StartPose::default());
        let mut p = None;
        for i in 0..=300u32 {
            p = Some(r.update(&sample(i, 0.01 * f64::from(i), 0.0, 10.0), stamp(i)).unwrap());
        }
        let p = p.unwrap();
        assert!((p.z_m - 0.520_944_533).abs() < 1e-6, "{p:?}");
        assert!((p.x_m - 2.954_423_259).abs() < 1e-6, "{p:?}");
        assert_eq!(p.pitch_deg, 10.0);
    }

    #[test]
    fn nan_and_garbage_are_rejected_counted_and_do_not_move_the_pose() {
        let mut r = reckoner(StartPose::default());
        r.update(&sample(0, 0.0, 0.0, 0.0), stamp(0)).unwrap();
        r.update(&sample(1, 0.01, 0.0, 0.0), stamp(1)).unwrap();
        let mut bad = sample(2, f64::NAN, 0.0, 0.0);
        assert_eq!(r.update(&bad, stamp(2)), Err(Rejection::NonFinite("distance_m")));
        bad = sample(2, 0.02, 0.0, f64::INFINITY);
        assert_eq!(r.update(&bad, stamp(2)), Err(Rejection::NonFinite("pitch_deg")));
        bad = sample(2, 5.0, 0.0, 0.0); // 5 m in 10 ms
        assert!(matches!(r.update(&bad, stamp(2)), Err(Rejection::DistanceJump { .. })));
        bad = sample(2, 0.02, 45.0, 0.0); // 45° in 10 ms
        assert!(matches!(r.update(&bad, stamp(2)), Err(Rejection::HeadingJump { .. })));
        bad = sample(2, 0.02, 0.0, 75.0);
        assert!(matches!(r.update(&bad, stamp(2)), Err(Rejection::OutOfRange { field: "pitch_deg", .. })));
        bad = sample(1, 0.02, 0.0, 0.0); // same device time again
        assert!(matches!(r.update(&bad, stamp(2)), Err(Rejection::TimeNotIncreasing { .. })));
        bad = sample(2, 0.02, 0.0, 0.0);
        bad.status = base_status::GYRO_FAULT;
        assert!(matches!(r.update(&bad, stamp(2)), Err(Rejection::DeviceFault(_))));
        let c = r.counters();
        assert_eq!(c.rejected(), 7);
        assert_eq!(c.accepted, 2);
        let p = r.update(&sample(3, 0.03, 0.0, 0.0), stamp(3)).unwrap();
        assert!((p.x_m - 0.03).abs() < 1e-12, "{p:?}");
        assert_eq!(r.counters().seq_gaps, 1);
    }

    #[test]
    fn restarted_base_is_re_anchored() {
        let mut r = reckoner(StartPose::default());
        for i in 0..=100u32 {
            r.update(&sample(i, 0.01 * f64::from(i), 0.0, 0.0), stamp(i)).unwrap();
        }
        // The base restarts: time, distance and gyro zero all reset.
        let mut s = sample(0, 0.0, 50.0, 0.0);
        s.device_time_us = 10;
        r.update(&s, stamp(101)).unwrap();
        let mut s = sample(1, 0.5, 50.0, 0.0);
        s.device_time_us = 500_010;
        let p = r.update(&s, stamp(102)).unwrap();
        assert_eq!(r.counters().device_restarts, 1);
        assert!((p.x_m - 1.5).abs() < 1e-9, "{p:?}");
        assert!(p.y_m.abs() < 1e-9);
        assert!(p.heading_deg.abs() < 1e-9);
    }

    /// Drives 0.25 m/s along gyro heading 30° (world 30°) for samples `range`.
    fn drive_30(r: &mut DeadReckoner, range: std::ops::RangeInclusive<u32>) -> PoseStamped {
        let mut last = None;
        for i in range {
            last = Some(r.update(&sample(i, 0.25 * f64::from(i) * 0.01, 30.0, 0.0), stamp(i)).unwrap());
        }
        last.unwrap()
    }

    #[test]
    fn snapshot_exists_only_once_a_sample_was_booked() {
        let mut r = reckoner(StartPose::default());
        assert_eq!(r.snapshot(), None);
        r.update(&sample(0, 0.0, 0.0, 0.0), stamp(0)).unwrap();
        let s = r.snapshot().unwrap();
        assert_eq!((s.anchor.seq, s.anchor.device_time_us, s.stamp_ns), (0, 1_000, stamp(0)));
    }

    #[test]
    fn resume_continues_from_the_saved_pose_plus_the_readings_delta() {
        // The straight 2 m along 30° of straight_line_at_30_degrees, with the
        // process killed after 3 s and back 2 s later: the end is still
        // (√3, 1), and σ keeps growing from where it was.
        let mut before = reckoner(StartPose { heading_deg: 30.0, ..Default::default() });
        let p = drive_30(&mut before, 0..=300);
        assert!((p.x_m - 0.75 * 30f64.to_radians().cos()).abs() < 1e-9, "{p:?}");
        let snap = before.snapshot().unwrap();
        let mut after = DeadReckoner::resume(DeadReckoningSettings::default(), &snap);
        assert_eq!(after.snapshot(), Some(snap), "nothing moves before the first new sample");
        let first = drive_30(&mut after, 500..=500);
        // 1.25 m after 5 s, no jump back to the start.
        assert!((first.x_m - 1.25 * 30f64.to_radians().cos()).abs() < 1e-9, "{first:?}");
        assert!((first.y_m - 0.625).abs() < 1e-9, "{first:?}");
        let Some(ResumeOutcome::Continued { gap_s, delta_m, turn_deg }) = after.resume_outcome() else {
            panic!("{:?}", after.resume_outcome())
        };
        assert!((gap_s - 2.0).abs() < 1e-9 && (delta_m - 0.5).abs() < 1e-9 && turn_deg == 0.0);
        let p = drive_30(&mut after, 501..=800);
        assert!((p.x_m - 3f64.sqrt()).abs() < 1e-9, "{p:?}");
        assert!((p.y_m - 1.0).abs() < 1e-9, "{p:?}");
        assert!((p.heading_deg - 30.0).abs() < 1e-12);
        assert!((p.heading_sigma_deg - 0.08).abs() < 1e-9, "σ_θ = drift · 8 s: {}", p.heading_sigma_deg);
        assert!(p.position_sigma_m >= 0.02 && p.position_sigma_m < 0.021, "{}", p.position_sigma_m);
        assert!(p.seq > snap.pose_seq);
        let c = after.counters();
        assert_eq!((c.seq_gaps, c.device_restarts, c.rejected()), (0, 0, 0), "the gap is not lost samples");
    }

    #[test]
    fn resume_across_a_turn_integrates_the_gap_as_a_chord() {
        // quarter_circle_turn_ends_where_geometry_says, killed from 40 % to
        // 50 % of the turn: 9° of the arc become one step along its mid-point
        // heading, R·(Δθ − 2 sin(Δθ/2)) = 1.6e-4 m too long for R = 1 m.
        let n = 2000u32;
        let turn = |i: u32| {
            let f = f64::from(i) / f64::from(n);
            let mut s = sample(i, std::f64::consts::FRAC_PI_2 * f, 170.0 + 90.0 * f, 0.0);
            s.device_time_us = 1_000 + u64::from(i) * 1_000;
            s.yaw_rate_dps = 45.0;
            (s, 5_000_000_000 + u64::from(i) * 1_000_000)
        };
        let mut before = reckoner(StartPose::default());
        for i in 0..=800 {
            let (s, t) = turn(i);
            before.update(&s, t).unwrap();
        }
        let mut after = DeadReckoner::resume(DeadReckoningSettings::default(), &before.snapshot().unwrap());
        let mut p = None;
        for i in 1000..=n {
            let (s, t) = turn(i);
            p = Some(after.update(&s, t).unwrap());
        }
        let p = p.unwrap();
        let dtheta = 9f64.to_radians();
        let chord_error = dtheta - 2.0 * (dtheta / 2.0).sin();
        let err = (p.x_m - 1.0).hypot(p.y_m - 1.0);
        assert!(err < 1.2 * chord_error + 1e-5, "{p:?}: {err} m off (chord error {chord_error} m)");
        assert!((p.heading_deg - 90.0).abs() < 1e-9, "the gyro heading continues exactly: {p:?}");
    }

    fn resumed_at_3_s() -> (DeadReckoner, ReckonerSnapshot) {
        let mut before = reckoner(StartPose { x_m: 5.0, y_m: -1.0, z_m: 0.0, heading_deg: 30.0 });
        drive_30(&mut before, 0..=300);
        let snap = before.snapshot().unwrap();
        (DeadReckoner::resume(DeadReckoningSettings::default(), &snap), snap)
    }

    #[test]
    fn a_base_restarted_meanwhile_makes_the_saved_pose_the_origin() {
        let (mut r, snap) = resumed_at_3_s();
        // The base rebooted while the process was down: its clock, odometry
        // and gyro start from 0 again (gyro zero now at world 30° − 50°).
        let mut s = sample(0, 0.0, 50.0, 0.0);
        s.device_time_us = 200_000;
        let p = r.update(&s, stamp(400)).unwrap();
        assert_eq!((p.x_m, p.y_m, p.heading_deg), (snap.x_m, snap.y_m, 30.0));
        assert!(matches!(
            r.resume_outcome(),
            Some(ResumeOutcome::Reanchored {
                why: Discontinuity::DeviceClockWentBack { saved_us: 3_001_000, now_us: 200_000 },
                ..
            })
        ));
        assert_eq!(r.counters().device_restarts, 1);
        // 1 m more on the new counters: along the saved heading of 30°.
        let mut s = sample(1, 1.0, 50.0, 0.0);
        s.device_time_us = 4_200_000;
        let p = r.update(&s, stamp(800)).unwrap();
        assert!((p.x_m - (snap.x_m + 30f64.to_radians().cos())).abs() < 1e-9, "{p:?}");
        assert!((p.y_m - (snap.y_m + 0.5)).abs() < 1e-9, "{p:?}");
        assert!((p.heading_deg - 30.0).abs() < 1e-9);
    }

    #[test]
    fn readings_that_do_not_fit_the_time_passed_are_a_restarted_base() {
        // The base's clock ran 100 s while the host saw 2 s: another boot.
        let (mut r, snap) = resumed_at_3_s();
        let mut s = sample(77, 0.0, 0.0, 0.0);
        s.device_time_us = 103_000_000;
        let p = r.update(&s, stamp(500)).unwrap();
        assert!(matches!(
            r.resume_outcome(),
            Some(ResumeOutcome::Reanchored { why: Discontinuity::ClockMismatch { .. }, .. })
        ));
        assert_eq!((p.x_m, p.y_m), (snap.x_m, snap.y_m));

        // Clock fits, but 10 m in 2 s is not this robot's odometry.
        let (mut r, _) = resumed_at_3_s();
        let p = r.update(&sample(500, 10.0, 30.0, 0.0), stamp(500)).unwrap();
        assert!(matches!(
            r.resume_outcome(),
            Some(ResumeOutcome::Reanchored { why: Discontinuity::DistanceJump { .. }, .. })
        ));
        assert_eq!((p.x_m, p.y_m), (snap.x_m, snap.y_m));

        // The host clock is behind the saved stamp: the host rebooted.
        let (mut r, _) = resumed_at_3_s();
        r.update(&sample(500, 1.25, 30.0, 0.0), 1_000).unwrap();
        assert!(matches!(
            r.resume_outcome(),
            Some(ResumeOutcome::Reanchored { why: Discontinuity::HostClockWentBack, .. })
        ));

        // Within the slack (stale bytes, stamp error): the same base.
        let (mut r, _) = resumed_at_3_s();
        r.update(&sample(500, 1.25, 30.0, 0.0), stamp(500) + 900_000_000).unwrap();
        assert!(matches!(r.resume_outcome(), Some(ResumeOutcome::Continued { .. })));
    }

    #[test]
    fn resume_through_the_state_file_text() {
        let (_, snap) = resumed_at_3_s();
        let text = crate::state_file::encode(&snap);
        let back = crate::state_file::decode(text.as_bytes()).unwrap();
        let mut a = DeadReckoner::resume(DeadReckoningSettings::default(), &snap);
        let mut b = DeadReckoner::resume(DeadReckoningSettings::default(), &back);
        assert_eq!(drive_30(&mut a, 400..=600), drive_30(&mut b, 400..=600));
    }

    #[test]
    fn standing_still_is_flagged_and_sigma_only_grows_in_heading() {
        let mut r = reckoner(StartPose { x_m: 1.0, y_m: 2.0, z_m: 0.0, heading_deg: -90.0 });
        let mut p = None;
        for i in 0..=100u32 {
            p = Some(r.update(&sample(i, 0.0, 12.0, 0.0), stamp(i)).unwrap());
        }
        let p = p.unwrap();
        assert_ne!(p.flags & pose_flags::STATIONARY, 0);
        assert_eq!((p.x_m, p.y_m, p.heading_deg), (1.0, 2.0, -90.0));
        assert_eq!(p.position_sigma_m, 0.0);
        assert!((p.heading_sigma_deg - 0.01).abs() < 1e-9);
    }
}
