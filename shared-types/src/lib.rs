//! tilt3d wire types: the fixed-layout messages that cross process
//! boundaries through iceoryx2 shared memory, the service names they travel
//! on, and the invariants every producer and consumer relies on.
//!
//! Every type here is `#[repr(C)]`, `Copy`, `bytemuck::Pod` and iceoryx2
//! `ZeroCopySend`, with a compile-time size and alignment assertion. The
//! iceoryx2 type check compares only type name, size and alignment
//! (docs/iceoryx2-notes.md §1.3), so every type name carries [`WIRE_VERSION`]:
//! **bump it on any layout change** and processes built from different
//! commits refuse to connect instead of misreading bytes.
//!
//! Clocks: every `*_stamp_ns` is CLOCK_MONOTONIC in nanoseconds, the same
//! clock in every process of the group.
//!
//! Units are in the field names (`_cm`, `_m`, `_deg`, `_dps`, `_mps`, `_ns`).

#![no_std]
#![forbid(unsafe_op_in_unsafe_fn)]

use bytemuck::{Pod, Zeroable};
use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

pub mod recording;
pub mod services;

/// Wire-format version. Part of every iceoryx2 type name (`tilt3d.<Type>.v<N>`).
/// A change of any struct below must bump it, together with the literal in
/// each `#[type_name]` (a unit test checks they agree).
pub const WIRE_VERSION: u32 = 2;

/// Capacity of [`ScanPacket::ranges`]: the largest LMS291 variant
/// (100° at 0.25° = 401 values; 180° at 0.5° = 361; 1° = 181 / 101).
pub const MAX_BEAMS: usize = 401;

/// Range values at or above this are not distances: the scanner reported
/// "no echo" (out of range, low reflectivity, grazing incidence), dazzle or an
/// invalid measurement (docs/system.md §1, §6.3). The driver maps the scanner's own
/// codes (`mask − 8 ..= mask` of the distance field, docs/lms2xx-protocol.md §4.2)
/// onto `NO_ECHO_MIN + (code − (mask − 8))`, so the reason survives.
pub const NO_ECHO_MIN: u16 = 8192;
/// Scanner code "measured value > maximum value" (0x1FF7 in 13-bit modes).
pub const NO_ECHO_OUT_OF_RANGE: u16 = NO_ECHO_MIN;
/// Scanner code "error when reading channel 1" (0x1FFA).
pub const NO_ECHO_CHANNEL_ERROR: u16 = NO_ECHO_MIN + 3;
/// Scanner code "signal-to-noise ratio too small" (0x1FFB).
pub const NO_ECHO_LOW_SNR: u16 = NO_ECHO_MIN + 4;
/// Scanner code "operation overflow" (0x1FFD).
pub const NO_ECHO_OVERFLOW: u16 = NO_ECHO_MIN + 6;
/// Scanner code "dazzling" (0x1FFE), or a value whose dazzle flag bit was set.
pub const NO_ECHO_DAZZLE: u16 = NO_ECHO_MIN + 7;
/// Scanner code "measurement not valid" (0x1FFF).
pub const NO_ECHO_INVALID: u16 = NO_ECHO_MIN + 8;

/// One mirror revolution of the LMS291: 75 rev/s (docs/system.md §1).
pub const LMS_REVOLUTION_NS: u64 = 13_333_333;

/// Units of [`ScanPacket::ranges`].
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RangeUnit {
    Centimetre = 0,
    Millimetre = 1,
}

impl RangeUnit {
    /// The unit of a [`ScanPacket::unit`] byte; `None` for any other value.
    pub fn from_u8(v: u8) -> Option<Self> {
        match v {
            0 => Some(Self::Centimetre),
            1 => Some(Self::Millimetre),
            _ => None,
        }
    }
}

