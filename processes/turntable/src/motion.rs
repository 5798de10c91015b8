//! The pure motion side of the controller: per-axis profiles with speed and
//! acceleration limits, the hold / nod / sweep program runner, command
//! validation, and the conversion of the planned motion into pulses per tick.
//!
//! Nothing here does I/O or reads a clock: the live controller steps it with
//! the motion controller's tick durations, the offline simulator with its own
//! simulated time ([`MotionPlanner::tick`] / [`MotionPlanner::advance`]).

use tilt3d_config::{TurntableLimits, TurntableSegment, Violations};
use tilt3d_shared_types::{TurntableCommand, TurntableCommandKind};

/// Why a command or program was refused; the text goes into
/// `TurntableReply::reason` (≤ 120 bytes).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refusal {
    #[error("pan {deg}° is outside the pan limits [{min}, {max}]")]
    PanOutOfLimits { deg: f64, min: f64, max: f64 },
    #[error("pitch {deg}° is outside the pitch limits [{min}, {max}]")]
    PitchOutOfLimits { deg: f64, min: f64, max: f64 },
    #[error("pan speed {dps} deg/s exceeds the maximum {max} deg/s")]
    PanOverSpeed { dps: f64, max: f64 },
    #[error("pitch speed {dps} deg/s exceeds the maximum {max} deg/s")]
    PitchOverSpeed { dps: f64, max: f64 },
    #[error("{axis} speed {dps} deg/s must be finite and >= 0 (0 = maximum)")]
    BadSpeed { axis: &'static str, dps: f64 },
    #[error("unknown command kind {0}")]
    UnknownKind(u32),
    #[error("program is invalid: {0}")]
    BadProgram(String),
    #[error("motion controller lost; command not executed")]
    DeviceLost,
}

/// Pulses for one tick of the motion controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TickPulses {
    pub pan_pulses: i32,
    pub pitch_pulses: i32,
    /// Time over which the controller spreads them.
    pub duration_ns: u64,
}

/// One axis moving toward a goal under a speed cap and a finite acceleration,
/// in discrete time with steps of any length.
///
/// Each step picks the fastest speed v that keeps the rest of the way at
/// least the stopping distance: e − v·dt ≥ v²/(2a), i.e.
/// `v_stop = −a·dt + √((a·dt)² + 2a|e|)`; the speed then moves toward that
/// by at most `a·dt`. Because the condition holds at the end of every step,
/// a stop is possible whatever the next steps' durations, so the axis never
/// overshoots a fixed goal and the acceleration limit always holds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisProfile {
    pos_deg: f64,
    vel_dps: f64,
    goal_deg: f64,
    speed_dps: f64,
    max_speed_dps: f64,
    accel_dps2: f64,
    min_deg: f64,
    max_deg: f64,
}

impl AxisProfile {
    pub fn new(pos_deg: f64, min_deg: f64, max_deg: f64, max_speed_dps: f64, accel_dps2: f64) -> Self {
        let pos = pos_deg.clamp(min_deg, max_deg);
        Self {
            pos_deg: pos,
            vel_dps: 0.0,
            goal_deg: pos,
            speed_dps: max_speed_dps,
            max_speed_dps,
            accel_dps2,
            min_deg,
            max_deg,
        }
    }

    pub fn pos_deg(&self) -> f64 {
        self.pos_deg
    }
    pub fn vel_dps(&self) -> f64 {
        self.vel_dps
    }
    pub fn goal_deg(&self) -> f64 {
        self.goal_deg
    }

    /// At the goal and at rest.
    pub fn at_goal(&self) -> bool {
        self.pos_deg == self.goal_deg && self.vel_dps == 0.0
    }

    /// Aims at `goal_deg` (clamped to the limits) with cruise speed
    /// `speed_dps` (clamped to the axis maximum; ≤ 0 or NaN = the maximum).
    pub fn set_goal(&mut self, goal_deg: f64, speed_dps: f64) {
        if goal_deg.is_finite() {
            self.goal_deg = goal_deg.clamp(self.min_deg, self.max_deg);
        }
        self.speed_dps = if speed_dps.is_finite() && speed_dps > 0.0 {
            speed_dps.min(self.max_speed_dps)
        } else {
            self.max_speed_dps
        };
    }

