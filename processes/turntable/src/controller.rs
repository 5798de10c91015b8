//! The controller loop's logic: one tick = plan, send the tick's pulses,
//! book the acknowledgement, publish a `TurntableState`. Generic over the
//! hardware ([`MotionController`]) so that the same code runs against the
//! serial controller, the virtual one on a pty, or an offline model.

use tilt3d_config::{TurntableConfig, TurntableLimits, TurntableSegment};
use tilt3d_shared_types::{
    TurntableCommand, TurntableCommandKind, TurntableReply, TurntableState, turntable_faults, turntable_flags,
};

use crate::motion::{MotionPlanner, Refusal, TickPulses};
use crate::protocol::{Ack, HostCommand, QUEUE_MAX_US, TICK_MAX_US, ack_status};
use crate::serial_line::RoundTripClock;

/// An acknowledgement and when it arrived (host CLOCK_MONOTONIC, or
/// simulated time offline).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Received {
    pub ack: Ack,
    /// When the command went out (just before the write).
    pub host_send_ns: u64,
    /// When the acknowledgement's last byte arrived.
    pub host_receive_ns: u64,
}

/// Why a transaction with the motion controller failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MotionError {
    #[error("motion controller did not acknowledge within {ms} ms")]
    Timeout { ms: u64 },
    #[error("motion controller {0}")]
    Lost(String),
}

/// The pulse-output motion controller (protocol in [`crate::protocol`]).
pub trait MotionController: Send {
    /// Sends `cmd` and waits for its acknowledgement. `now_ns` is the
    /// caller's time (backends with a real clock stamp receipt themselves).
    fn transact(&mut self, cmd: &HostCommand, now_ns: u64) -> Result<Received, MotionError>;

    /// Tries to reach a lost controller again.
    fn reconnect(&mut self) -> Result<(), MotionError> {
        Ok(())
    }
}

/// The gear play between motor and table (docs/system.md §2: repeatability
/// 0.01° "because of backlash"): the table stays put while the motor crosses
/// the play after a reversal, then follows half the play behind the motor.
/// Used to estimate the table angle from the pulse count.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Backlash {
    half_play: f64,
    table: f64,
}

impl Backlash {
    /// Play of `play` (any unit), table centred on the motor at `motor`.
    pub fn new(play: f64, motor: f64) -> Self {
        Self { half_play: play / 2.0, table: motor }
    }

    /// The table position once the motor has moved (monotonically) to `motor`.
    pub fn update(&mut self, motor: f64) -> f64 {
        self.table = self.table.clamp(motor - self.half_play, motor + self.half_play);
        self.table
    }

    pub fn table(&self) -> f64 {
        self.table
    }
}

/// Timing of the controller loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerSettings {
    /// Nominal tick, ns (1 / `state_rate_hz`).
    pub tick_ns: u64,
    /// Silence after which the controller counts as lost, ns.
    pub lost_after_ns: u64,
    /// How often a lost controller is looked for again, ns.
    pub reconnect_every_ns: u64,
}

impl ControllerSettings {
    pub fn from_config(cfg: &TurntableConfig) -> Self {
        Self {
            tick_ns: (1e9 / cfg.state_rate_hz).round() as u64,
            lost_after_ns: cfg.lost_after_ms * 1_000_000,
            reconnect_every_ns: cfg.reconnect_ms * 1_000_000,
        }
    }
}

/// Counters for the heartbeat.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ControllerCounters {
    pub ticks: u64,
    pub acks: u64,
    pub timeouts: u64,
    /// The controller's counts differed from what was sent and were adopted.
    pub resyncs: u64,
    pub device_lost: u64,
    pub reconnects: u64,
    pub commands_accepted: u64,
    pub commands_refused: u64,
    /// Acks flagging a corrupt frame at the controller.
    pub device_rx_errors: u64,
    /// Ticks the controller refused or cut (limit switch, rate, queue).
    pub device_refusals: u64,
}

