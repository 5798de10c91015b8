//! Virtual stepper motion controller of the turntable: the pulse-output card
//! and its drivers (protocol: `tilt3d_turntable::protocol`) with the table's
//! physics behind them.
//!
//! [`StepperModel`] is pure and runs on any clock (simulated time offline,
//! CLOCK_MONOTONIC on a pty):
//!
//! - each tick's pulses are emitted evenly over its duration, after the
//!   ticks already queued (at most `QUEUE_MAX_US` of motion);
//! - one pulse turns the motor side 0.001° (docs/system.md §2);
//! - the table follows the motor through a gear play of 0.01° (the design's
//!   repeatability): after a reversal the motor crosses the play while the
//!   table stands still, then the table trails half the play behind;
//! - limit switches at the hardware limits stop an axis: pulses beyond a
//!   switch are not emitted and the limit bit latches until a clear;
//! - a tick faster than the drivers' maximum pulse rate is refused whole.
//!
//! The true table angle at any instant of the last [`StepperConfig::history_s`]
//! is interpolated from the history of ticks ([`TurntableTruth`]), so the
//! ray caster can ask about each beam's own time.
//!
//! [`SharedStepper`] shares one model between the device (pty thread or
//! offline loop-back [`tilt3d_turntable::MotionController`]) and the ray caster;
//! [`VirtualStepper`] serves it on a pty.

use std::collections::VecDeque;
use std::io;
use std::path::Path;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tilt3d_common::clock::monotonic_ns;
use tilt3d_config::TurntableLimits;
use tilt3d_turntable::protocol::{Ack, HostCommand, QUEUE_MAX_US, ack_status};
use tilt3d_turntable::serial_line::{Decoded, LineDecoder};
use tilt3d_turntable::{MotionController, MotionError, Received};

use crate::pty::{DeviceControl, DeviceHandle, PtyLink, garbage};
use crate::truth::TurntableTruth;

/// The physical table and its controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepperConfig {
    /// Table motion per pulse, degrees.
    pub deg_per_pulse: f64,
    /// Gear play, degrees.
    pub backlash_deg: f64,
    /// Limit switch positions, degrees (min, max).
    pub pan_switch_deg: (f64, f64),
    pub pitch_switch_deg: (f64, f64),
    /// The drivers' maximum pulse rate per axis, pulses/s.
    pub max_pulse_rate_hz: f64,
    /// Angles at power-up (the homed position the counters call 0).
    pub home_pan_deg: f64,
    pub home_pitch_deg: f64,
    /// How far back [`StepperModel::angles_deg_at`] can look, seconds.
    pub history_s: f64,
}

impl Default for StepperConfig {
    fn default() -> Self {
        Self::from_limits(&TurntableLimits::default())
    }
}

impl StepperConfig {
    /// Switches at the table's hardware limits, 20 kpulse/s drivers (20°/s,
    /// above the 16°/s the controller ever asks for).
    pub fn from_limits(l: &TurntableLimits) -> Self {
        Self {
            deg_per_pulse: l.deg_per_pulse,
            backlash_deg: l.backlash_deg,
            pan_switch_deg: (l.pan_min_deg, l.pan_max_deg),
            pitch_switch_deg: (l.pitch_min_deg, l.pitch_max_deg),
            max_pulse_rate_hz: 20_000.0,
            home_pan_deg: 0.0,
            home_pitch_deg: 0.0,
            history_s: 2.0,
        }
    }
}

/// One axis at one instant: motor count (continuous) and table position,
/// both in pulses relative to home.
#[derive(Debug, Clone, Copy, PartialEq)]
struct AxisAt {
    motor: f64,
    table: f64,
}

/// A tick being or having been executed: pulses spread over [t0, t1).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Move {
    t0_ns: u64,
    t1_ns: u64,
    pan: AxisAt,
    pitch: AxisAt,
    dpan: i64,
    dpitch: i64,
}