    /// Aims at the point where a full-deceleration stop from the current
    /// speed ends.
    pub fn stop(&mut self) {
        let v = self.vel_dps;
        let d = v * v / (2.0 * self.accel_dps2);
        self.goal_deg = (self.pos_deg + v.signum() * d).clamp(self.min_deg, self.max_deg);
    }

    /// Moves the axis to `pos_deg` keeping its speed and goal.
    pub fn shift_to(&mut self, pos_deg: f64) {
        self.pos_deg = pos_deg.clamp(self.min_deg, self.max_deg);
    }

    /// Places the axis at `pos_deg`, at rest, with that as its goal.
    pub fn reset(&mut self, pos_deg: f64) {
        self.pos_deg = pos_deg.clamp(self.min_deg, self.max_deg);
        self.vel_dps = 0.0;
        self.goal_deg = self.pos_deg;
    }

    /// Advances by `dt_s`.
    pub fn advance(&mut self, dt_s: f64) {
        if dt_s <= 0.0 || self.at_goal() {
            return;
        }
        let a = self.accel_dps2;
        let dv = a * dt_s;
        let e = self.goal_deg - self.pos_deg;
        // After this step the rest must be at least the continuous stopping
        // distance of the new speed, e − v·dt ≥ v²/(2a), whatever the
        // following steps' durations (the controller's ticks vary).
        let v_stop = -dv + (dv * dv + 2.0 * a * e.abs()).sqrt();
        let v_des = e.signum() * v_stop.min(self.speed_dps);
        let v_new = v_des.clamp(self.vel_dps - dv, self.vel_dps + dv);
        let step = v_new * dt_s;
        // Land on the goal when it is within half a step's worth of
        // deceleration and the speed can drop to 0 within a step. The landing
        // step keeps its speed; the next one, at the goal, brings it to 0 (so
        // a reversal passes through one tick at rest instead of jumping by
        // 2·a·dt).
        if e != 0.0 && (e.abs() <= 0.5 * dv * dt_s || step.abs() >= e.abs()) && self.vel_dps.abs() <= dv * (1.0 + 1e-9)
        {
            self.pos_deg = self.goal_deg;
            self.vel_dps = e / dt_s;
            return;
        }
        if e == 0.0 {
            // Arrived last step: the landing speed ends here.
            self.vel_dps = 0.0;
            return;
        }
        self.pos_deg += step;
        self.vel_dps = v_new;
        // Safety net only: the profile never overshoots a fixed in-limit goal.
        if self.pos_deg < self.min_deg || self.pos_deg > self.max_deg {
            self.pos_deg = self.pos_deg.clamp(self.min_deg, self.max_deg);
            self.vel_dps = 0.0;
        }
    }
}

/// Runs a program: segments in order, each for its `duration_s`, then the
/// last one for ever (docs/interfaces.md `[[turntable]]`). Nod and sweep go back
/// and forth between their limits, starting toward the nearer end.
#[derive(Debug, Clone, PartialEq)]
pub struct ProgramRunner {
    segments: Vec<TurntableSegment>,
    index: usize,
    elapsed_s: f64,
    /// Nod/sweep: heading to the upper end.
    toward_max: bool,
    entered: bool,
}

impl ProgramRunner {
    /// A runner for `segments` (validated by [`check_program`]).
    pub fn new(segments: Vec<TurntableSegment>) -> Self {
        Self { segments, index: 0, elapsed_s: 0.0, toward_max: false, entered: false }
    }

    /// The segment running now.
    pub fn segment_index(&self) -> usize {
        self.index
    }

    /// Time spent in the current segment, seconds.
    pub fn segment_elapsed_s(&self) -> f64 {
        self.elapsed_s
    }

    pub fn segments(&self) -> &[TurntableSegment] {
        &self.segments
    }

