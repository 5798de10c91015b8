//! Synthetic scenes for the mapper's integration tests and benchmark: a
//! floor at z = 0 with axis-aligned boxes, ranges cast along each beam at the
//! beam's own time (the literal Eq. 2/6 homogeneous products of
//! `frames::*_homogeneous`, not the pipeline's fast path), optional Gaussian
//! noise, pulse noise and mixed pixels.
#![allow(dead_code)]

use bytemuck::Zeroable;
use nalgebra::{Vector3, Vector4};
use tilt3d_config::MountConfig;
use tilt3d_mapper::frames::{WorldPose, robot_to_world_homogeneous, scanner_to_robot_homogeneous};
use tilt3d_mapper::{Mapper, ScanReport};
use tilt3d_shared_types::{
    NO_ECHO_OUT_OF_RANGE, PoseStamped, RangeUnit, ScanPacket, TurntableState, pose_flags, turntable_flags,
};

/// xorshift64* with Box–Muller.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn gauss(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// Floor + boxes [x0, x1, y0, y1, height] (metres).
#[derive(Clone, Default)]
pub struct Scene {
    pub boxes: Vec<[f64; 5]>,
}

impl Scene {
    /// Distance along unit `d` from `o` to the first surface, if within `max`.
    pub fn cast(&self, o: Vector3<f64>, d: Vector3<f64>, max: f64) -> Option<f64> {
        let mut best = if d.z < -1e-12 { -o.z / d.z } else { f64::INFINITY };
        for b in &self.boxes {
            let lo = [b[0], b[2], 0.0];
            let hi = [b[1], b[3], b[4]];
            let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
            let mut hit = true;
            for k in 0..3 {
                if d[k].abs() < 1e-15 {
                    if o[k] < lo[k] || o[k] > hi[k] {
                        hit = false;
                        break;
                    }
                } else {
                    let (a, c) = ((lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]);
                    t0 = t0.max(a.min(c));
                    t1 = t1.min(a.max(c));
                }
            }
            if hit && t0 <= t1 && t0 > 0.0 {
                best = best.min(t0);
            }
        }
        (best.is_finite() && best <= max).then_some(best)
    }
}

/// How the robot and table move over time.
pub trait Motion {
    fn pose(&self, t_ns: u64) -> PoseStamped;
    fn table(&self, t_ns: u64) -> TurntableState;
}

/// Straight drive along +x at `speed_mps` from `x0_m`, table holding pan/pitch,
/// or nodding the pan at `pan_rate_dps`.
#[derive(Clone, Copy)]
pub struct Drive {
    pub x0_m: f64,
    pub y0_m: f64,
    pub heading_deg: f64,
    pub speed_mps: f64,
    pub pan_deg: f64,
    pub pan_rate_dps: f64,
    pub pitch_deg: f64,
}

impl Motion for Drive {
    fn pose(&self, t_ns: u64) -> PoseStamped {
        let t = t_ns as f64 * 1e-9;
        let (s, c) = self.heading_deg.to_radians().sin_cos();
        let d = self.speed_mps * t;
        let mut flags = pose_flags::VALID;
        if self.speed_mps == 0.0 {
            flags |= pose_flags::STATIONARY;
        }
        PoseStamped {
            stamp_ns: t_ns,
            x_m: self.x0_m + c * d,
            y_m: self.y0_m + s * d,
            heading_deg: self.heading_deg,
            linear_velocity_mps: self.speed_mps,
            flags,
            ..PoseStamped::zeroed()
        }
    }
    fn table(&self, t_ns: u64) -> TurntableState {
        let t = t_ns as f64 * 1e-9;
        let flags = if self.pan_rate_dps != 0.0 { turntable_flags::MOVING } else { turntable_flags::SETTLED };
        TurntableState {
            stamp_ns: t_ns,
            pan_deg: self.pan_deg + self.pan_rate_dps * t,
            pitch_deg: self.pitch_deg,
            pan_rate_dps: self.pan_rate_dps,
            flags,
            ..TurntableState::zeroed()
        }
    }
}

/// Noise injected into synthetic ranges.
#[derive(Clone, Copy, Default)]
pub struct Noise {
    pub sigma_cm: f64,
    pub pulse_rate: f64,
}

pub const SCAN_PERIOD_NS: u64 = 40_000_000;

pub mod steady;

