//! True motion of the simulated robot: the base following its path
//! ([`BaseMotion`], a [`BaseTruth`]) and an ideal turntable profile
//! ([`IdealTurntable`], a [`TurntableTruth`]) used until — and wherever —
//! the stepper model is not in the loop.
//!
//! Time: every `stamp_ns` is on the run's clock; scenario time t = 0 is
//! `epoch_ns` (0 offline, the CLOCK_MONOTONIC start instant online).

use tilt3d_config::{TurntableLimits, TurntableSegment};
use tilt3d_shared_types::wrap_deg;
use tilt3d_sim_devices::{BaseTruth, BaseTruthSample, TurntableTruth};

use crate::frames::pitch_roll_on_plane_deg;
use crate::scenario::Scenario;
use crate::world::Ground;

/// Rate at which the base turns in place towards the next waypoint, deg/s.
pub const BASE_TURN_RATE_DPS: f64 = 45.0;

/// Seconds of scenario time at `stamp_ns`.
pub fn scenario_time_s(stamp_ns: u64, epoch_ns: u64) -> f64 {
    stamp_ns.saturating_sub(epoch_ns) as f64 * 1e-9
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum LegKind {
    /// Turn in place at `at` from one heading to the other (shortest way).
    Turn { at: [f64; 2], from_deg: f64, delta_deg: f64 },
    /// Drive straight from one point to the other.
    Drive { from: [f64; 2], to: [f64; 2], heading_deg: f64 },
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Leg {
    t0_s: f64,
    t1_s: f64,
    /// Distance travelled before the leg.
    dist0_m: f64,
    kind: LegKind,
}

/// The base driving its path: turn in place towards each waypoint at
/// [`BASE_TURN_RATE_DPS`], drive straight to it at `speed_mps`, stop at the
/// last. Height, pitch and roll follow the ground plane under the robot.
#[derive(Debug, Clone, PartialEq)]
pub struct BaseMotion {
    legs: Vec<Leg>,
    ground: Ground,
    start: [f64; 3],
    epoch_ns: u64,
}

impl BaseMotion {
    pub fn from_scenario(s: &Scenario, epoch_ns: u64) -> Self {
        let ground = Ground::new(s.ground.slope_deg, s.ground.slope_dir_deg);
        let mut legs = Vec::new();
        let r = &s.robot;
        if r.speed_mps > 0.0 {
            let (mut pos, mut heading) = ([r.start[0], r.start[1]], r.start[2]);
            let (mut t, mut dist) = (0.0, 0.0);
            for wp in &r.path {
                let (dx, dy) = (wp[0] - pos[0], wp[1] - pos[1]);
                let len = dx.hypot(dy);
                if len < 1e-9 {
                    continue;
                }
                let want = dy.atan2(dx).to_degrees();
                let delta = wrap_deg(want - heading);
                if delta.abs() > 1e-9 {
                    let dt = delta.abs() / BASE_TURN_RATE_DPS;
                    legs.push(Leg {
                        t0_s: t,
                        t1_s: t + dt,
                        dist0_m: dist,
                        kind: LegKind::Turn { at: pos, from_deg: heading, delta_deg: delta },
                    });
                    t += dt;
                }
                let dt = len / r.speed_mps;
                legs.push(Leg {
                    t0_s: t,
                    t1_s: t + dt,
                    dist0_m: dist,
                    kind: LegKind::Drive { from: pos, to: *wp, heading_deg: want },
                });
                t += dt;
                dist += len;
                pos = *wp;
                heading = want;
            }
        }
        Self { legs, ground, start: r.start, epoch_ns }
    }

    /// The true state at scenario time `t_s`.
    pub fn sample_at_s(&self, t_s: f64) -> BaseTruthSample {
        let (x, y, heading, dist, speed, yaw_rate) = self.planar_at(t_s);
        let (pitch, roll) = pitch_roll_on_plane_deg(&self.ground.normal(), heading);
        BaseTruthSample {
            distance_m: dist,
            x_m: x,
            y_m: y,
            z_m: self.ground.height_m(x, y),
            heading_deg: wrap_deg(heading),
            pitch_deg: pitch,
            roll_deg: roll,
            speed_mps: speed,
            yaw_rate_dps: yaw_rate,
        }
    }

    /// (x, y, heading, distance, speed, yaw rate) in the ground plane.
    fn planar_at(&self, t_s: f64) -> (f64, f64, f64, f64, f64, f64) {
        let idx = self.legs.partition_point(|l| l.t1_s <= t_s);
        let (leg, f, moving) = match self.legs.get(idx) {
            Some(l) if t_s >= l.t0_s => (l, (t_s - l.t0_s) / (l.t1_s - l.t0_s), true),
            // Before the first leg cannot happen (it starts at 0); past the
            // last the robot stands at the end of it.
            _ => match self.legs.last() {
                Some(l) => (l, 1.0, false),
                None => return (self.start[0], self.start[1], self.start[2], 0.0, 0.0, 0.0),
            },
        };
        match leg.kind {
            LegKind::Turn { at, from_deg, delta_deg } => {
                let rate = if moving { BASE_TURN_RATE_DPS * delta_deg.signum() } else { 0.0 };
                (at[0], at[1], from_deg + f * delta_deg, leg.dist0_m, 0.0, rate)
            }
            LegKind::Drive { from, to, heading_deg } => {
                let len = (to[0] - from[0]).hypot(to[1] - from[1]);
                let speed = if moving { len / (leg.t1_s - leg.t0_s) } else { 0.0 };
                let x = from[0] + f * (to[0] - from[0]);
                let y = from[1] + f * (to[1] - from[1]);
                (x, y, heading_deg, leg.dist0_m + f * len, speed, 0.0)
            }
        }
    }

    /// Scenario time at which the robot reaches its last waypoint.
    pub fn arrival_s(&self) -> f64 {
        self.legs.last().map_or(0.0, |l| l.t1_s)
    }
}

impl BaseTruth for BaseMotion {
    fn sample_at(&self, stamp_ns: u64) -> BaseTruthSample {
        self.sample_at_s(scenario_time_s(stamp_ns, self.epoch_ns))
    }
}

/// One axis as piecewise-linear keyframes (t_s, angle_deg).
#[derive(Debug, Clone, PartialEq)]
struct AxisTrack {
    keys: Vec<(f64, f64)>,
}

impl AxisTrack {
    fn new(angle: f64) -> Self {
        Self { keys: vec![(0.0, angle)] }
    }

    fn last(&self) -> (f64, f64) {
        *self.keys.last().unwrap_or(&(0.0, 0.0))
    }

    /// Moves towards `target` at `speed_dps`; stops at `until_s` if not there.
    /// Returns the time the move ended.
    fn move_to(&mut self, target: f64, speed_dps: f64, until_s: f64) -> f64 {
        let (t, a) = self.last();
        if t >= until_s {
            return t;
        }
        let dt = (target - a).abs() / speed_dps;
        if t + dt <= until_s {
            if dt > 0.0 {
                self.keys.push((t + dt, target));
            }
            t + dt
        } else {
            self.keys.push((until_s, a + (target - a).signum() * speed_dps * (until_s - t)));
            until_s
        }
    }

    fn hold_until(&mut self, until_s: f64) {
        let (t, a) = self.last();
        if until_s > t {
            self.keys.push((until_s, a));
        }
    }

    /// Back and forth between `lo` and `hi`, `lo` first, until `until_s`.
    fn oscillate(&mut self, lo: f64, hi: f64, speed_dps: f64, until_s: f64) {
        if hi - lo <= 0.0 {
            self.move_to(lo, speed_dps, until_s);
            self.hold_until(until_s);
            return;
        }
        let mut target = lo;
        while self.last().0 < until_s {
            self.move_to(target, speed_dps, until_s);
            target = if target == lo { hi } else { lo };
        }
    }

    /// (angle, rate) at `t_s`.
    fn at(&self, t_s: f64) -> (f64, f64) {
        let k = self.keys.partition_point(|&(t, _)| t <= t_s);
        if k == 0 {
            return (self.keys[0].1, 0.0);
        }
        if k == self.keys.len() {
            return (self.last().1, 0.0);
        }
        let (t0, a0) = self.keys[k - 1];
        let (t1, a1) = self.keys[k];
        let rate = (a1 - a0) / (t1 - t0);
        (a0 + rate * (t_s - t0), rate)
    }
}

/// The turntable following its program exactly at constant speeds (no
/// acceleration, no backlash): segments in order, the last one continuing
/// for ever. The table starts at the first segment's start point: a hold's
/// angles, a nod's `pitch_max_deg` (then down to `pitch_min_deg` first), a
/// sweep's `pan_min_deg` (then to `pan_max_deg` first). Axes a segment does
/// not oscillate move to their fixed angle at the hardware maximum speed.
#[derive(Debug, Clone, PartialEq)]
pub struct IdealTurntable {
    pan: AxisTrack,
    pitch: AxisTrack,
    epoch_ns: u64,
}

impl IdealTurntable {
    /// The profile up to `horizon_s` (it holds its last angles after that).
    pub fn new(program: &[TurntableSegment], limits: &TurntableLimits, horizon_s: f64, epoch_ns: u64) -> Self {
        let (pan0, pitch0) = match program.first() {
            Some(&TurntableSegment::Hold { pan_deg, pitch_deg, .. }) => (pan_deg, pitch_deg),
            Some(&TurntableSegment::Nod { pan_deg, pitch_max_deg, .. }) => (pan_deg, pitch_max_deg),
            Some(&TurntableSegment::Sweep { pitch_deg, pan_min_deg, .. }) => (pan_min_deg, pitch_deg),
            None => (0.0, 0.0),
        };
        let mut pan = AxisTrack::new(pan0);
        let mut pitch = AxisTrack::new(pitch0);
        let mut t = 0.0;
        for (i, seg) in program.iter().enumerate() {
            let end = if i + 1 == program.len() { horizon_s.max(t) } else { t + seg.duration_s() };
            let speed = seg.clamped_speed_dps(limits);
            match *seg {
                TurntableSegment::Hold { pan_deg, pitch_deg, .. } => {
                    pan.move_to(pan_deg, limits.pan_max_speed_dps, end);
                    pitch.move_to(pitch_deg, limits.pitch_max_speed_dps, end);
                }
                TurntableSegment::Nod { pan_deg, pitch_min_deg, pitch_max_deg, .. } => {
                    pan.move_to(pan_deg, limits.pan_max_speed_dps, end);
                    pitch.oscillate(pitch_min_deg, pitch_max_deg, speed, end);
                }
                TurntableSegment::Sweep { pitch_deg, pan_min_deg, pan_max_deg, .. } => {
                    pitch.move_to(pitch_deg, limits.pitch_max_speed_dps, end);
                    pan.oscillate(pan_min_deg, pan_max_deg, speed, end);
                }
            }
            pan.hold_until(end);
            pitch.hold_until(end);
            t = end;
        }
        Self { pan, pitch, epoch_ns }
    }

    pub fn from_scenario(s: &Scenario, epoch_ns: u64) -> Self {
        Self::new(&s.program(), &s.turntable_limits(), s.duration_s + 1.0, epoch_ns)
    }

    /// (pan_deg, pitch_deg, pan_rate_dps, pitch_rate_dps) at scenario time `t_s`.
    pub fn state_at_s(&self, t_s: f64) -> (f64, f64, f64, f64) {
        let (pan, pan_rate) = self.pan.at(t_s);
        let (pitch, pitch_rate) = self.pitch.at(t_s);
        (pan, pitch, pan_rate, pitch_rate)
    }
}

impl TurntableTruth for IdealTurntable {
    fn angles_deg_at(&self, stamp_ns: u64) -> (f64, f64) {
        let (pan, pitch, _, _) = self.state_at_s(scenario_time_s(stamp_ns, self.epoch_ns));
        (pan, pitch)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario(extra: &str) -> Scenario {
        Scenario::from_toml_str(&format!("name = \"t\"\nduration_s = 60.0\n{extra}"), "t").unwrap()
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn base_drives_its_path_and_stops() {
        let s = scenario("[robot]\nstart = [0.0, 0.0, 0.0]\nspeed_mps = 0.25\npath = [[2.0, 0.0], [2.0, 1.0]]\n");
        let m = BaseMotion::from_scenario(&s, 0);
        let a = m.sample_at_s(4.0);
        assert!(close(a.x_m, 1.0) && close(a.y_m, 0.0) && close(a.speed_mps, 0.25) && close(a.distance_m, 1.0));
        // At (2, 0) after 8 s it turns +90° in place at 45°/s: half-way at 9 s.
        let b = m.sample_at_s(9.0);
        assert!(close(b.x_m, 2.0) && close(b.heading_deg, 45.0) && close(b.yaw_rate_dps, 45.0), "{b:?}");
        let c = m.sample_at_s(12.0);
        assert!(close(c.y_m, 0.5) && close(c.heading_deg, 90.0) && close(c.distance_m, 2.5), "{c:?}");
        let d = m.sample_at_s(30.0);
        assert!(close(d.x_m, 2.0) && close(d.y_m, 1.0) && d.speed_mps == 0.0 && close(d.distance_m, 3.0));
        assert!(close(m.arrival_s(), 14.0));
    }

    #[test]
    fn stationary_base_stays_at_start() {
        let s = scenario("[robot]\nstart = [1.0, 2.0, 45.0]\nspeed_mps = 0.0\npath = [[5.0, 5.0]]\n");
        let m = BaseMotion::from_scenario(&s, 0);
        let a = m.sample_at(30_000_000_000);
        assert_eq!((a.x_m, a.y_m, a.heading_deg, a.speed_mps), (1.0, 2.0, 45.0, 0.0));
    }

    #[test]
    fn base_on_a_slope_pitches_up_and_rises() {
        let s = scenario("[robot]\nspeed_mps = 0.5\npath = [[4.0, 0.0]]\n[ground]\nslope_deg = 5.0\n");
        let m = BaseMotion::from_scenario(&s, 0);
        let a = m.sample_at_s(4.0);
        assert!(close(a.z_m, 2.0 * 5f64.to_radians().tan()) && close(a.pitch_deg, 5.0) && close(a.roll_deg, 0.0));
        // Across the slope (heading 90°, ground rising along x): rolled, not pitched.
        let s = scenario("[robot]\nstart = [0.0, 0.0, 90.0]\n[ground]\nslope_deg = 5.0\n");
        let a = BaseMotion::from_scenario(&s, 0).sample_at_s(1.0);
        assert!(close(a.pitch_deg, 0.0) && close(a.roll_deg.abs(), 5.0), "{a:?}");
    }

    #[test]
    fn epoch_shifts_the_clock() {
        let s = scenario("[robot]\nspeed_mps = 1.0\npath = [[10.0, 0.0]]\n");
        let m = BaseMotion::from_scenario(&s, 5_000_000_000);
        assert!(close(m.sample_at(7_000_000_000).x_m, 2.0));
        assert!(close(m.sample_at(1_000).x_m, 0.0));
    }

    #[test]
    fn sweep_runs_between_its_limits_at_full_pan_speed() {
        let s = scenario(
            "[[turntable]]\nkind = \"sweep\"\npitch_deg = -30.0\npan_min_deg = -90.0\npan_max_deg = 90.0\nduration_s = 30.0\n",
        );
        let t = IdealTurntable::from_scenario(&s, 0);
        assert_eq!(t.state_at_s(0.0), (-90.0, -30.0, 16.0, 0.0));
        let (pan, pitch, rate, _) = t.state_at_s(5.0);
        assert!(close(pan, -10.0) && close(pitch, -30.0) && close(rate, 16.0));
        // 180° at 16 °/s = 11.25 s, then back.
        let (pan, _, rate, _) = t.state_at_s(12.25);
        assert!(close(pan, 74.0) && close(rate, -16.0), "{pan} {rate}");
        // The last segment repeats past its duration.
        let (pan, _, _, _) = t.state_at_s(45.0);
        assert!((-90.0..=90.0).contains(&pan));
        assert!(close(t.angles_deg_at(5_000_000_000).0, -10.0));
    }

    #[test]
    fn nod_clamps_speed_and_moves_pan_first_segment_to_hold() {
        let s = scenario(
            "[[turntable]]\nkind = \"hold\"\npan_deg = 0.0\npitch_deg = 0.0\nduration_s = 1.0\n\
             [[turntable]]\nkind = \"nod\"\npan_deg = 16.0\npitch_min_deg = -40.0\npitch_max_deg = 0.0\nduration_s = 20.0\nspeed_dps = 100.0\n",
        );
        let t = IdealTurntable::from_scenario(&s, 0);
        assert_eq!(t.state_at_s(0.5), (0.0, 0.0, 0.0, 0.0));
        // From 1 s: pan to 16° at 16 °/s (1 s), pitch down at the clamped 8 °/s.
        let (pan, pitch, _, pitch_rate) = t.state_at_s(2.0);
        assert!(close(pan, 16.0) && close(pitch, -8.0) && close(pitch_rate, -8.0), "{pan} {pitch}");
        let (_, pitch, _, rate) = t.state_at_s(7.0);
        assert!(close(pitch, -32.0) && close(rate, 8.0), "{pitch} {rate}");
    }
}