    /// Sets the axes' goals for the next `dt_s` and moves the program clock.
    pub fn drive(&mut self, dt_s: f64, limits: &TurntableLimits, pan: &mut AxisProfile, pitch: &mut AxisProfile) {
        let Some(&seg) = self.segments.get(self.index) else { return };
        let speed = seg.clamped_speed_dps(limits);
        match seg {
            TurntableSegment::Hold { pan_deg, pitch_deg, .. } => {
                pan.set_goal(pan_deg, limits.pan_max_speed_dps);
                pitch.set_goal(pitch_deg, limits.pitch_max_speed_dps);
            }
            TurntableSegment::Nod { pan_deg, pitch_min_deg, pitch_max_deg, .. } => {
                pan.set_goal(pan_deg, limits.pan_max_speed_dps);
                self.oscillate(pitch, pitch_min_deg, pitch_max_deg, speed);
            }
            TurntableSegment::Sweep { pitch_deg, pan_min_deg, pan_max_deg, .. } => {
                pitch.set_goal(pitch_deg, limits.pitch_max_speed_dps);
                self.oscillate(pan, pan_min_deg, pan_max_deg, speed);
            }
        }
        self.elapsed_s += dt_s;
        if self.index + 1 < self.segments.len() && self.elapsed_s >= seg.duration_s() {
            self.elapsed_s -= seg.duration_s();
            self.index += 1;
            self.entered = false;
        }
    }

    fn oscillate(&mut self, axis: &mut AxisProfile, lo: f64, hi: f64, speed_dps: f64) {
        if !self.entered {
            self.toward_max = (hi - axis.pos_deg()).abs() < (axis.pos_deg() - lo).abs();
            self.entered = true;
        }
        let end = if self.toward_max { hi } else { lo };
        axis.set_goal(end, speed_dps);
        if axis.at_goal() {
            self.toward_max = !self.toward_max;
            axis.set_goal(if self.toward_max { hi } else { lo }, speed_dps);
        }
    }
}

/// Checks a program against the limits (the config rules of
/// [`TurntableSegment::check`]); the error lists every violation.
pub fn check_program(program: &[TurntableSegment], limits: &TurntableLimits) -> Result<(), Refusal> {
    if program.is_empty() {
        return Err(Refusal::BadProgram("needs at least one segment".into()));
    }
    let mut v = Violations::default();
    for (i, seg) in program.iter().enumerate() {
        v.section(&format!("turntable[{i}]"), |v| seg.check(limits, v));
    }
    v.into_result("program").map_err(|e| Refusal::BadProgram(e.to_string()))
}

/// What the planner is doing.
#[derive(Debug, Clone, PartialEq)]
pub enum Mode {
    /// Holding (or decelerating to) where a stop or a move left it.
    Idle,
    /// Moving to / holding a commanded target.
    MoveTo,
    Program(ProgramRunner),
}

/// The two axes, their program or target, and the pulses committed so far.
///
/// Angles are table angles in degrees; pulse counts are
/// `round(angle / deg_per_pulse)` on the controller's cumulative counters.
#[derive(Debug, Clone)]
pub struct MotionPlanner {
    limits: TurntableLimits,
    pan: AxisProfile,
    pitch: AxisProfile,
    mode: Mode,
    program: Vec<TurntableSegment>,
    sent_pan: i64,
    sent_pitch: i64,
    last_t_ns: Option<u64>,
    last: TickPulses,
}

impl MotionPlanner {
    /// A planner at rest at (`pan_deg`, `pitch_deg`) whose pulse counters
    /// are taken to read those angles. `program` is what
    /// [`MotionPlanner::run_program`] (and `RunProgram`) start; it must pass
    /// [`check_program`].
    pub fn new(
        limits: TurntableLimits,
        program: Vec<TurntableSegment>,
        pan_deg: f64,
        pitch_deg: f64,
    ) -> Result<Self, Refusal> {
        check_program(&program, &limits)?;
        let pan = AxisProfile::new(
            pan_deg,
            limits.pan_min_deg,
            limits.pan_max_deg,
            limits.pan_max_speed_dps,
            limits.accel_dps2,
        );
        let pitch = AxisProfile::new(
            pitch_deg,
            limits.pitch_min_deg,
            limits.pitch_max_deg,
            limits.pitch_max_speed_dps,
            limits.accel_dps2,
        );
        let q = limits.deg_per_pulse;
        Ok(Self {
            sent_pan: (pan.pos_deg() / q).round() as i64,
            sent_pitch: (pitch.pos_deg() / q).round() as i64,
            limits,
            pan,
            pitch,
            mode: Mode::Idle,
            program,
            last_t_ns: None,
            last: TickPulses::default(),
        })
    }