/// The turntable controller: planner + bookkeeping + device.
pub struct TurntableController<C: MotionController> {
    device: C,
    planner: MotionPlanner,
    settings: ControllerSettings,
    clock: RoundTripClock,
    pan_play: Backlash,
    pitch_play: Backlash,
    seq: u32,
    state: TurntableState,
    synced: bool,
    /// An acknowledgement was ever booked: the angles are the controller's.
    position_known: bool,
    lost: bool,
    timed_out: bool,
    limit_faults: u32,
    clear_pending: bool,
    last_ok_ns: u64,
    last_reconnect_ns: u64,
    queued_us: u32,
    prev_tick: TickPulses,
    last_step_ns: Option<u64>,
    counters: ControllerCounters,
}

impl<C: MotionController> TurntableController<C> {
    /// A controller that learns the table's position from the first
    /// acknowledgement and then runs `program` if `start_program`.
    pub fn new(
        settings: ControllerSettings,
        limits: TurntableLimits,
        program: Vec<TurntableSegment>,
        start_program: bool,
        device: C,
    ) -> Result<Self, Refusal> {
        let play_pulses = limits.backlash_deg / limits.deg_per_pulse;
        let mut planner = MotionPlanner::new(limits, program, 0.0, 0.0)?;
        if start_program {
            planner.run_program();
        }
        Ok(Self {
            device,
            planner,
            settings,
            clock: RoundTripClock::default(),
            pan_play: Backlash::new(play_pulses, 0.0),
            pitch_play: Backlash::new(play_pulses, 0.0),
            seq: 0,
            state: TurntableState {
                seq: 0,
                stamp_ns: 0,
                pan_deg: 0.0,
                pitch_deg: 0.0,
                pan_rate_dps: 0.0,
                pitch_rate_dps: 0.0,
                flags: 0,
                fault_bits: 0,
            },
            synced: false,
            position_known: false,
            lost: false,
            timed_out: false,
            limit_faults: 0,
            clear_pending: false,
            last_ok_ns: 0,
            last_reconnect_ns: 0,
            queued_us: 0,
            prev_tick: TickPulses::default(),
            last_step_ns: None,
            counters: ControllerCounters::default(),
        })
    }

    pub fn planner(&self) -> &MotionPlanner {
        &self.planner
    }
    pub fn counters(&self) -> ControllerCounters {
        self.counters
    }
    pub fn device(&self) -> &C {
        &self.device
    }
    pub fn device_mut(&mut self) -> &mut C {
        &mut self.device
    }
    /// The most recent state (what [`TurntableController::step`] returned).
    pub fn state(&self) -> TurntableState {
        self.state
    }
    /// Whether the first acknowledgement since connecting has been booked.
    pub fn synced(&self) -> bool {
        self.synced
    }

    /// Whether any acknowledgement was booked, i.e. [`TurntableController::step`]'s
    /// angles are the controller's counts. Before that they are a
    /// placeholder (0°, 0°) that must not be published: after a restart of
    /// this process the table is wherever the controller's cumulative
    /// counts say, not at 0°.
    pub fn position_known(&self) -> bool {
        self.position_known
    }

    /// Replaces the program (checked) and starts it.
    pub fn set_program(&mut self, program: Vec<TurntableSegment>) -> Result<(), Refusal> {
        self.planner.set_program(program)?;
        self.clear_pending = true;
        Ok(())
    }

    /// Validates and executes a command; the reply says why not.
    pub fn handle_command(&mut self, cmd: &TurntableCommand) -> TurntableReply {
        let moves = matches!(
            TurntableCommandKind::from_u32(cmd.kind),
            Some(TurntableCommandKind::MoveTo | TurntableCommandKind::RunProgram)
        );
        let result = if moves && self.lost { Err(Refusal::DeviceLost) } else { self.planner.command(cmd) };
        match result {
            Ok(()) => {
                self.counters.commands_accepted += 1;
                // A new motion request acknowledges any limit fault.
                self.clear_pending |= moves;
                TurntableReply::accepted()
            }
            Err(r) => {
                self.counters.commands_refused += 1;
                tracing::warn!(kind = cmd.kind, reason = %r, "turntable command refused");
                TurntableReply::refused(&r.to_string())
            }
        }
    }

    fn next_seq(&mut self) -> u32 {
        self.seq = self.seq.wrapping_add(1).max(1);
        self.seq
    }

