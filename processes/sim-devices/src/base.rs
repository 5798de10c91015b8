//! Virtual robot base: wheel odometry, gyro, tilt sensor (protocol:
//! `tilt3d_pose::protocol`).
//!
//! [`BaseSensorModel`] turns the simulator's true motion
//! ([`BaseTruthSample`]) into what the base's sensors report, with the
//! scenario's `[robot.noise]` (docs/interfaces.md), seeded and deterministic:
//!
//! - odometry: the true distance since power-up × (1 + `odometry_scale`) — a
//!   systematic scale error, as a wrong wheel diameter gives;
//! - gyro: heading since power-up (its zero is the heading at power-up) plus
//!   `gyro_drift_dps` · t, and the true yaw rate plus the drift;
//! - tilt sensor: true pitch and roll plus independent Gaussian noise of
//!   σ = `tilt_sigma_deg` per sample.
//!
//! It runs offline on simulated time; [`VirtualBase`] streams it at 100 Hz on
//! a pty in CLOCK_MONOTONIC time.

use std::io;
use std::path::Path;
use std::sync::{Arc, Mutex};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use tilt3d_common::clock::{monotonic_ns, sleep_until_ns};
use tilt3d_pose::protocol::BaseSample;
use tilt3d_shared_types::wrap_deg;

use crate::pty::{DeviceControl, DeviceHandle, PtyLink, garbage};
use crate::truth::{BaseTruth, BaseTruthSample};

/// The scenario's `[robot.noise]` (all 0 = perfect dead reckoning).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BaseNoise {
    /// Relative distance error, e.g. 0.01.
    pub odometry_scale: f64,
    /// Heading drift, deg/s.
    pub gyro_drift_dps: f64,
    /// Pitch/roll sensor noise, degrees (1 σ).
    pub tilt_sigma_deg: f64,
}

/// The base's sensors (see module docs).
#[derive(Debug, Clone)]
pub struct BaseSensorModel {
    noise: BaseNoise,
    rng: ChaCha8Rng,
    boot_ns: u64,
    seq: u32,
    zero: Option<(f64, f64)>,
}

impl BaseSensorModel {
    /// Sensors powered up at `boot_ns`, drawing their noise from `rng`
    /// (the simulator passes its `BaseSensors` stream).
    pub fn new(noise: BaseNoise, rng: ChaCha8Rng, boot_ns: u64) -> Self {
        Self { noise, rng, boot_ns, seq: 0, zero: None }
    }

    /// The same, seeded directly.
    pub fn with_seed(noise: BaseNoise, seed: u64, boot_ns: u64) -> Self {
        Self::new(noise, ChaCha8Rng::seed_from_u64(seed), boot_ns)
    }

    pub fn noise(&self) -> BaseNoise {
        self.noise
    }

    /// What the sensors report at `stamp_ns` when the truth is `truth`.
    /// The first reading defines the odometry and gyro zeros.
    pub fn read(&mut self, truth: &BaseTruthSample, stamp_ns: u64) -> BaseSample {
        let (d0, h0) = *self.zero.get_or_insert((truth.distance_m, truth.heading_deg));
        let t_s = stamp_ns.saturating_sub(self.boot_ns) as f64 * 1e-9;
        let drift = self.noise.gyro_drift_dps * t_s;
        let tilt = |rng: &mut ChaCha8Rng, sigma: f64| match Normal::new(0.0, sigma) {
            Ok(n) if sigma > 0.0 => n.sample(rng),
            _ => 0.0,
        };
        let pitch_noise = tilt(&mut self.rng, self.noise.tilt_sigma_deg);
        let roll_noise = tilt(&mut self.rng, self.noise.tilt_sigma_deg);
        self.seq = self.seq.wrapping_add(1);
        BaseSample {
            seq: self.seq,
            device_time_us: stamp_ns.saturating_sub(self.boot_ns) / 1000,
            distance_m: (truth.distance_m - d0) * (1.0 + self.noise.odometry_scale),
            heading_deg: wrap_deg(truth.heading_deg - h0 + drift),
            yaw_rate_dps: truth.yaw_rate_dps + self.noise.gyro_drift_dps,
            pitch_deg: truth.pitch_deg + pitch_noise,
            roll_deg: truth.roll_deg + roll_noise,
            status: 0,
        }
    }
}

/// The virtual base on a pty, streaming samples at a fixed rate.
pub struct VirtualBase {
    handle: DeviceHandle,
    sent: Arc<Mutex<Option<BaseSample>>>,
}