/// One complete scan of the LMS291, as the scanner process publishes it.
///
/// Beam `j` (0 ≤ j < `value_count`) points at polar angle
/// `start_angle_cdeg/100 + j · resolution_cdeg/100` degrees in the scan
/// plane (λ of Eq. 1; 0 = straight ahead along x₂, positive to the left).
/// Its own time follows from the interlace model, see
/// [`ScanPacket::beam_stamp_ns`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Pod, Zeroable, ZeroCopySend)]
#[type_name("tilt3d.ScanPacket.v2")]
pub struct ScanPacket {
    /// Scanner-process sequence number, +1 per published scan. A gap means a
    /// scan was lost or dropped as corrupt; consumers must not treat the
    /// scans on either side as neighbours (DAF, Eq. 10).
    pub seq: u64,
    /// Time of beam 0 of the first interlaced revolution (CLOCK_MONOTONIC).
    pub first_beam_stamp_ns: u64,
    /// Time of the last beam measured (the last beam of the last revolution).
    pub last_beam_stamp_ns: u64,
    /// When the last byte of the telegram arrived at the host.
    pub host_receive_stamp_ns: u64,
    /// When the scanner process published the packet (for latency records).
    pub publish_stamp_ns: u64,
    /// Angle of beam 0 in 1/100 degree: −9000 for the 180° field, −5000 for 100°.
    pub start_angle_cdeg: i16,
    /// Angular step between beams, 1/100 degree: 25, 50 or 100.
    pub resolution_cdeg: u16,
    /// Field of view, degrees: 100 or 180.
    pub field_of_view_deg: u16,
    /// Number of valid entries in `ranges`.
    pub value_count: u16,
    /// Mirror revolutions that make up this scan: 1 (1°), 2 (0.5°), 4 (0.25°).
    pub interlace: u8,
    /// [`RangeUnit`] as u8.
    pub unit: u8,
    /// The scanner's status byte of this telegram (docs/lms2xx-protocol.md §1.4).
    pub telegram_status: u8,
    /// Reserved, zero.
    pub _reserved: u8,
    /// Count of beams whose field/flag bits were set (informational).
    pub flagged_beams: u16,
    /// Reserved, zero.
    pub _reserved2: [u8; 2],
    /// Query mode: from the request written to the last byte of its reply,
    /// µs, so `host_receive_stamp_ns − 1000 · reply_wait_us` is when the
    /// host's 40 ms query cycle asked for this scan (docs/system.md §1). 0 when
    /// the scanner streams.
    pub reply_wait_us: u32,
    /// Distances in `unit`; values ≥ [`NO_ECHO_MIN`] are no-echo codes.
    /// Entries at and beyond `value_count` are zero.
    pub ranges: [u16; MAX_BEAMS],
    /// Padding to an 8-byte multiple, zero.
    pub _pad: [u8; 2],
}

const _: () = assert!(core::mem::size_of::<ScanPacket>() == 864);
const _: () = assert!(core::mem::align_of::<ScanPacket>() == 8);

impl ScanPacket {
    /// An all-zero packet (no beams).
    pub const fn zeroed() -> Self {
        // SAFETY-free: every field is an integer or an array of integers.
        Self {
            seq: 0,
            first_beam_stamp_ns: 0,
            last_beam_stamp_ns: 0,
            host_receive_stamp_ns: 0,
            publish_stamp_ns: 0,
            start_angle_cdeg: 0,
            resolution_cdeg: 0,
            field_of_view_deg: 0,
            value_count: 0,
            interlace: 0,
            unit: 0,
            telegram_status: 0,
            _reserved: 0,
            flagged_beams: 0,
            _reserved2: [0; 2],
            reply_wait_us: 0,
            ranges: [0; MAX_BEAMS],
            _pad: [0; 2],
        }
    }

    /// The valid ranges.
    pub fn ranges(&self) -> &[u16] {
        &self.ranges[..(self.value_count as usize).min(MAX_BEAMS)]
    }

    /// Polar angle λ_j of beam `j` in degrees (Eq. 1).
    pub fn beam_angle_deg(&self, j: usize) -> f64 {
        f64::from(self.start_angle_cdeg) / 100.0 + j as f64 * f64::from(self.resolution_cdeg) / 100.0
    }

    /// Scan phase of beam `j` in mirror revolutions since beam 0.
    ///
    /// Interlace model (docs/lms2xx-protocol.md §4.4): a scan of `interlace`
    /// revolutions measures beams `j ≡ p (mod interlace)` in revolution `p`,
    /// each revolution sweeping the field of view in `fov/360` of a turn.
    fn beam_phase(&self, j: usize) -> f64 {
        let il = usize::from(self.interlace.max(1));
        let per_pass = (usize::from(self.value_count).max(1) - 1) / il;
        let pass = j % il;
        let k = j / il;
        let sweep = f64::from(self.field_of_view_deg) / 360.0;
        let within = if per_pass == 0 { 0.0 } else { k as f64 / per_pass as f64 };
        pass as f64 + within * sweep
    }