fn axis_at(start: AxisAt, d: i64, frac: f64, half_play: f64) -> AxisAt {
    let motor = start.motor + d as f64 * frac;
    // Within one tick the motor moves one way, so the play operator applies
    // once to the end point.
    AxisAt { motor, table: start.table.clamp(motor - half_play, motor + half_play) }
}

impl Move {
    fn frac(&self, t_ns: u64) -> f64 {
        if t_ns >= self.t1_ns || self.t1_ns == self.t0_ns {
            1.0
        } else if t_ns <= self.t0_ns {
            0.0
        } else {
            (t_ns - self.t0_ns) as f64 / (self.t1_ns - self.t0_ns) as f64
        }
    }

    fn at(&self, t_ns: u64, half_play: f64) -> (AxisAt, AxisAt) {
        let f = self.frac(t_ns);
        (axis_at(self.pan, self.dpan, f, half_play), axis_at(self.pitch, self.dpitch, f, half_play))
    }

    /// Pulses emitted by `t_ns` (whole pulses only).
    fn emitted(&self, t_ns: u64) -> (i64, i64) {
        let f = self.frac(t_ns);
        let e = |d: i64| (d as f64 * f).trunc() as i64;
        (e(self.dpan), e(self.dpitch))
    }
}

/// Counters of the virtual controller.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StepperCounters {
    pub commands: u64,
    pub rx_errors: u64,
    pub bad_commands: u64,
    pub refused_rate: u64,
    pub queue_full: u64,
    pub truncated: u64,
}

/// The stepper physics and controller logic (see module docs).
#[derive(Debug, Clone)]
pub struct StepperModel {
    cfg: StepperConfig,
    boot_ns: u64,
    half_play: f64,
    /// Oldest first; the last one may end in the future (the queue).
    moves: VecDeque<Move>,
    /// State before the oldest move.
    base_t_ns: u64,
    base_pan: AxisAt,
    base_pitch: AxisAt,
    latched: u32,
    rx_error: bool,
    counters: StepperCounters,
}

impl StepperModel {
    /// A controller powered up at `boot_ns` (its device time 0).
    pub fn new(cfg: StepperConfig, boot_ns: u64) -> Self {
        let home = |deg: f64| AxisAt { motor: deg / cfg.deg_per_pulse, table: deg / cfg.deg_per_pulse };
        Self {
            half_play: cfg.backlash_deg / cfg.deg_per_pulse / 2.0,
            cfg,
            boot_ns,
            moves: VecDeque::new(),
            base_t_ns: boot_ns,
            base_pan: home(0.0),
            base_pitch: home(0.0),
            latched: 0,
            rx_error: false,
            counters: StepperCounters::default(),
        }
    }

    pub fn config(&self) -> &StepperConfig {
        &self.cfg
    }
    pub fn counters(&self) -> StepperCounters {
        self.counters
    }

    /// (pan, pitch) motor and table state at `t_ns`.
    fn state_at(&self, t_ns: u64) -> (AxisAt, AxisAt) {
        let idx = self.moves.partition_point(|m| m.t0_ns <= t_ns);
        if idx == 0 {
            return (self.base_pan, self.base_pitch);
        }
        self.moves[idx - 1].at(t_ns, self.half_play)
    }

    /// The counts once every queued pulse is out.
    fn final_counts(&self) -> (i64, i64) {
        match self.moves.back() {
            Some(m) => (m.pan.motor.round() as i64 + m.dpan, m.pitch.motor.round() as i64 + m.dpitch),
            None => (self.base_pan.motor.round() as i64, self.base_pitch.motor.round() as i64),
        }
    }

    /// Pulses emitted by `t_ns`.
    fn counts_at(&self, t_ns: u64) -> (i64, i64) {
        let idx = self.moves.partition_point(|m| m.t0_ns <= t_ns);
        if idx == 0 {
            return (self.base_pan.motor.round() as i64, self.base_pitch.motor.round() as i64);
        }
        let m = &self.moves[idx - 1];
        let (ep, et) = m.emitted(t_ns);
        (m.pan.motor.round() as i64 + ep, m.pitch.motor.round() as i64 + et)
    }