impl VirtualBase {
    /// Streams `model`'s readings of `truth` at `rate_hz` on a pty linked at
    /// `path`. The model's boot time should be CLOCK_MONOTONIC.
    pub fn spawn(path: &Path, truth: Arc<dyn BaseTruth>, mut model: BaseSensorModel, rate_hz: f64) -> io::Result<Self> {
        let period_ns = (1e9 / rate_hz.max(1.0)) as u64;
        let mut next_ns = monotonic_ns() + period_ns;
        let mut rng = ChaCha8Rng::seed_from_u64(0xba5e);
        let sent = Arc::new(Mutex::new(None));
        let last = Arc::clone(&sent);
        let serve = move |link: &mut PtyLink, ctl: &DeviceControl| -> io::Result<()> {
            sleep_until_ns(next_ns);
            let now = monotonic_ns();
            // A late wake-up skips periods instead of bursting to catch up.
            next_ns = (next_ns + period_ns).max(now + period_ns / 2);
            let sample = model.read(&truth.sample_at(now), now);
            if ctl.mute() {
                return Ok(());
            }
            let junk = ctl.take_garbage();
            if junk > 0 {
                link.write_or_drop(&garbage(junk, &mut rng))?;
            }
            match sample.encode() {
                Ok(frame) => link.write_or_drop(frame.as_bytes())?,
                Err(e) => tracing::warn!(error = %e, "virtual base cannot encode its reading"),
            }
            *last.lock().unwrap_or_else(|e| e.into_inner()) = Some(sample);
            Ok(())
        };
        let handle = DeviceHandle::spawn("virtual-base", path, serve)?;
        Ok(Self { handle, sent })
    }

    /// The most recent sample sent.
    pub fn last_sent(&self) -> Option<BaseSample> {
        *self.sent.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Fault injection: disappear / reappear / mute / garbage.
    pub fn device(&self) -> &DeviceHandle {
        &self.handle
    }

    pub fn stop(self) {
        self.handle.stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth(t_s: f64) -> BaseTruthSample {
        BaseTruthSample {
            distance_m: 0.25 * t_s,
            x_m: 0.25 * t_s,
            heading_deg: 170.0 + 2.0 * t_s,
            yaw_rate_dps: 2.0,
            pitch_deg: 5.0,
            roll_deg: -1.0,
            speed_mps: 0.25,
            ..Default::default()
        }
    }

    fn readings(noise: BaseNoise, seed: u64) -> Vec<BaseSample> {
        let mut m = BaseSensorModel::with_seed(noise, seed, 1_000);
        (0..=1000).map(|i| m.read(&truth(f64::from(i) * 0.01), 1_000 + i as u64 * 10_000_000)).collect()
    }

    #[test]
    fn noiseless_sensors_report_the_truth_from_their_zeros() {
        let r = readings(BaseNoise::default(), 1);
        let last = r.last().unwrap();
        assert_eq!(r[0].distance_m, 0.0);
        assert_eq!(r[0].heading_deg, 0.0);
        assert!((last.distance_m - 2.5).abs() < 1e-12);
        assert!((last.heading_deg - 20.0).abs() < 1e-9);
        assert_eq!((last.pitch_deg, last.roll_deg), (5.0, -1.0));
        assert_eq!((last.seq, last.device_time_us), (1001, 10_000_000));
    }

    #[test]
    fn noise_has_the_scenario_size_and_is_deterministic() {
        let noise = BaseNoise { odometry_scale: 0.01, gyro_drift_dps: 0.05, tilt_sigma_deg: 0.1 };
        let r = readings(noise, 7);
        assert_eq!(r, readings(noise, 7));
        assert_ne!(r, readings(noise, 8));
        let last = r.last().unwrap();
        assert!((last.distance_m - 2.525).abs() < 1e-12, "1 % long: {}", last.distance_m);
        assert!((last.heading_deg - 20.5).abs() < 1e-9, "0.05°/s over 10 s: {}", last.heading_deg);
        let pitch_err: Vec<f64> = r.iter().map(|s| s.pitch_deg - 5.0).collect();
        let mean = pitch_err.iter().sum::<f64>() / pitch_err.len() as f64;
        let sd = (pitch_err.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / pitch_err.len() as f64).sqrt();
        assert!(mean.abs() < 0.02 && (sd - 0.1).abs() < 0.01, "mean {mean} sd {sd}");
    }
}