    /// When the host asked for this scan (query mode), from
    /// [`Self::reply_wait_us`]; `None` when the scanner streams.
    pub fn request_stamp_ns(&self) -> Option<u64> {
        (self.reply_wait_us > 0)
            .then(|| self.host_receive_stamp_ns.saturating_sub(u64::from(self.reply_wait_us) * 1000))
    }

    /// The time of beam `j`, interpolated between `first_beam_stamp_ns` and
    /// `last_beam_stamp_ns` by the interlace model. The table turns up to
    /// 0.43° within one scan (docs/system.md §2), so each beam is transformed with
    /// the turntable angles and robot pose of this time, not the scan's.
    pub fn beam_stamp_ns(&self, j: usize) -> u64 {
        let n = usize::from(self.value_count);
        if n == 0 {
            return self.first_beam_stamp_ns;
        }
        self.stamp_at_phase_ns(self.beam_phase(j.min(n - 1)), self.last_beam_phase())
    }

    /// [`Self::beam_stamp_ns`] of the beam whose phase is `phase`, given
    /// `last_phase` = [`Self::last_beam_phase`]; bit for bit the same time.
    /// For consumers that time every beam of many scans: the phases depend
    /// only on `value_count`, `interlace` and `field_of_view_deg`, so they
    /// can be kept from [`Self::beam_phase_table`] while those repeat.
    #[inline]
    pub fn stamp_at_phase_ns(&self, phase: f64, last_phase: f64) -> u64 {
        let span = self.last_beam_stamp_ns.saturating_sub(self.first_beam_stamp_ns) as f64;
        if last_phase <= 0.0 {
            return self.first_beam_stamp_ns;
        }
        self.first_beam_stamp_ns + (span * phase / last_phase + 0.5) as u64
    }

    /// Writes the scan phase of beams `0..value_count` (as far as `phases`
    /// reaches) into `phases` and returns [`Self::last_beam_phase`]; see
    /// [`Self::stamp_at_phase_ns`].
    pub fn beam_phase_table(&self, phases: &mut [f64]) -> f64 {
        let n = usize::from(self.value_count).min(phases.len());
        for (j, p) in phases[..n].iter_mut().enumerate() {
            *p = self.beam_phase(j);
        }
        self.last_beam_phase()
    }

    /// Phase of the beam measured last (in revolutions since beam 0).
    pub fn last_beam_phase(&self) -> f64 {
        let n = usize::from(self.value_count);
        if n == 0 {
            return 0.0;
        }
        let il = usize::from(self.interlace.max(1));
        // The last measured beam is the last one of the last revolution.
        let mut best = 0.0f64;
        for p in 0..il.min(n) {
            let last_j = p + ((n - 1 - p) / il) * il;
            best = best.max(self.beam_phase(last_j));
        }
        best
    }
}

/// Bits of [`TurntableState::flags`].
pub mod turntable_flags {
    /// At least one axis is moving (commanded rate ≠ 0 in this tick).
    pub const MOVING: u32 = 1 << 0;
    /// Both axes at their target and the backlash taken up.
    pub const SETTLED: u32 = 1 << 1;
    /// A program (hold/nod/sweep) is running.
    pub const PROGRAM_RUNNING: u32 = 1 << 2;
}

/// Bits of [`TurntableState::fault_bits`].
pub mod turntable_faults {
    /// The motion controller did not answer in time.
    pub const DEVICE_TIMEOUT: u32 = 1 << 0;
    /// The motion controller's port is gone; angles are the last known ones.
    pub const DEVICE_LOST: u32 = 1 << 1;
    /// A pan limit stopped the motion.
    pub const PAN_LIMIT: u32 = 1 << 2;
    /// A pitch limit stopped the motion.
    pub const PITCH_LIMIT: u32 = 1 << 3;
}

/// The turntable's angles at one instant (docs/system.md §2), published at ≥ 200 Hz.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
#[type_name("tilt3d.TurntableState.v2")]
pub struct TurntableState {
    pub seq: u64,
    /// The instant the angles below hold (CLOCK_MONOTONIC).
    pub stamp_ns: u64,
    /// Pan γ_h, degrees, [−150, +150], positive turns the scanner to the left.
    pub pan_deg: f64,
    /// Pitch γ_p, degrees, [−50, +15], negative looks down (Eq. 2 uses −γ_p).
    pub pitch_deg: f64,
    /// Pan rate, degrees per second.
    pub pan_rate_dps: f64,
    /// Pitch rate, degrees per second.
    pub pitch_rate_dps: f64,
    /// [`turntable_flags`].
    pub flags: u32,
    /// [`turntable_faults`]; 0 when healthy.
    pub fault_bits: u32,
}