    pub fn limits(&self) -> &TurntableLimits {
        &self.limits
    }
    pub fn mode(&self) -> &Mode {
        &self.mode
    }
    pub fn pan(&self) -> &AxisProfile {
        &self.pan
    }
    pub fn pitch(&self) -> &AxisProfile {
        &self.pitch
    }
    pub fn program_running(&self) -> bool {
        matches!(self.mode, Mode::Program(_))
    }
    /// Both axes at their goals and at rest (a program never settles: its
    /// last segment runs for ever; a hold does once it is reached).
    pub fn at_goal(&self) -> bool {
        self.pan.at_goal() && self.pitch.at_goal()
    }
    /// Pulse counts committed to the controller so far (pan, pitch).
    pub fn sent_counts(&self) -> (i64, i64) {
        (self.sent_pan, self.sent_pitch)
    }
    /// The pulses of the most recent tick.
    pub fn last_tick(&self) -> TickPulses {
        self.last
    }

    /// (Re)starts the configured program from its first segment.
    pub fn run_program(&mut self) {
        self.mode = Mode::Program(ProgramRunner::new(self.program.clone()));
    }

    /// Replaces the configured program (checked) and starts it.
    pub fn set_program(&mut self, program: Vec<TurntableSegment>) -> Result<(), Refusal> {
        check_program(&program, &self.limits)?;
        self.program = program;
        self.run_program();
        Ok(())
    }

    /// Stops any program and decelerates to a halt.
    pub fn stop(&mut self) {
        self.mode = Mode::Idle;
        self.pan.stop();
        self.pitch.stop();
    }

    /// Validates a move; speeds of 0 mean the axis maximum.
    pub fn check_move(
        &self,
        pan_deg: f64,
        pitch_deg: f64,
        pan_speed_dps: f64,
        pitch_speed_dps: f64,
    ) -> Result<(), Refusal> {
        let l = &self.limits;
        if !l.pan_in_range(pan_deg) {
            return Err(Refusal::PanOutOfLimits { deg: pan_deg, min: l.pan_min_deg, max: l.pan_max_deg });
        }
        if !l.pitch_in_range(pitch_deg) {
            return Err(Refusal::PitchOutOfLimits { deg: pitch_deg, min: l.pitch_min_deg, max: l.pitch_max_deg });
        }
        for (axis, s) in [("pan", pan_speed_dps), ("pitch", pitch_speed_dps)] {
            if !s.is_finite() || s < 0.0 {
                return Err(Refusal::BadSpeed { axis, dps: s });
            }
        }
        if pan_speed_dps > l.pan_max_speed_dps {
            return Err(Refusal::PanOverSpeed { dps: pan_speed_dps, max: l.pan_max_speed_dps });
        }
        if pitch_speed_dps > l.pitch_max_speed_dps {
            return Err(Refusal::PitchOverSpeed { dps: pitch_speed_dps, max: l.pitch_max_speed_dps });
        }
        Ok(())
    }

    /// Stops any program and moves to (pan, pitch); refused when out of
    /// limits or over speed (nothing changes then).
    pub fn move_to(
        &mut self,
        pan_deg: f64,
        pitch_deg: f64,
        pan_speed_dps: f64,
        pitch_speed_dps: f64,
    ) -> Result<(), Refusal> {
        self.check_move(pan_deg, pitch_deg, pan_speed_dps, pitch_speed_dps)?;
        self.mode = Mode::MoveTo;
        self.pan.set_goal(pan_deg, pan_speed_dps);
        self.pitch.set_goal(pitch_deg, pitch_speed_dps);
        Ok(())
    }

    /// Executes a `TurntableCommand` (validated).
    pub fn command(&mut self, cmd: &TurntableCommand) -> Result<(), Refusal> {
        match TurntableCommandKind::from_u32(cmd.kind) {
            Some(TurntableCommandKind::MoveTo) => {
                self.move_to(cmd.pan_deg, cmd.pitch_deg, cmd.pan_speed_dps, cmd.pitch_speed_dps)
            }
            Some(TurntableCommandKind::Stop) => {
                self.stop();
                Ok(())
            }
            Some(TurntableCommandKind::RunProgram) => {
                self.run_program();
                Ok(())
            }
            None => Err(Refusal::UnknownKind(cmd.kind)),
        }
    }