    fn queue_end_ns(&self) -> u64 {
        self.moves.back().map_or(self.base_t_ns, |m| m.t1_ns)
    }

    fn prune(&mut self, now_ns: u64) {
        let keep_from = now_ns.saturating_sub((self.cfg.history_s * 1e9) as u64);
        while self.moves.len() > 1 && self.moves[1].t0_ns <= keep_from && self.moves[0].t1_ns <= keep_from {
            let m = self.moves.pop_front().expect("len > 1");
            let (p, t) = m.at(m.t1_ns, self.half_play);
            self.base_pan = p;
            self.base_pitch = t;
            self.base_t_ns = m.t1_ns;
        }
    }

    /// Pulses of `d` from `from` that stay within the switches `[lo, hi]` (pulses).
    fn limit(from: i64, d: i64, lo: i64, hi: i64) -> (i64, bool) {
        let to = (from + d).clamp(lo.min(from), hi.max(from));
        let cut = to != from + d;
        (to - from, cut)
    }

    /// Handles one command received at `now_ns` and returns the acknowledgement.
    pub fn handle(&mut self, cmd: &HostCommand, now_ns: u64) -> Ack {
        self.counters.commands += 1;
        self.prune(now_ns);
        let mut status = 0;
        if std::mem::take(&mut self.rx_error) {
            status |= ack_status::RX_ERROR;
        }
        let (pan_count, pitch_count) = self.counts_at(now_ns);
        let queued_us = (self.queue_end_ns().saturating_sub(now_ns) / 1000) as u32;
        match *cmd {
            HostCommand::Tick { pan_pulses, pitch_pulses, duration_us, .. } => {
                let dur_ns = u64::from(duration_us) * 1000;
                let max = (self.cfg.max_pulse_rate_hz * duration_us as f64 * 1e-6).ceil() as i64;
                let (dp, dt) = (i64::from(pan_pulses), i64::from(pitch_pulses));
                if dp.abs() > max || dt.abs() > max {
                    status |= ack_status::OVER_RATE;
                    self.counters.refused_rate += 1;
                } else if queued_us.saturating_add(duration_us) > QUEUE_MAX_US {
                    status |= ack_status::QUEUE_FULL;
                    self.counters.queue_full += 1;
                } else {
                    // Every accepted tick occupies its duration, a zero tick
                    // too (a dwell): the host's clock of the motion is the sum
                    // of the durations it sent.
                    let (fp, ft) = self.final_counts();
                    let q = self.cfg.deg_per_pulse;
                    let sw = |(lo, hi): (f64, f64), home: f64| {
                        (((lo - home) / q).round() as i64, ((hi - home) / q).round() as i64)
                    };
                    let (plo, phi) = sw(self.cfg.pan_switch_deg, self.cfg.home_pan_deg);
                    let (tlo, thi) = sw(self.cfg.pitch_switch_deg, self.cfg.home_pitch_deg);
                    let (dp, pan_cut) = Self::limit(fp, dp, plo, phi);
                    let (dt, pitch_cut) = Self::limit(ft, dt, tlo, thi);
                    if pan_cut {
                        self.latched |= ack_status::PAN_LIMIT;
                    }
                    if pitch_cut {
                        self.latched |= ack_status::PITCH_LIMIT;
                    }
                    if pan_cut || pitch_cut {
                        status |= ack_status::TRUNCATED;
                        self.counters.truncated += 1;
                    }
                    let t0 = self.queue_end_ns().max(now_ns);
                    let (pan, pitch) = self.state_at(t0);
                    // Start the move from the exact final counts, keeping the
                    // table's place in the play.
                    let pan = AxisAt { motor: fp as f64, table: pan.table };
                    let pitch = AxisAt { motor: ft as f64, table: pitch.table };
                    self.moves.push_back(Move { t0_ns: t0, t1_ns: t0 + dur_ns, pan, pitch, dpan: dp, dpitch: dt });
                }
            }
            HostCommand::Stop { .. } => {
                // Cut the running move where it is and drop the queue.
                while self.moves.back().is_some_and(|m| m.t0_ns > now_ns) {
                    self.moves.pop_back();
                }
                if let Some(m) = self.moves.back_mut()
                    && m.t1_ns > now_ns
                {
                    let (ep, et) = m.emitted(now_ns);
                    let span = (m.t1_ns - m.t0_ns) as f64;
                    let elapsed = (now_ns - m.t0_ns) as f64;
                    // Keep the pulse rate; end the move at its last whole pulse.
                    m.dpan = ep;
                    m.dpitch = et;
                    m.t1_ns = m.t0_ns + elapsed.min(span) as u64;
                }
            }
            HostCommand::ClearFaults { .. } => self.latched = 0,
        }
        status |= self.latched;
        let (pan_target, pitch_target) = self.final_counts();
        Ack {
            seq: cmd.seq(),
            status,
            device_time_us: now_ns.saturating_sub(self.boot_ns) / 1000,
            pan_count,
            pitch_count,
            pan_target,
            pitch_target,
            queued_us,
        }
    }