const _: () = assert!(core::mem::size_of::<TurntableState>() == 56);
const _: () = assert!(core::mem::align_of::<TurntableState>() == 8);

/// Bits of [`PoseStamped::flags`].
/// Wraps an angle in degrees to (−180°, 180°]: the convention of every
/// heading on the wire (`PoseStamped::heading_deg`,
/// `GridTile::robot_heading_cdeg`) and of the angle differences computed
/// from them.
#[inline]
pub fn wrap_deg(a: f64) -> f64 {
    // For |a| < 360 the remainder a % 360 is a itself (fmod is exact), so
    // `rem_euclid` reduces to the branch below; this skips the libm fmod
    // (twice per beam in the pose interpolation) with the identical result.
    // (`rem_euclid` is std's, this crate is no_std: the same two steps.)
    let r = if a.abs() < 360.0 {
        if a < 0.0 { a + 360.0 } else { a }
    } else {
        let q = a % 360.0;
        if q < 0.0 { q + 360.0 } else { q }
    };
    if r > 180.0 { r - 360.0 } else { r }
}

pub mod pose_flags {
    /// Odometry is being received; clear when the base device is silent.
    pub const VALID: u32 = 1 << 0;
    /// The robot is standing still (|v| and |ω| below noise).
    pub const STATIONARY: u32 = 1 << 1;
}

/// The robot's dead-reckoned pose (docs/system.md §4, Eq. 6–7), ≥ 100 Hz.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
#[type_name("tilt3d.PoseStamped.v2")]
pub struct PoseStamped {
    pub seq: u64,
    /// The instant the pose holds (CLOCK_MONOTONIC).
    pub stamp_ns: u64,
    /// World position of the robot frame origin O_r, metres.
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
    /// Heading θ (gyro), degrees, counter-clockwise from world x.
    pub heading_deg: f64,
    /// Pitch α (tilt sensor), degrees, positive = nose up (Eq. 6 uses −α).
    pub pitch_deg: f64,
    /// Roll φ against the horizontal plane (tilt sensor), degrees; Eq. 7
    /// turns it into φ′ about the pitched x axis.
    pub roll_deg: f64,
    /// Forward speed, m/s.
    pub linear_velocity_mps: f64,
    /// Yaw rate, degrees per second.
    pub angular_velocity_dps: f64,
    /// 1-σ position uncertainty grown by dead reckoning, metres.
    pub position_sigma_m: f64,
    /// 1-σ heading uncertainty, degrees.
    pub heading_sigma_deg: f64,
    /// [`pose_flags`].
    pub flags: u32,
    pub _reserved: u32,
}

const _: () = assert!(core::mem::size_of::<PoseStamped>() == 104);
const _: () = assert!(core::mem::align_of::<PoseStamped>() == 8);

/// Side of a [`GridTile`] in cells: the 100 × 100 local map of docs/system.md §9.
pub const TILE_CELLS: usize = 100;

/// Elevation code of a cell that was never observed (distinct from height 0).
pub const ELEVATION_UNKNOWN: i16 = i16::MIN;
/// Obstacle-memory code of an unobserved cell (Eq. 14).
pub const OBSTACLE_UNKNOWN: i8 = -1;
/// Highest obstacle-memory value (Eq. 14 cap).
pub const OBSTACLE_MAX: i8 = 9;

/// The 100 × 100-cell local map around the robot (docs/system.md §9), one sample.
///
/// Cell `(a, b)` (row `a` along x, column `b` along y) is grid cell
/// `m = origin_m + a`, `n = origin_n + b` (Eq. 8: m = ⌊x/3 cm⌋, n = ⌊y/3 cm⌋),
/// stored at index `a * TILE_CELLS + b`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Pod, Zeroable, ZeroCopySend)]
#[type_name("tilt3d.GridTile.v2")]
pub struct GridTile {
    pub seq: u64,
    /// When the mapper published this tile.
    pub stamp_ns: u64,
    /// Sequence number of the scan whose processing completed this tile.
    pub scan_seq: u64,
    /// `host_receive_stamp_ns` of that scan: publish − receive is the
    /// pipeline's added latency (plus the deliberate one-scan DAF delay).
    pub scan_receive_stamp_ns: u64,
    /// Grid index of row 0 / column 0.
    pub origin_m: i32,
    pub origin_n: i32,
    /// Robot position when the tile was cut, millimetres (world frame).
    pub robot_x_mm: i32,
    pub robot_y_mm: i32,
    /// Robot heading, 1/100 degree.
    pub robot_heading_cdeg: i32,
    pub _reserved: u32,
    /// Smoothed elevation in 2 cm steps (Eq. 8, 12); [`ELEVATION_UNKNOWN`] = unknown.
    pub elevation_steps: [i16; TILE_CELLS * TILE_CELLS],
    /// Obstacle memory −1 (unknown), 0 (free), 1..9 (obstacle) (Eq. 14).
    pub obstacle: [i8; TILE_CELLS * TILE_CELLS],
}