    /// One controller tick at `now_ns`: plan, send, book, return the state.
    pub fn step(&mut self, now_ns: u64) -> TurntableState {
        self.counters.ticks += 1;
        self.state.seq += 1;
        if self.lost {
            if now_ns.saturating_sub(self.last_reconnect_ns) >= self.settings.reconnect_every_ns {
                self.last_reconnect_ns = now_ns;
                match self.device.reconnect() {
                    Ok(()) => {
                        tracing::info!("motion controller reconnected");
                        self.counters.reconnects += 1;
                        self.lost = false;
                        self.synced = false;
                        self.last_ok_ns = now_ns;
                    }
                    Err(e) => tracing::debug!(error = %e, "motion controller still lost"),
                }
            }
            if self.lost {
                self.state.flags &= !turntable_flags::MOVING;
                self.state.fault_bits = self.fault_bits();
                return self.state;
            }
        }
        if self.clear_pending && self.synced {
            let seq = self.next_seq();
            if let Ok(r) = self.device.transact(&HostCommand::ClearFaults { seq }, now_ns) {
                self.clear_pending = false;
                self.limit_faults = 0;
                self.book(r, now_ns, TickPulses::default());
            }
        }
        let tick = if self.synced {
            // Each tick covers the host time since the previous one, plus a
            // correction that keeps half a nominal tick queued at the
            // controller (host jitter never starves it, a burst of late ticks
            // never overfills it). The planner runs on the durations actually
            // sent, i.e. on the controller's clock of the motion.
            let nominal = self.settings.tick_ns as i64;
            let elapsed = match self.last_step_ns {
                Some(prev) => (now_ns.saturating_sub(prev) as i64).min(4 * nominal),
                None => nominal,
            };
            let queued = i64::from(self.queued_us) * 1000;
            let room = i64::from(QUEUE_MAX_US) * 1000 - queued - nominal;
            let dur = (elapsed + (nominal / 2 - queued) / 2).clamp(1000, room.max(1000));
            self.planner.advance(dur as u64)
        } else {
            TickPulses { pan_pulses: 0, pitch_pulses: 0, duration_ns: self.settings.tick_ns }
        };
        let seq = self.next_seq();
        let cmd = HostCommand::Tick {
            seq,
            pan_pulses: tick.pan_pulses,
            pitch_pulses: tick.pitch_pulses,
            duration_us: ((tick.duration_ns / 1000) as u32).clamp(1, TICK_MAX_US),
        };
        self.last_step_ns = Some(now_ns);
        match self.device.transact(&cmd, now_ns) {
            Ok(r) => self.book(r, now_ns, tick),
            Err(MotionError::Timeout { ms }) => {
                self.counters.timeouts += 1;
                self.timed_out = true;
                tracing::debug!(ms, "motion controller ack timeout");
                if now_ns.saturating_sub(self.last_ok_ns) >= self.settings.lost_after_ns {
                    self.mark_lost(now_ns, "silent");
                }
            }
            Err(MotionError::Lost(why)) => self.mark_lost(now_ns, &why),
        }
        self.state.fault_bits = self.fault_bits();
        self.state
    }

    fn mark_lost(&mut self, now_ns: u64, why: &str) {
        if !self.lost {
            tracing::warn!(reason = why, "motion controller lost; angles frozen at the last known ones");
            self.counters.device_lost += 1;
        }
        self.lost = true;
        self.last_step_ns = None;
        self.last_reconnect_ns = now_ns;
        self.state.flags &= !(turntable_flags::MOVING | turntable_flags::SETTLED);
    }

    fn fault_bits(&self) -> u32 {
        let mut f = self.limit_faults;
        if self.timed_out {
            f |= turntable_faults::DEVICE_TIMEOUT;
        }
        if self.lost {
            f |= turntable_faults::DEVICE_LOST;
        }
        f
    }