/// An LMS291 0.5° scan (361 beams, 2 interlaced revolutions) starting at
/// `t0_ns`, each beam cast at its own time.
pub fn make_scan(
    scene: &Scene,
    mount: &MountConfig,
    motion: &dyn Motion,
    seq: u64,
    t0_ns: u64,
    noise: Noise,
    rng: &mut Rng,
) -> ScanPacket {
    let mut p = ScanPacket::zeroed();
    p.seq = seq;
    p.start_angle_cdeg = -9000;
    p.resolution_cdeg = 50;
    p.field_of_view_deg = 180;
    p.value_count = 361;
    p.interlace = 2;
    p.unit = RangeUnit::Centimetre as u8;
    p.first_beam_stamp_ns = t0_ns;
    p.last_beam_stamp_ns = t0_ns + (p.last_beam_phase() * tilt3d_shared_types::LMS_REVOLUTION_NS as f64) as u64;
    p.host_receive_stamp_ns = p.last_beam_stamp_ns + 15_000_000;
    for j in 0..361 {
        let t = p.beam_stamp_ns(j);
        let ps = motion.pose(t);
        let ts = motion.table(t);
        let wp = WorldPose {
            x_m: ps.x_m,
            y_m: ps.y_m,
            z_m: ps.z_m,
            heading_rad: ps.heading_deg.to_radians(),
            pitch_rad: ps.pitch_deg.to_radians(),
            roll_rad: ps.roll_deg.to_radians(),
        };
        let m = robot_to_world_homogeneous(&wp).unwrap()
            * scanner_to_robot_homogeneous(mount, ts.pan_deg.to_radians(), ts.pitch_deg.to_radians());
        let lam = p.beam_angle_deg(j).to_radians();
        let o = (m * Vector4::new(0.0, 0.0, 0.0, 1.0)).xyz();
        let d = (m * Vector4::new(lam.cos(), lam.sin(), 0.0, 0.0)).xyz();
        p.ranges[j] = match scene.cast(o, d, 80.0) {
            None => NO_ECHO_OUT_OF_RANGE,
            Some(r) => {
                let mut cm = r * 100.0 + noise.sigma_cm * rng.gauss();
                if noise.pulse_rate > 0.0 && rng.uniform() < noise.pulse_rate {
                    cm = 30.0 + rng.uniform() * 3000.0;
                }
                cm.round().clamp(0.0, 8191.0) as u16
            }
        };
    }
    p
}

/// Drives a mapper: states at 200 Hz (table) and 100 Hz (pose), scans every
/// 40 ms, `scans` of them; returns the reports (one scan late, plus flush).
pub struct Runner {
    pub t_ns: u64,
    pub seq: u64,
    pub rng: Rng,
    next_table_ns: u64,
    next_pose_ns: u64,
}

impl Runner {
    pub fn new(seed: u64) -> Self {
        Self { t_ns: 0, seq: 0, rng: Rng(seed | 1), next_table_ns: 0, next_pose_ns: 0 }
    }

    /// Pushes state samples up to and including `until_ns`.
    pub fn push_states(&mut self, mapper: &mut Mapper, motion: &dyn Motion, until_ns: u64) {
        while self.next_table_ns <= until_ns {
            mapper.push_turntable(&motion.table(self.next_table_ns)).unwrap();
            self.next_table_ns += 5_000_000;
        }
        while self.next_pose_ns <= until_ns {
            mapper.push_pose(&motion.pose(self.next_pose_ns)).unwrap();
            self.next_pose_ns += 10_000_000;
        }
    }

    /// One 40 ms cycle: states covering the scan, then the scan.
    pub fn step(
        &mut self,
        mapper: &mut Mapper,
        scene: &Scene,
        motion: &dyn Motion,
        noise: Noise,
    ) -> Option<ScanReport> {
        let scan = make_scan(scene, &mapper.config().mount, motion, self.seq, self.t_ns, noise, &mut self.rng);
        self.push_states(mapper, motion, scan.host_receive_stamp_ns);
        self.seq += 1;
        self.t_ns += SCAN_PERIOD_NS;
        mapper.process_scan(&scan).cloned()
    }

    pub fn run(
        &mut self,
        mapper: &mut Mapper,
        scene: &Scene,
        motion: &dyn Motion,
        noise: Noise,
        scans: usize,
    ) -> Vec<ScanReport> {
        let mut out: Vec<ScanReport> = (0..scans).filter_map(|_| self.step(mapper, scene, motion, noise)).collect();
        self.push_states(mapper, motion, self.t_ns);
        out.extend(mapper.flush().cloned());
        out
    }
}