const _: () = assert!(core::mem::size_of::<GridTile>() == 56 + 3 * TILE_CELLS * TILE_CELLS);
const _: () = assert!(core::mem::align_of::<GridTile>() == 8);

/// What navigation reads: the 100 × 10-cell strip in front of the robot.
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StripState {
    Free = 0,
    Obstacle = 1,
    Unknown = 2,
}

impl StripState {
    pub fn from_u8(v: u8) -> Option<Self> {
        match v {
            0 => Some(Self::Free),
            1 => Some(Self::Obstacle),
            2 => Some(Self::Unknown),
            _ => None,
        }
    }
}

/// The flatness verdict of the front strip (docs/system.md §9), once per cycle.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
#[type_name("tilt3d.FlatnessVerdict.v2")]
pub struct FlatnessVerdict {
    pub seq: u64,
    pub stamp_ns: u64,
    pub scan_seq: u64,
    pub scan_receive_stamp_ns: u64,
    /// Largest height difference to a neighbour inside the strip, cm (Eq. 13).
    pub worst_gradient_cm: f32,
    /// Cells of the strip with obstacle memory ≥ 1 / unknown / known.
    pub obstacle_cells: u16,
    pub unknown_cells: u16,
    pub known_cells: u16,
    /// [`StripState`] as u8.
    pub state: u8,
    /// 1 when this cycle overran and far-cell smoothing was skipped.
    pub degraded: u8,
    pub _reserved: [u8; 4],
}

const _: () = assert!(core::mem::size_of::<FlatnessVerdict>() == 48);
const _: () = assert!(core::mem::align_of::<FlatnessVerdict>() == 8);

/// Number of named counters in a [`Heartbeat`].
pub const HEARTBEAT_COUNTERS: usize = 24;
/// Bytes of a counter or role name (ASCII, NUL-padded).
pub const NAME_BYTES: usize = 24;

/// One named health counter.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Pod, Zeroable, ZeroCopySend)]
#[type_name("tilt3d.Counter.v2")]
pub struct Counter {
    pub name: [u8; NAME_BYTES],
    pub value: u64,
}

/// A process's periodic health report with its counters, self-describing so
/// that `tilt3d-status` needs no per-process knowledge.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Pod, Zeroable, ZeroCopySend)]
#[type_name("tilt3d.Heartbeat.v2")]
pub struct Heartbeat {
    pub seq: u64,
    pub stamp_ns: u64,
    /// When the process started (CLOCK_MONOTONIC).
    pub start_stamp_ns: u64,
    pub pid: u32,
    pub wire_version: u32,
    /// Role, e.g. `scanner` (ASCII, NUL-padded).
    pub role: [u8; NAME_BYTES],
    pub counter_count: u32,
    pub _reserved: u32,
    pub counters: [Counter; HEARTBEAT_COUNTERS],
}

const _: () = assert!(core::mem::size_of::<Heartbeat>() == 64 + HEARTBEAT_COUNTERS * 32);
const _: () = assert!(core::mem::align_of::<Heartbeat>() == 8);

/// Copies `s` into a NUL-padded fixed name, truncating at [`NAME_BYTES`].
pub fn fixed_name(s: &str) -> [u8; NAME_BYTES] {
    let mut out = [0u8; NAME_BYTES];
    let n = s.len().min(NAME_BYTES);
    out[..n].copy_from_slice(&s.as_bytes()[..n]);
    out
}

/// The text of a NUL-padded fixed name (lossy on non-UTF-8 bytes: empty).
pub fn name_str(name: &[u8; NAME_BYTES]) -> &str {
    let end = name.iter().position(|&b| b == 0).unwrap_or(NAME_BYTES);
    core::str::from_utf8(&name[..end]).unwrap_or("")
}