    /// Advances to simulated/monotonic time `t_ns`. The first call only sets
    /// the time base and returns an empty tick (duration 0: send nothing).
    pub fn tick(&mut self, t_ns: u64) -> TickPulses {
        let dt = match self.last_t_ns {
            Some(prev) => t_ns.saturating_sub(prev),
            None => 0,
        };
        self.last_t_ns = Some(t_ns);
        if dt == 0 {
            return TickPulses::default();
        }
        self.advance(dt)
    }

    /// Advances the plan by `dt_ns` and returns the pulses that carry the
    /// controller's counters to the new planned angles. Per-tick pulses are
    /// capped at the axis maximum speed (a rounding remainder waits for the
    /// next tick), so the pulse rate never exceeds docs/system.md §2's maxima.
    pub fn advance(&mut self, dt_ns: u64) -> TickPulses {
        let dt_s = dt_ns as f64 * 1e-9;
        if let Mode::Program(runner) = &mut self.mode {
            runner.drive(dt_s, &self.limits, &mut self.pan, &mut self.pitch);
        }
        self.pan.advance(dt_s);
        self.pitch.advance(dt_s);
        let q = self.limits.deg_per_pulse;
        let cap = |max_dps: f64| ((max_dps * dt_s / q) + 1e-9).floor() as i64;
        let dp = ((self.pan.pos_deg() / q).round() as i64 - self.sent_pan)
            .clamp(-cap(self.limits.pan_max_speed_dps), cap(self.limits.pan_max_speed_dps));
        let dt = ((self.pitch.pos_deg() / q).round() as i64 - self.sent_pitch)
            .clamp(-cap(self.limits.pitch_max_speed_dps), cap(self.limits.pitch_max_speed_dps));
        self.sent_pan += dp;
        self.sent_pitch += dt;
        self.last = TickPulses { pan_pulses: dp as i32, pitch_pulses: dt as i32, duration_ns: dt_ns };
        self.last
    }

    /// Places both axes at rest at the controller's counts (after connecting
    /// or reconnecting: whatever speed the plan had, the table has stopped).
    pub fn place(&mut self, pan_count: i64, pitch_count: i64) {
        let q = self.limits.deg_per_pulse;
        self.sent_pan = pan_count;
        self.sent_pitch = pitch_count;
        let (pan_goal, pan_speed) = (self.pan.goal_deg(), self.pan.speed_dps);
        let (pitch_goal, pitch_speed) = (self.pitch.goal_deg(), self.pitch.speed_dps);
        self.pan.reset(pan_count as f64 * q);
        self.pitch.reset(pitch_count as f64 * q);
        // A move in progress continues from here; a program sets its own goals.
        if matches!(self.mode, Mode::MoveTo) {
            self.pan.set_goal(pan_goal, pan_speed);
            self.pitch.set_goal(pitch_goal, pitch_speed);
        }
    }