    /// Books one acknowledgement of a command that carried `tick`.
    fn book(&mut self, r: Received, now_ns: u64, tick: TickPulses) {
        let ack = r.ack;
        self.counters.acks += 1;
        self.timed_out = false;
        self.last_ok_ns = now_ns;
        self.clock.observe(ack.device_time_us.saturating_mul(1000), r.host_send_ns, r.host_receive_ns);
        if ack.status & ack_status::RX_ERROR != 0 {
            self.counters.device_rx_errors += 1;
        }
        if ack.status & (ack_status::OVER_RATE | ack_status::QUEUE_FULL | ack_status::TRUNCATED) != 0 {
            self.counters.device_refusals += 1;
            tracing::warn!(status = format_args!("{:#x}", ack.status), "motion controller refused pulses");
        }
        self.limit_faults = 0;
        if ack.status & ack_status::PAN_LIMIT != 0 {
            self.limit_faults |= turntable_faults::PAN_LIMIT;
        }
        if ack.status & ack_status::PITCH_LIMIT != 0 {
            self.limit_faults |= turntable_faults::PITCH_LIMIT;
        }
        let play_pulses = self.planner.limits().backlash_deg / self.planner.limits().deg_per_pulse;
        if !self.synced {
            // The controller's counts are cumulative since its power-up (the
            // homed 0°, 0°) and survive this process: they are the table's
            // angles, whatever this process planned before a restart or a
            // reconnect. The play's side is unknown: centred (±half the
            // backlash, within the 0.01° repeatability of docs/system.md §2).
            self.planner.place(ack.pan_target, ack.pitch_target);
            self.pan_play = Backlash::new(play_pulses, ack.pan_count as f64);
            self.pitch_play = Backlash::new(play_pulses, ack.pitch_count as f64);
            self.synced = true;
            let q = self.planner.limits().deg_per_pulse;
            let first = !self.position_known;
            self.position_known = true;
            tracing::info!(
                pan_deg = ack.pan_count as f64 * q,
                pitch_deg = ack.pitch_count as f64 * q,
                pan_count = ack.pan_count,
                pitch_count = ack.pitch_count,
                still_queued_us = ack.queued_us,
                controller_up_s = ack.device_time_us as f64 * 1e-6,
                program = self.planner.program_running(),
                "{}",
                if first {
                    "motion controller position adopted: motion continues from the table's angles"
                } else {
                    "motion controller position adopted again after the reconnect"
                }
            );
        } else if self.planner.resync(ack.pan_target, ack.pitch_target) {
            self.counters.resyncs += 1;
            tracing::warn!(
                pan_target = ack.pan_target,
                pitch_target = ack.pitch_target,
                "controller counts differ from the pulses sent; adopted"
            );
        }
        self.queued_us = ack.queued_us;
        let q = self.planner.limits().deg_per_pulse;
        let pan = self.pan_play.update(ack.pan_count as f64) * q;
        let pitch = self.pitch_play.update(ack.pitch_count as f64) * q;
        // At the ack instant the controller executes the previous tick if
        // anything was still queued, else this one starts.
        let running = if ack.queued_us > 0 { self.prev_tick } else { tick };
        let rate =
            |p: i32| if running.duration_ns > 0 { f64::from(p) * q / (running.duration_ns as f64 * 1e-9) } else { 0.0 };
        let stamp = self.clock.to_host_ns(ack.device_time_us.saturating_mul(1000)).unwrap_or(r.host_receive_ns);
        let pending = ack.pan_count != ack.pan_target || ack.pitch_count != ack.pitch_target;
        let moving = pending || tick.pan_pulses != 0 || tick.pitch_pulses != 0;
        let mut flags = 0;
        if moving {
            flags |= turntable_flags::MOVING;
        }
        if !moving && self.planner.at_goal() {
            flags |= turntable_flags::SETTLED;
        }
        if self.planner.program_running() {
            flags |= turntable_flags::PROGRAM_RUNNING;
        }
        self.state.stamp_ns = stamp.max(self.state.stamp_ns);
        self.state.pan_deg = pan;
        self.state.pitch_deg = pitch;
        self.state.pan_rate_dps = rate(running.pan_pulses);
        self.state.pitch_rate_dps = rate(running.pitch_pulses);
        self.state.flags = flags;
        if tick.duration_ns > 0 {
            self.prev_tick = tick;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backlash_holds_the_table_through_a_reversal() {
        let mut b = Backlash::new(10.0, 0.0);
        assert_eq!(b.update(100.0), 95.0); // follows 5 pulses behind
        assert_eq!(b.update(92.0), 95.0); // reversal: inside the play
        assert_eq!(b.update(90.0), 95.0);
        assert_eq!(b.update(80.0), 85.0); // now 5 ahead
    }
}