impl Heartbeat {
    /// The counters in use, as (name, value).
    pub fn counters(&self) -> impl Iterator<Item = (&str, u64)> {
        let n = (self.counter_count as usize).min(HEARTBEAT_COUNTERS);
        self.counters[..n].iter().map(|c| (name_str(&c.name), c.value))
    }

    /// The counter called `name`, if present.
    pub fn counter(&self, name: &str) -> Option<u64> {
        self.counters().find(|(n, _)| *n == name).map(|(_, v)| v)
    }
}

/// Request to the turntable controller (iceoryx2 request-response).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
#[type_name("tilt3d.TurntableCommand.v2")]
pub struct TurntableCommand {
    /// [`TurntableCommandKind`] as u32.
    pub kind: u32,
    pub _reserved: u32,
    /// Target angles for `MoveTo`, degrees.
    pub pan_deg: f64,
    pub pitch_deg: f64,
    /// Speeds for `MoveTo`, degrees per second (0 = the hardware maximum).
    pub pan_speed_dps: f64,
    pub pitch_speed_dps: f64,
}

const _: () = assert!(core::mem::size_of::<TurntableCommand>() == 40);

/// What a [`TurntableCommand`] asks for.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TurntableCommandKind {
    /// Stop the program and move to (pan, pitch) at the given speeds.
    MoveTo = 1,
    /// Stop where the table is.
    Stop = 2,
    /// Restart the configured program from its first segment.
    RunProgram = 3,
}

impl TurntableCommandKind {
    pub fn from_u32(v: u32) -> Option<Self> {
        match v {
            1 => Some(Self::MoveTo),
            2 => Some(Self::Stop),
            3 => Some(Self::RunProgram),
            _ => None,
        }
    }
}

/// Bytes of the human-readable reason in a [`TurntableReply`].
pub const REASON_BYTES: usize = 120;

/// The turntable controller's answer to a [`TurntableCommand`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable, ZeroCopySend)]
#[type_name("tilt3d.TurntableReply.v2")]
pub struct TurntableReply {
    /// 1 = accepted, 0 = refused (see `reason`).
    pub accepted: u32,
    pub _reserved: u32,
    /// Why a command was refused, ASCII, NUL-padded.
    pub reason: [u8; REASON_BYTES],
}

const _: () = assert!(core::mem::size_of::<TurntableReply>() == 128);

impl TurntableReply {
    pub fn accepted() -> Self {
        Self { accepted: 1, _reserved: 0, reason: [0; REASON_BYTES] }
    }

    pub fn refused(reason: &str) -> Self {
        let mut r = [0u8; REASON_BYTES];
        let n = reason.len().min(REASON_BYTES);
        r[..n].copy_from_slice(&reason.as_bytes()[..n]);
        Self { accepted: 0, _reserved: 0, reason: r }
    }

    pub fn reason(&self) -> &str {
        let end = self.reason.iter().position(|&b| b == 0).unwrap_or(REASON_BYTES);
        core::str::from_utf8(&self.reason[..end]).unwrap_or("")
    }
}

#[cfg(test)]
mod tests {
    extern crate std;
    use super::*;
    use core::mem::{offset_of, size_of};
    use std::vec;

    /// Pins the byte layout: any reordering or resizing fails here first,
    /// and must come with a WIRE_VERSION bump.
    #[test]
    fn scan_packet_layout() {
        assert_eq!(size_of::<ScanPacket>(), 864);
        assert_eq!(offset_of!(ScanPacket, seq), 0);
        assert_eq!(offset_of!(ScanPacket, first_beam_stamp_ns), 8);
        assert_eq!(offset_of!(ScanPacket, last_beam_stamp_ns), 16);
        assert_eq!(offset_of!(ScanPacket, host_receive_stamp_ns), 24);
        assert_eq!(offset_of!(ScanPacket, publish_stamp_ns), 32);
        assert_eq!(offset_of!(ScanPacket, start_angle_cdeg), 40);
        assert_eq!(offset_of!(ScanPacket, resolution_cdeg), 42);
        assert_eq!(offset_of!(ScanPacket, field_of_view_deg), 44);
        assert_eq!(offset_of!(ScanPacket, value_count), 46);
        assert_eq!(offset_of!(ScanPacket, interlace), 48);
        assert_eq!(offset_of!(ScanPacket, unit), 49);
        assert_eq!(offset_of!(ScanPacket, telegram_status), 50);
        assert_eq!(offset_of!(ScanPacket, flagged_beams), 52);
        assert_eq!(offset_of!(ScanPacket, reply_wait_us), 56);
        assert_eq!(offset_of!(ScanPacket, ranges), 60);
    }