    /// The acknowledgement of a frame that was not a valid command.
    pub fn bad_command(&mut self, now_ns: u64) -> Ack {
        self.counters.bad_commands += 1;
        let (pan_count, pitch_count) = self.counts_at(now_ns);
        let (pan_target, pitch_target) = self.final_counts();
        Ack {
            seq: 0,
            status: ack_status::BAD_COMMAND | self.latched,
            device_time_us: now_ns.saturating_sub(self.boot_ns) / 1000,
            pan_count,
            pitch_count,
            pan_target,
            pitch_target,
            queued_us: (self.queue_end_ns().saturating_sub(now_ns) / 1000) as u32,
        }
    }

    /// A corrupt frame arrived (reported in the next acknowledgement).
    pub fn note_rx_error(&mut self) {
        self.counters.rx_errors += 1;
        self.rx_error = true;
    }

    /// True table angles (pan_deg, pitch_deg) at `t_ns`, after backlash.
    /// Before the kept history the oldest known state is returned (counted).
    pub fn angles_deg_at(&self, t_ns: u64) -> (f64, f64) {
        let (p, t) = self.state_at(t_ns);
        let q = self.cfg.deg_per_pulse;
        (self.cfg.home_pan_deg + p.table * q, self.cfg.home_pitch_deg + t.table * q)
    }

    /// Motor-side angles (pulse count × 0.001°) at `t_ns`, before backlash.
    pub fn motor_deg_at(&self, t_ns: u64) -> (f64, f64) {
        let (p, t) = self.state_at(t_ns);
        let q = self.cfg.deg_per_pulse;
        (self.cfg.home_pan_deg + p.motor * q, self.cfg.home_pitch_deg + t.motor * q)
    }

    /// Whether `t_ns` is older than the kept history.
    pub fn before_history(&self, t_ns: u64) -> bool {
        t_ns < self.base_t_ns && !self.moves.is_empty()
    }
}

impl TurntableTruth for StepperModel {
    fn angles_deg_at(&self, stamp_ns: u64) -> (f64, f64) {
        StepperModel::angles_deg_at(self, stamp_ns)
    }
}

/// One [`StepperModel`] shared between the device side and the ray caster.
///
/// As a [`MotionController`] it is the offline loop-back: commands reach the
/// model at the caller's `now_ns` and the acknowledgement arrives at once.
#[derive(Debug, Clone)]
pub struct SharedStepper(Arc<Mutex<StepperModel>>);

impl SharedStepper {
    pub fn new(model: StepperModel) -> Self {
        Self(Arc::new(Mutex::new(model)))
    }