    /// Adopts the controller's counts when they differ from what was sent
    /// (a tick dropped on a full queue or lost on the wire, pulses cut at a
    /// limit switch): an axis whose count differs continues from there with
    /// its speed and goal, so a dropped tick costs one tick of lag, not a
    /// stop. Returns whether anything changed.
    pub fn resync(&mut self, pan_count: i64, pitch_count: i64) -> bool {
        let q = self.limits.deg_per_pulse;
        let mut changed = false;
        if pan_count != self.sent_pan {
            self.sent_pan = pan_count;
            self.pan.shift_to(pan_count as f64 * q);
            changed = true;
        }
        if pitch_count != self.sent_pitch {
            self.sent_pitch = pitch_count;
            self.pitch.shift_to(pitch_count as f64 * q);
            changed = true;
        }
        changed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT_NS: u64 = 5_000_000;
    const DT: f64 = 0.005;

    fn limits() -> TurntableLimits {
        TurntableLimits::default()
    }

    fn hold(pan: f64, pitch: f64, secs: f64) -> TurntableSegment {
        TurntableSegment::Hold { pan_deg: pan, pitch_deg: pitch, duration_s: secs }
    }

    /// Runs the planner for `secs`, returning the planned (pan, pitch) at every tick.
    fn run(p: &mut MotionPlanner, secs: f64) -> Vec<(f64, f64)> {
        let n = (secs / DT).round() as usize;
        (0..n)
            .map(|_| {
                p.advance(DT_NS);
                (p.pan().pos_deg(), p.pitch().pos_deg())
            })
            .collect()
    }

    fn assert_kinematics(track: &[f64], vmax: f64, amax: f64) {
        let v: Vec<f64> = track.windows(2).map(|w| (w[1] - w[0]) / DT).collect();
        for (i, s) in v.iter().enumerate() {
            assert!(s.abs() <= vmax + 1e-9, "speed {s} > {vmax} at tick {i}");
        }
        for (i, w) in v.windows(2).enumerate() {
            let a = (w[1] - w[0]) / DT;
            assert!(a.abs() <= amax * 1.0001, "accel {a} > {amax} at tick {i}");
        }
    }

    #[test]
    fn move_respects_speed_and_acceleration_and_lands_exactly() {
        let mut p = MotionPlanner::new(limits(), vec![hold(0.0, 0.0, 1.0)], 0.0, 0.0).unwrap();
        p.move_to(100.0, -40.0, 0.0, 0.0).unwrap();
        let track = run(&mut p, 10.0);
        let pan: Vec<f64> = std::iter::once(0.0).chain(track.iter().map(|t| t.0)).collect();
        let pitch: Vec<f64> = std::iter::once(0.0).chain(track.iter().map(|t| t.1)).collect();
        assert_kinematics(&pan, 16.0, 80.0);
        assert_kinematics(&pitch, 8.0, 80.0);
        assert!(pan.iter().all(|&x| (0.0..=100.0).contains(&x)), "pan overshot");
        assert!(pitch.iter().all(|&x| (-40.0..=0.0).contains(&x)), "pitch overshot");
        // 100° at 16°/s with 0.2 s ramps: 6.45 s; 40° at 8°/s: 5.1 s.
        assert_eq!(p.pan().pos_deg(), 100.0);
        assert_eq!(p.pitch().pos_deg(), -40.0);
        assert!(p.at_goal());
        let reached = pan.iter().position(|&x| x == 100.0).unwrap() as f64 * DT;
        assert!((reached - (100.0 / 16.0 + 16.0 / 80.0)).abs() < 0.05, "reached at {reached} s");
        // Full speed was actually used (the test could otherwise pass on a crawl).
        assert!(pan.windows(2).any(|w| (w[1] - w[0]) / DT > 15.99));
    }

    #[test]
    fn pulses_match_plan_and_never_exceed_max_rate() {
        let mut p = MotionPlanner::new(limits(), vec![hold(0.0, 0.0, 1.0)], 0.0, 0.0).unwrap();
        p.move_to(-150.0, 15.0, 0.0, 0.0).unwrap();
        let (mut pan, mut pitch) = (0i64, 0i64);
        for _ in 0..3000 {
            let t = p.advance(DT_NS);
            assert!(t.pan_pulses.abs() <= 80, "{t:?}");
            assert!(t.pitch_pulses.abs() <= 40, "{t:?}");
            pan += i64::from(t.pan_pulses);
            pitch += i64::from(t.pitch_pulses);
            assert!(((pan as f64 * 0.001) - p.pan().pos_deg()).abs() <= 0.0015);
        }
        assert_eq!((pan, pitch), (-150_000, 15_000));
        assert_eq!(p.sent_counts(), (-150_000, 15_000));
    }

    #[test]
    fn hold_holds() {
        let mut p = MotionPlanner::new(limits(), vec![hold(10.0, -45.0, 2.0)], 0.0, 0.0).unwrap();
        p.run_program();
        run(&mut p, 8.0);
        let before = p.sent_counts();
        for _ in 0..400 {
            let t = p.advance(DT_NS);
            assert_eq!((t.pan_pulses, t.pitch_pulses), (0, 0));
        }
        assert_eq!(before, (10_000, -45_000));
        assert!(p.at_goal());
    }

    #[test]
    fn nod_reverses_at_both_ends_and_stays_inside() {
        let seg = TurntableSegment::Nod {
            pan_deg: 0.0,
            pitch_min_deg: -40.0,
            pitch_max_deg: 10.0,
            duration_s: 30.0,
            speed_dps: None,
        };
        let mut p = MotionPlanner::new(limits(), vec![seg], 0.0, 0.0).unwrap();
        p.run_program();
        let track = run(&mut p, 30.0);
        let pitch: Vec<f64> = std::iter::once(0.0).chain(track.iter().map(|t| t.1)).collect();
        assert_kinematics(&pitch, 8.0, 80.0);
        assert!(pitch.iter().all(|&x| (-40.0..=10.0).contains(&x)));
        // Reversals: local extrema of the track, each exactly at an end.
        let mut tops = 0;
        let mut bottoms = 0;
        let mut dir = 0.0f64;
        for w in pitch.windows(2) {
            let d = (w[1] - w[0]).signum();
            if d != 0.0 && dir != 0.0 && d != dir {
                if dir > 0.0 {
                    assert_eq!(w[0], 10.0, "reversed below the top");
                    tops += 1;
                } else {
                    assert_eq!(w[0], -40.0, "reversed above the bottom");
                    bottoms += 1;
                }
            }
            if d != 0.0 {
                dir = d;
            }
        }
        // One way is 50° at 8°/s + 0.1 s ramp ≈ 6.35 s: ~4.7 legs in 30 s.
        assert!(tops >= 2 && bottoms >= 2, "tops {tops} bottoms {bottoms}");
    }

    #[test]
    fn program_runs_in_order_then_repeats_the_last() {
        let prog = vec![
            hold(20.0, 0.0, 3.0),
            TurntableSegment::Sweep {
                pitch_deg: -30.0,
                pan_min_deg: -30.0,
                pan_max_deg: 30.0,
                duration_s: 1.0,
                speed_dps: Some(50.0), // clamped to 16
            },
        ];
        let mut p = MotionPlanner::new(limits(), prog, 0.0, 0.0).unwrap();
        p.run_program();
        let track = run(&mut p, 2.9);
        assert_eq!(track.last().unwrap().0, 20.0);
        let track = run(&mut p, 20.0);
        let Mode::Program(r) = p.mode() else { panic!("program stopped") };
        assert_eq!(r.segment_index(), 1);
        let pan: Vec<f64> = track.iter().map(|t| t.0).collect();
        assert!(pan.contains(&30.0) && pan.contains(&-30.0), "sweep did not reach both ends");
        assert_kinematics(&pan, 16.0, 80.0);
        assert_eq!(track.last().unwrap().1, -30.0);
    }

    #[test]
    fn refusals_name_the_problem() {
        let mut p = MotionPlanner::new(limits(), vec![hold(0.0, 0.0, 1.0)], 0.0, 0.0).unwrap();
        let r = p.move_to(160.0, 0.0, 0.0, 0.0).unwrap_err();
        assert_eq!(r.to_string(), "pan 160° is outside the pan limits [-150, 150]");
        assert!(matches!(p.move_to(0.0, -51.0, 0.0, 0.0), Err(Refusal::PitchOutOfLimits { .. })));
        assert!(matches!(p.move_to(0.0, f64::NAN, 0.0, 0.0), Err(Refusal::PitchOutOfLimits { .. })));
        let r = p.move_to(0.0, 0.0, 20.0, 0.0).unwrap_err();
        assert_eq!(r.to_string(), "pan speed 20 deg/s exceeds the maximum 16 deg/s");
        assert!(matches!(p.move_to(0.0, 0.0, 0.0, 9.0), Err(Refusal::PitchOverSpeed { .. })));
        assert!(matches!(p.move_to(0.0, 0.0, -1.0, 0.0), Err(Refusal::BadSpeed { axis: "pan", .. })));
        let bad = TurntableCommand {
            kind: 9,
            _reserved: 0,
            pan_deg: 0.0,
            pitch_deg: 0.0,
            pan_speed_dps: 0.0,
            pitch_speed_dps: 0.0,
        };
        assert_eq!(p.command(&bad).unwrap_err(), Refusal::UnknownKind(9));
        // Nothing moved.
        assert_eq!(*p.mode(), Mode::Idle);
        assert_eq!(p.advance(DT_NS), TickPulses { pan_pulses: 0, pitch_pulses: 0, duration_ns: DT_NS });
        let e = p.set_program(vec![hold(0.0, 30.0, 1.0)]).unwrap_err().to_string();
        assert!(e.contains("turntable[0].pitch_deg"), "{e}");
        assert!(e.len() <= tilt3d_shared_types::REASON_BYTES || e.starts_with("program is invalid"));
    }

    #[test]
    fn varying_tick_lengths_never_overshoot_or_over_accelerate() {
        // The controller's ticks vary (host jitter, queue feedback): 1–20 ms.
        let mut ax = AxisProfile::new(0.0, -50.0, 15.0, 8.0, 80.0);
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let (mut pos, mut vel) = (0.0f64, 0.0f64);
        let mut reversals = 0;
        for i in 0..20_000 {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            let dt = 0.001 + (seed % 19_000) as f64 * 1e-6;
            let goal = if (i / 2000) % 2 == 0 { -20.0 } else { 5.0 };
            if ax.goal_deg() != goal {
                reversals += 1;
            }
            ax.set_goal(goal, 8.0);
            ax.advance(dt);
            let v = (ax.pos_deg() - pos) / dt;
            assert!(ax.pos_deg() >= -20.0 && ax.pos_deg() <= 5.0, "overshoot to {} at {i}", ax.pos_deg());
            assert!(v.abs() <= 8.0 + 1e-9, "speed {v} at {i}");
            // The landing step's speed is e/dt ≤ the previous one.
            assert!((v - vel).abs() <= 80.0 * dt * 1.0001 + 1e-9 || ax.pos_deg() == goal, "accel at {i}");
            pos = ax.pos_deg();
            vel = v;
        }
        assert!(reversals >= 9);
    }

    #[test]
    fn slow_move_uses_commanded_speed() {
        let mut p = MotionPlanner::new(limits(), vec![hold(0.0, 0.0, 1.0)], 0.0, 0.0).unwrap();
        p.move_to(10.0, 0.0, 4.0, 0.0).unwrap();
        let track = run(&mut p, 4.0);
        let pan: Vec<f64> = std::iter::once(0.0).chain(track.iter().map(|t| t.0)).collect();
        assert_kinematics(&pan, 4.0, 80.0);
        assert_eq!(*pan.last().unwrap(), 10.0);
    }

    #[test]
    fn stop_decelerates_without_jerk_beyond_accel() {
        let mut p = MotionPlanner::new(limits(), vec![hold(0.0, 0.0, 1.0)], 0.0, 0.0).unwrap();
        p.move_to(100.0, 0.0, 0.0, 0.0).unwrap();
        let mut pan = vec![0.0];
        pan.extend(run(&mut p, 2.0).iter().map(|t| t.0));
        p.stop();
        pan.extend(run(&mut p, 1.0).iter().map(|t| t.0));
        assert_kinematics(&pan, 16.0, 80.0);
        // From 16°/s at 80°/s²: 1.6° more.
        let at_stop = pan[400];
        let end = *pan.last().unwrap();
        assert!((end - at_stop - 1.6).abs() < 1e-9, "stopped {} after the command", end - at_stop);
        assert!(p.at_goal());
    }

    #[test]
    fn resync_adopts_the_controller_counts() {
        let mut p = MotionPlanner::new(limits(), vec![hold(0.0, 0.0, 1.0)], 0.0, 0.0).unwrap();
        p.move_to(50.0, 0.0, 0.0, 0.0).unwrap();
        run(&mut p, 1.0);
        let v = p.pan().vel_dps();
        assert!(p.resync(1234, 0));
        assert_eq!(p.sent_counts(), (1234, 0));
        assert_eq!(p.pan().pos_deg(), 1.234);
        assert_eq!((p.pan().vel_dps(), p.pan().goal_deg()), (v, 50.0), "the move goes on");
        assert!(!p.resync(1234, 0));
        p.place(2000, 0);
        assert_eq!((p.pan().pos_deg(), p.pan().vel_dps(), p.pan().goal_deg()), (2.0, 0.0, 50.0));
    }
}