    #[test]
    fn state_layouts() {
        assert_eq!(offset_of!(TurntableState, stamp_ns), 8);
        assert_eq!(offset_of!(TurntableState, pan_deg), 16);
        assert_eq!(offset_of!(TurntableState, pitch_deg), 24);
        assert_eq!(offset_of!(TurntableState, flags), 48);
        assert_eq!(offset_of!(PoseStamped, x_m), 16);
        assert_eq!(offset_of!(PoseStamped, heading_deg), 40);
        assert_eq!(offset_of!(PoseStamped, roll_deg), 56);
        assert_eq!(offset_of!(PoseStamped, flags), 96);
        assert_eq!(offset_of!(GridTile, origin_m), 32);
        assert_eq!(offset_of!(GridTile, elevation_steps), 56);
        assert_eq!(offset_of!(GridTile, obstacle), 56 + 2 * TILE_CELLS * TILE_CELLS);
        assert_eq!(offset_of!(FlatnessVerdict, worst_gradient_cm), 32);
        assert_eq!(offset_of!(FlatnessVerdict, state), 42);
        assert_eq!(offset_of!(Heartbeat, role), 32);
        assert_eq!(offset_of!(Heartbeat, counters), 64);
    }

    /// Every type name carries the current wire version, so a version bump
    /// cannot forget one of them.
    #[test]
    fn type_names_carry_the_wire_version() {
        // SAFETY: type_name() returns the derive's literal.
        let names = unsafe {
            [
                ScanPacket::type_name(),
                TurntableState::type_name(),
                PoseStamped::type_name(),
                GridTile::type_name(),
                FlatnessVerdict::type_name(),
                Counter::type_name(),
                Heartbeat::type_name(),
                TurntableCommand::type_name(),
                TurntableReply::type_name(),
            ]
        };
        let mut suffix = [0u8; 8];
        let v = WIRE_VERSION;
        // ".v<N>" without alloc (no_std)
        let digits = if v < 10 {
            1
        } else if v < 100 {
            2
        } else {
            3
        };
        suffix[0] = b'.';
        suffix[1] = b'v';
        let mut x = v;
        for i in (0..digits).rev() {
            suffix[2 + i] = b'0' + (x % 10) as u8;
            x /= 10;
        }
        let suffix = core::str::from_utf8(&suffix[..2 + digits]).unwrap();
        for n in names {
            assert!(n.starts_with("tilt3d."), "{n}");
            assert!(n.ends_with(suffix), "{n} does not end in {suffix}");
        }
    }

    #[test]
    fn pod_round_trip_through_bytes() {
        let mut p = ScanPacket::zeroed();
        p.seq = 0x0102_0304_0506_0708;
        p.value_count = 361;
        p.ranges[360] = 4321;
        let bytes = bytemuck::bytes_of(&p);
        assert_eq!(&bytes[0..8], &0x0102_0304_0506_0708u64.to_le_bytes());
        let back: ScanPacket = *bytemuck::from_bytes(bytes);
        assert_eq!(back, p);
    }

    fn packet_361() -> ScanPacket {
        let mut p = ScanPacket::zeroed();
        p.value_count = 361;
        p.interlace = 2;
        p.field_of_view_deg = 180;
        p.resolution_cdeg = 50;
        p.start_angle_cdeg = -9000;
        p.first_beam_stamp_ns = 1_000_000_000;
        // last beam = j = 359 (revolution 2, 179.5°): phase 1 + 0.5·(179/180)
        p.last_beam_stamp_ns = 1_000_000_000 + 19_962_963;
        p
    }

    #[test]
    fn beam_angles_follow_eq1() {
        let p = packet_361();
        assert_eq!(p.beam_angle_deg(0), -90.0);
        assert_eq!(p.beam_angle_deg(180), 0.0);
        assert_eq!(p.beam_angle_deg(360), 90.0);
    }