    /// The model (a poisoned lock only means a panicking test thread; the
    /// model itself is always consistent between calls).
    pub fn lock(&self) -> MutexGuard<'_, StepperModel> {
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl TurntableTruth for SharedStepper {
    fn angles_deg_at(&self, stamp_ns: u64) -> (f64, f64) {
        self.lock().angles_deg_at(stamp_ns)
    }
}

impl MotionController for SharedStepper {
    fn transact(&mut self, cmd: &HostCommand, now_ns: u64) -> Result<Received, MotionError> {
        let ack = self.lock().handle(cmd, now_ns);
        Ok(Received { ack, host_send_ns: now_ns, host_receive_ns: now_ns })
    }
}

/// The virtual motion controller on a pty (CLOCK_MONOTONIC time).
pub struct VirtualStepper {
    handle: DeviceHandle,
    model: SharedStepper,
}

impl VirtualStepper {
    /// Serves `model` on a pty linked at `path`; the model's boot time should
    /// be CLOCK_MONOTONIC (e.g. `StepperModel::new(cfg, monotonic_ns())`).
    pub fn spawn(path: &Path, model: SharedStepper) -> io::Result<Self> {
        let shared = model.clone();
        let mut decoder = LineDecoder::new();
        let mut buf = [0u8; 256];
        let mut rng = ChaCha8Rng::seed_from_u64(0x5e99e7);
        let serve = move |link: &mut PtyLink, ctl: &DeviceControl| -> io::Result<()> {
            let n = link.read_timeout(&mut buf, Duration::from_millis(10))?;
            for &b in &buf[..n] {
                let reply = match decoder.push(b) {
                    None => continue,
                    Some(Decoded::Dropped(_)) => {
                        shared.lock().note_rx_error();
                        continue;
                    }
                    Some(Decoded::Frame(body)) => {
                        let now = monotonic_ns();
                        match HostCommand::parse(body) {
                            Ok(cmd) => shared.lock().handle(&cmd, now),
                            Err(_) => shared.lock().bad_command(now),
                        }
                    }
                };
                if ctl.mute() {
                    continue;
                }
                let junk = ctl.take_garbage();
                if junk > 0 {
                    link.write_or_drop(&garbage(junk, &mut rng))?;
                }
                link.write_or_drop(reply.encode().as_bytes())?;
            }
            Ok(())
        };
        let handle = DeviceHandle::spawn("virtual-stepper", path, serve)?;
        Ok(Self { handle, model })
    }

