//! A periodic drive for steady-state measurements (no-alloc test, bench):
//! the robot drives back and forth over 0.6 m at ≤ 0.24 m/s with the scanner
//! at −45° (or, [`Nodding`], the table nodding between −10° and −40° as in
//! the bundled obstacle course, so each scan lands on cells the last one did
//! not), over a floor with boxes, with range noise and pulse noise; one loop
//! of scans and state samples is generated up front, and replayed with
//! consecutive sequence numbers and shifted times, so the replay costs only
//! copies.
#![allow(dead_code)]

use super::{Motion, Noise, Rng, SCAN_PERIOD_NS, Scene, make_scan};
use bytemuck::Zeroable;
use tilt3d_config::MountConfig;
use tilt3d_mapper::Mapper;
use tilt3d_shared_types::{PoseStamped, ScanPacket, TurntableState, pose_flags, turntable_flags};

pub const LOOP_SCANS: u64 = 200; // 8 s

pub struct BackAndForth;

impl BackAndForth {
    fn x(t: f64) -> (f64, f64) {
        let w = 2.0 * std::f64::consts::PI / (LOOP_SCANS as f64 * SCAN_PERIOD_NS as f64 * 1e-9);
        (0.3 * (1.0 - (w * t).cos()), 0.3 * w * (w * t).sin())
    }
}

impl Motion for BackAndForth {
    fn pose(&self, t_ns: u64) -> PoseStamped {
        let (x, v) = Self::x(t_ns as f64 * 1e-9);
        PoseStamped {
            stamp_ns: t_ns,
            x_m: x,
            heading_deg: 0.0,
            linear_velocity_mps: v,
            flags: pose_flags::VALID,
            ..PoseStamped::zeroed()
        }
    }
    fn table(&self, t_ns: u64) -> TurntableState {
        TurntableState { stamp_ns: t_ns, pitch_deg: -45.0, flags: turntable_flags::SETTLED, ..TurntableState::zeroed() }
    }
}

/// [`BackAndForth`] with the table nodding: pitch −25° ± 15°, four nods
/// per loop (0.5 Hz, peak rate 47 °/s).
pub struct Nodding;

impl Motion for Nodding {
    fn pose(&self, t_ns: u64) -> PoseStamped {
        BackAndForth.pose(t_ns)
    }
    fn table(&self, t_ns: u64) -> TurntableState {
        let w = 2.0 * std::f64::consts::PI * 4.0 / (LOOP_SCANS as f64 * SCAN_PERIOD_NS as f64 * 1e-9);
        let t = t_ns as f64 * 1e-9;
        TurntableState {
            stamp_ns: t_ns,
            pitch_deg: -25.0 + 15.0 * (w * t).sin(),
            pitch_rate_dps: 15.0 * w * (w * t).cos(),
            flags: turntable_flags::MOVING,
            ..TurntableState::zeroed()
        }
    }
}

pub struct Steady {
    pub scans: Vec<ScanPacket>,
    /// State samples falling before each scan's receive time (after the previous one's).
    pub tables: Vec<Vec<TurntableState>>,
    pub poses: Vec<Vec<PoseStamped>>,
    pub k: u64,
}

pub fn scene() -> Scene {
    Scene { boxes: vec![[1.2, 1.5, -0.5, -0.2, 0.12], [1.0, 1.3, 0.6, 0.9, 0.3], [1.4, 1.6, 2.0, 2.4, 0.06]] }
}

impl Steady {
    pub fn new(mount: &MountConfig) -> Self {
        Self::with_motion(mount, &BackAndForth)
    }

    /// The loop of `m`'s scans and state samples.
    pub fn with_motion(mount: &MountConfig, m: &impl Motion) -> Self {
        let scene = scene();
        let mut rng = Rng(0x5eed);
        let noise = Noise { sigma_cm: 1.0, pulse_rate: 0.001 };
        let (mut scans, mut tables, mut poses) = (Vec::new(), Vec::new(), Vec::new());
        let (mut next_t, mut next_p) = (0u64, 0u64);
        for i in 0..LOOP_SCANS {
            let s = make_scan(&scene, mount, m, i, i * SCAN_PERIOD_NS, noise, &mut rng);
            // Within one loop the states cover up to the last scan's receive time;
            // states are generated at loop-relative times.
            let until = s.host_receive_stamp_ns.min(LOOP_SCANS * SCAN_PERIOD_NS - 1);
            let mut t = Vec::new();
            while next_t <= until {
                t.push(m.table(next_t));
                next_t += 5_000_000;
            }
            let mut p = Vec::new();
            while next_p <= until {
                p.push(m.pose(next_p));
                next_p += 10_000_000;
            }
            scans.push(s);
            tables.push(t);
            poses.push(p);
        }
        Self { scans, tables, poses, k: 0 }
    }

    /// Feeds the next scan (and its states) to `mapper`; no allocation.
    pub fn step(&mut self, mapper: &mut Mapper) -> Option<tilt3d_mapper::GridScanStats> {
        let i = (self.k % LOOP_SCANS) as usize;
        let shift = (self.k / LOOP_SCANS) * LOOP_SCANS * SCAN_PERIOD_NS;
        for t in &self.tables[i] {
            let mut t = *t;
            t.stamp_ns += shift;
            let _ = mapper.push_turntable(&t);
        }
        for p in &self.poses[i] {
            let mut p = *p;
            p.stamp_ns += shift;
            let _ = mapper.push_pose(&p);
        }
        let mut s = self.scans[i];
        s.seq = self.k;
        s.first_beam_stamp_ns += shift;
        s.last_beam_stamp_ns += shift;
        s.host_receive_stamp_ns += shift;
        s.publish_stamp_ns += shift;
        self.k += 1;
        mapper.process_scan(&s).map(|r| r.grid)
    }
}