    #[test]
    fn interlaced_beam_times() {
        let p = packet_361();
        // Beam 0 opens revolution 1, beam 1 opens revolution 2 one turn later.
        assert_eq!(p.beam_stamp_ns(0), p.first_beam_stamp_ns);
        let t1 = p.beam_stamp_ns(1) - p.first_beam_stamp_ns;
        assert!((t1 as i64 - LMS_REVOLUTION_NS as i64).abs() < 2_000, "{t1}");
        // Beam 360 (180°) ends revolution 1: half a turn after beam 0.
        let t360 = p.beam_stamp_ns(360) - p.first_beam_stamp_ns;
        assert!((t360 as i64 - (LMS_REVOLUTION_NS / 2) as i64).abs() < 2_000, "{t360}");
        // The last measured beam is 359, not 360.
        assert_eq!(p.beam_stamp_ns(359), p.last_beam_stamp_ns);
        // Times within one revolution increase with the beam angle.
        assert!(p.beam_stamp_ns(2) > p.beam_stamp_ns(0));
        assert!(p.beam_stamp_ns(3) > p.beam_stamp_ns(1));
    }

    #[test]
    fn phase_table_times_equal_beam_stamp_ns() {
        let mut phases = [0.0f64; MAX_BEAMS];
        for (count, interlace, fov) in [(361u16, 2u8, 180u16), (181, 1, 180), (401, 4, 100), (201, 2, 100), (1, 1, 180)]
        {
            let mut p = packet_361();
            p.value_count = count;
            p.interlace = interlace;
            p.field_of_view_deg = fov;
            p.last_beam_stamp_ns = p.first_beam_stamp_ns + 26_654_321;
            let last = p.beam_phase_table(&mut phases);
            assert_eq!(last.to_bits(), p.last_beam_phase().to_bits());
            for (j, &phase) in phases[..usize::from(count)].iter().enumerate() {
                assert_eq!(p.stamp_at_phase_ns(phase, last), p.beam_stamp_ns(j), "{count}/{interlace}: beam {j}");
            }
        }
    }

    #[test]
    fn single_revolution_scan_is_linear() {
        let mut p = ScanPacket::zeroed();
        p.value_count = 181;
        p.interlace = 1;
        p.field_of_view_deg = 180;
        p.first_beam_stamp_ns = 0;
        p.last_beam_stamp_ns = 6_666_667;
        assert_eq!(p.beam_stamp_ns(180), 6_666_667);
        assert!((p.beam_stamp_ns(90) as i64 - 3_333_333).abs() <= 1);
    }

    #[test]
    fn fast_wrap_equals_rem_euclid() {
        let reference = |a: f64| {
            let r = a.rem_euclid(360.0);
            if r > 180.0 { r - 360.0 } else { r }
        };
        let mut vals = vec![0.0, -0.0, 180.0, -180.0, 359.999, -359.999, 360.0, -360.0, 540.0, -1e-10, 1e-300];
        vals.extend([f64::NAN, f64::INFINITY, f64::MIN_POSITIVE, -f64::MIN_POSITIVE, 179.999_999_999_999_97]);
        let mut s = 0x1234_5678u64;
        for _ in 0..100_000 {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let u = (s >> 11) as f64 / (1u64 << 53) as f64;
            vals.push((u - 0.5) * 1500.0);
            vals.push((u - 0.5) * 1e-6);
        }
        for a in vals {
            assert_eq!(wrap_deg(a).to_bits(), reference(a).to_bits(), "{a:e}");
        }
    }

    #[test]
    fn names_are_nul_padded_and_read_back() {
        let n = fixed_name("scanner");
        assert_eq!(name_str(&n), "scanner");
        let long = fixed_name("a_name_that_is_much_longer_than_24_bytes");
        assert_eq!(name_str(&long).len(), NAME_BYTES);
        let r = TurntableReply::refused("pitch -60 deg is below the limit -50 deg");
        assert_eq!(r.accepted, 0);
        assert_eq!(r.reason(), "pitch -60 deg is below the limit -50 deg");
    }

    #[test]
    fn no_echo_codes_are_all_at_or_above_the_threshold() {
        for c in [
            NO_ECHO_OUT_OF_RANGE,
            NO_ECHO_CHANNEL_ERROR,
            NO_ECHO_LOW_SNR,
            NO_ECHO_OVERFLOW,
            NO_ECHO_DAZZLE,
            NO_ECHO_INVALID,
        ] {
            assert!(c >= NO_ECHO_MIN);
        }
        // 80 m in cm (the largest real range in 13-bit cm mode) stays below.
        const { assert!(8182 < NO_ECHO_MIN) };
    }
}