    pub fn model(&self) -> &SharedStepper {
        &self.model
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

    const MS: u64 = 1_000_000;

    fn tick(seq: u32, pan: i32, pitch: i32, us: u32) -> HostCommand {
        HostCommand::Tick { seq, pan_pulses: pan, pitch_pulses: pitch, duration_us: us }
    }

    #[test]
    fn pulses_become_angles_spread_over_the_tick() {
        let mut m = StepperModel::new(StepperConfig { backlash_deg: 0.0, ..Default::default() }, 0);
        let a = m.handle(&tick(1, 80, -40, 5000), 10 * MS);
        assert_eq!((a.pan_count, a.pan_target, a.pitch_target, a.queued_us), (0, 80, -40, 0));
        let (pan, pitch) = m.angles_deg_at(10 * MS + 2_500_000);
        assert!((pan - 0.04).abs() < 1e-12 && (pitch + 0.02).abs() < 1e-12, "{pan} {pitch}");
        assert_eq!(m.angles_deg_at(15 * MS), (0.08, -0.04));
        let a = m.handle(&tick(2, 0, 0, 5000), 12 * MS);
        assert_eq!((a.pan_count, a.queued_us, a.device_time_us), (32, 3000, 12_000));
    }

    #[test]
    fn backlash_shows_on_reversal_only() {
        let mut m = StepperModel::new(StepperConfig::default(), 0);
        // +1° then back -1°.
        m.handle(&tick(1, 1000, 0, 50_000), 0);
        let (after_up, _) = m.angles_deg_at(50 * MS);
        assert!((after_up - 0.995).abs() < 1e-12, "trails by half the play: {after_up}");
        // Reversal: the first 0.01° of motor motion leaves the table still.
        m.handle(&tick(2, -10, 0, 10_000), 50 * MS);
        assert!((m.angles_deg_at(60 * MS).0 - 0.995).abs() < 1e-12);
        assert!((m.motor_deg_at(60 * MS).0 - 0.990).abs() < 1e-12);
        m.handle(&tick(3, -990, 0, 50_000), 60 * MS);
        let (back, _) = m.angles_deg_at(110 * MS);
        // Motor at 0, table half the play above: repeatability = the play.
        assert!((back - 0.005).abs() < 1e-12, "{back}");
        assert!((after_up - back - 0.99).abs() < 1e-12);
    }

    #[test]
    fn limit_switch_cuts_and_latches_until_cleared() {
        let cfg = StepperConfig { pan_switch_deg: (-0.05, 0.05), ..Default::default() };
        let mut m = StepperModel::new(cfg, 0);
        let a = m.handle(&tick(1, 80, 0, 5000), 0);
        assert_eq!(a.pan_target, 50);
        assert_ne!(a.status & ack_status::PAN_LIMIT, 0);
        assert_ne!(a.status & ack_status::TRUNCATED, 0);
        let a = m.handle(&tick(2, 10, 0, 5000), 5 * MS);
        assert_eq!(a.pan_target, 50, "no pulse past the switch");
        let a = m.handle(&tick(3, -20, 0, 5000), 10 * MS);
        assert_eq!(a.pan_target, 30, "away from the switch is allowed");
        assert_ne!(a.status & ack_status::PAN_LIMIT, 0, "still latched");
        let a = m.handle(&HostCommand::ClearFaults { seq: 4 }, 20 * MS);
        assert_eq!(a.status & ack_status::PAN_LIMIT, 0);
    }

    #[test]
    fn over_rate_and_overfull_ticks_are_refused() {
        let mut m = StepperModel::new(StepperConfig::default(), 0);
        let a = m.handle(&tick(1, 101, 0, 5000), 0); // 20.2 kpulse/s
        assert_ne!(a.status & ack_status::OVER_RATE, 0);
        assert_eq!(a.pan_target, 0);
        for i in 0..10 {
            let a = m.handle(&tick(2 + i, 10, 0, 5000), 0);
            assert_eq!(a.status & ack_status::QUEUE_FULL, 0, "tick {i}");
        }
        let a = m.handle(&tick(20, 10, 0, 5000), 0);
        assert_ne!(a.status & ack_status::QUEUE_FULL, 0);
        assert_eq!(a.pan_target, 100);
    }

    #[test]
    fn stop_drops_the_queue() {
        let mut m = StepperModel::new(StepperConfig { backlash_deg: 0.0, ..Default::default() }, 0);
        m.handle(&tick(1, 100, 0, 10_000), 0);
        m.handle(&tick(2, 100, 0, 10_000), 0);
        let a = m.handle(&HostCommand::Stop { seq: 3 }, 5 * MS);
        assert_eq!((a.pan_count, a.pan_target), (50, 50));
        assert_eq!(m.angles_deg_at(30 * MS).0, 0.05);
    }

    #[test]
    fn history_answers_for_the_last_second() {
        let mut m = StepperModel::new(StepperConfig { backlash_deg: 0.0, ..Default::default() }, 0);
        for i in 0..1000u64 {
            m.handle(&tick(i as u32 + 1, 10, 0, 5000), i * 5 * MS);
        }
        // At 4.995 s: 999 ticks out → 9.99°; 1.5 s earlier: 3.495 s → 6.99°.
        let now = 4_995 * MS;
        assert!((m.angles_deg_at(now).0 - 9.99).abs() < 1e-9);
        assert!((m.angles_deg_at(now - 1_500 * MS).0 - 6.99).abs() < 1e-9);
        assert!(!m.before_history(now - 1_500 * MS));
        assert!(m.before_history(now - 3_000 * MS));
    }
}
