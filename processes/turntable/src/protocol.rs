//! Serial protocol of the turntable's pulse-output motion controller (the
//! stand-in for the PCL-839 card and its stepper drivers, docs/system.md §2).
//!
//! Framing is [`crate::serial_line`]: `$<body>*<CRC-16 hex>\n`, printable
//! ASCII, resynchronising at every `$`. Default link: 230 400 baud, 8N1 (an
//! acknowledgement is ≤ 70 bytes; 200 of them a second need 14 kB/s).
//!
//! The host is the master; every command gets exactly one acknowledgement.
//!
//! # Host → controller
//!
//! | body | meaning |
//! |------|---------|
//! | `T,<seq>,<pan_pulses>,<pitch_pulses>,<duration_us>` | emit these signed pulse counts, spread evenly over `duration_us`, after the pulses already queued |
//! | `S,<seq>` | stop: discard every queued pulse (emergency stop; motion ends within one pulse) |
//! | `C,<seq>` | clear the latched fault bits |
//!
//! `seq` is a `u32` chosen by the host (it wraps). A tick with zero pulses is
//! a dwell: it occupies its duration in the queue like any other, so the sum
//! of the durations the host sent is the controller's motion clock. One pulse moves an axis 0.001° (1.8°/step, 10×
//! microstepping, gear 180). The controller queues at most
//! [`QUEUE_MAX_US`] of motion; a tick that would overfill it is dropped and
//! answered with [`ack_status::QUEUE_FULL`].
//!
//! # Controller → host
//!
//! `A,<seq>,<status_hex>,<device_time_us>,<pan_count>,<pitch_count>,<pan_target>,<pitch_target>,<queued_us>`
//!
//! - `seq`: the command's; 0 when the command could not be parsed.
//! - `device_time_us`: the controller's own clock when it handled the
//!   command (µs since its power-up), the instant `*_count` hold at.
//! - `pan_count`, `pitch_count`: cumulative pulses actually emitted up to that
//!   instant (signed; 0 at power-up, which is the homed position 0°, 0°).
//! - `pan_target`, `pitch_target`: the counts once every queued pulse
//!   (including this command's accepted ones) is out. The host compares them
//!   to what it sent: a difference means pulses were refused or a command was
//!   lost, and the host adopts the controller's numbers.
//! - `queued_us`: motion time still queued before this command's pulses.
//! - `status_hex`: [`ack_status`] bits.
//!
//! # Refusals
//!
//! Limit switches: pulses that would carry an axis past its switch are not
//! emitted (the tick is truncated at the switch) and [`ack_status::PAN_LIMIT`] /
//! [`ack_status::PITCH_LIMIT`] latch until `C`. A tick whose pulse rate
//! exceeds the drivers' maximum is refused whole ([`ack_status::OVER_RATE`]).

use core::fmt;

use crate::serial_line::{FieldError, Fields, FrameBuf, FrameError};

/// Most motion time the controller queues, µs.
pub const QUEUE_MAX_US: u32 = 50_000;
/// Longest single tick the controller accepts, µs.
pub const TICK_MAX_US: u32 = 50_000;
/// Default baud rate of the controller link.
pub const DEFAULT_BAUD: u32 = 230_400;

/// Bits of [`Ack::status`].
pub mod ack_status {
    /// The pan axis stopped at a limit switch (latched until `C`).
    pub const PAN_LIMIT: u32 = 1 << 0;
    /// The pitch axis stopped at a limit switch (latched until `C`).
    pub const PITCH_LIMIT: u32 = 1 << 1;
    /// This tick's pulse rate exceeded the drivers' maximum: refused whole.
    pub const OVER_RATE: u32 = 1 << 2;
    /// The queue was full: this tick was dropped.
    pub const QUEUE_FULL: u32 = 1 << 3;
    /// A corrupt frame arrived since the previous acknowledgement.
    pub const RX_ERROR: u32 = 1 << 4;
    /// The command could not be parsed (the ack's seq is 0).
    pub const BAD_COMMAND: u32 = 1 << 5;
    /// Some of this tick's pulses were cut at a limit switch.
    pub const TRUNCATED: u32 = 1 << 6;
}

/// A host → controller command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HostCommand {
    Tick { seq: u32, pan_pulses: i32, pitch_pulses: i32, duration_us: u32 },
    Stop { seq: u32 },
    ClearFaults { seq: u32 },
}

/// The controller's acknowledgement of one command (see module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Ack {
    pub seq: u32,
    pub status: u32,
    pub device_time_us: u64,
    pub pan_count: i64,
    pub pitch_count: i64,
    pub pan_target: i64,
    pub pitch_target: i64,
    pub queued_us: u32,
}

/// A frame whose body is not a valid message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MessageError {
    #[error(transparent)]
    Field(#[from] FieldError),
    #[error(transparent)]
    Frame(#[from] FrameError),
    #[error("tick duration {0} µs is outside 1..={TICK_MAX_US}")]
    BadDuration(u32),
}

impl HostCommand {
    pub fn seq(&self) -> u32 {
        match *self {
            Self::Tick { seq, .. } | Self::Stop { seq } | Self::ClearFaults { seq } => seq,
        }
    }

    /// The command as a frame.
    pub fn encode(&self) -> FrameBuf {
        let r = match *self {
            Self::Tick { seq, pan_pulses, pitch_pulses, duration_us } => {
                FrameBuf::from_body(format_args!("T,{seq},{pan_pulses},{pitch_pulses},{duration_us}"))
            }
            Self::Stop { seq } => FrameBuf::from_body(format_args!("S,{seq}")),
            Self::ClearFaults { seq } => FrameBuf::from_body(format_args!("C,{seq}")),
        };
        // Every field is a bounded integer: the longest body is 45 bytes.
        r.expect("command bodies fit a frame")
    }

    /// Parses a frame body (as handed out by the decoder).
    pub fn parse(body: &[u8]) -> Result<Self, MessageError> {
        let (tag, mut f) = Fields::new(body);
        let cmd = match tag {
            "T" => {
                let seq = f.int("seq")?;
                let pan_pulses = f.int("pan_pulses")?;
                let pitch_pulses = f.int("pitch_pulses")?;
                let duration_us: u32 = f.int("duration_us")?;
                if duration_us == 0 || duration_us > TICK_MAX_US {
                    return Err(MessageError::BadDuration(duration_us));
                }
                Self::Tick { seq, pan_pulses, pitch_pulses, duration_us }
            }
            "S" => Self::Stop { seq: f.int("seq")? },
            "C" => Self::ClearFaults { seq: f.int("seq")? },
            other => return Err(FieldError::UnknownTag(other.to_string()).into()),
        };
        f.end()?;
        Ok(cmd)
    }
}

impl Ack {
    pub fn encode(&self) -> FrameBuf {
        let a = self;
        FrameBuf::from_body(format_args!(
            "A,{},{:X},{},{},{},{},{},{}",
            a.seq, a.status, a.device_time_us, a.pan_count, a.pitch_count, a.pan_target, a.pitch_target, a.queued_us
        ))
        // Longest body: 1+10+8+20+4·20+10 plus 8 commas = 137 > MAX_BODY only
        // for counts no table reaches (beyond ±10^14 pulses); real ones are ≤ 7 digits.
        .unwrap_or_else(|_| {
            FrameBuf::from_body(format_args!("A,{},{:X},0,0,0,0,0,0", a.seq, a.status | ack_status::BAD_COMMAND))
                .expect("short ack fits")
        })
    }

    pub fn parse(body: &[u8]) -> Result<Self, MessageError> {
        let (tag, mut f) = Fields::new(body);
        if tag != "A" {
            return Err(FieldError::UnknownTag(tag.to_string()).into());
        }
        let ack = Self {
            seq: f.int("seq")?,
            status: f.hex("status")?,
            device_time_us: f.int("device_time_us")?,
            pan_count: f.int("pan_count")?,
            pitch_count: f.int("pitch_count")?,
            pan_target: f.int("pan_target")?,
            pitch_target: f.int("pitch_target")?,
            queued_us: f.int("queued_us")?,
        };
        f.end()?;
        Ok(ack)
    }
}

impl fmt::Display for HostCommand {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::Tick { seq, pan_pulses, pitch_pulses, duration_us } => {
                write!(f, "tick #{seq}: pan {pan_pulses} pitch {pitch_pulses} pulses over {duration_us} µs")
            }
            Self::Stop { seq } => write!(f, "stop #{seq}"),
            Self::ClearFaults { seq } => write!(f, "clear faults #{seq}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::serial_line::{Decoded, LineDecoder};
    use proptest::prelude::*;

    fn decode_one(bytes: &[u8]) -> Vec<Vec<u8>> {
        let mut d = LineDecoder::new();
        let mut v = Vec::new();
        for &b in bytes {
            if let Some(Decoded::Frame(body)) = d.push(b) {
                v.push(body.to_vec());
            }
        }
        v
    }

    fn any_command() -> impl Strategy<Value = HostCommand> {
        prop_oneof![
            (any::<u32>(), any::<i32>(), any::<i32>(), 1..=TICK_MAX_US).prop_map(|(seq, a, b, d)| HostCommand::Tick {
                seq,
                pan_pulses: a,
                pitch_pulses: b,
                duration_us: d
            }),
            any::<u32>().prop_map(|seq| HostCommand::Stop { seq }),
            any::<u32>().prop_map(|seq| HostCommand::ClearFaults { seq }),
        ]
    }

    fn any_ack() -> impl Strategy<Value = Ack> {
        let count = -400_000_000i64..400_000_000;
        (any::<u32>(), any::<u32>(), any::<u64>(), count.clone(), count.clone(), count.clone(), count, any::<u32>())
            .prop_map(|(seq, status, t, a, b, c, d, q)| Ack {
                seq,
                status,
                device_time_us: t,
                pan_count: a,
                pitch_count: b,
                pan_target: c,
                pitch_target: d,
                queued_us: q,
            })
    }

    #[test]
    fn tick_wire_text() {
        let c = HostCommand::Tick { seq: 7, pan_pulses: -80, pitch_pulses: 40, duration_us: 5000 };
        let bytes = c.encode();
        assert!(bytes.as_bytes().starts_with(b"$T,7,-80,40,5000*"), "{bytes:?}");
    }

    #[test]
    fn zero_and_overlong_durations_are_refused() {
        assert_eq!(HostCommand::parse(b"T,1,0,0,0"), Err(MessageError::BadDuration(0)));
        assert_eq!(HostCommand::parse(b"T,1,0,0,50001"), Err(MessageError::BadDuration(50_001)));
    }

    #[test]
    fn unknown_tag_and_extra_fields_are_named() {
        assert!(matches!(HostCommand::parse(b"X,1"), Err(MessageError::Field(FieldError::UnknownTag(t))) if t == "X"));
        assert_eq!(HostCommand::parse(b"S,1,2"), Err(MessageError::Field(FieldError::Extra(1))));
        assert!(matches!(
            Ack::parse(b"A,1,0,5,1,2,3"),
            Err(MessageError::Field(FieldError::Missing { name: "pitch_target", .. }))
        ));
    }

    proptest! {
        #[test]
        fn commands_round_trip(c in any_command()) {
            let frames = decode_one(c.encode().as_bytes());
            prop_assert_eq!(frames.len(), 1);
            prop_assert_eq!(HostCommand::parse(&frames[0]).unwrap(), c);
        }

        #[test]
        fn acks_round_trip_through_garbage(
            acks in proptest::collection::vec(any_ack(), 1..6),
            junk in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..40), 6),
        ) {
            let mut stream = Vec::new();
            for (a, j) in acks.iter().zip(&junk) {
                stream.extend_from_slice(j);
                stream.extend_from_slice(a.encode().as_bytes());
            }
            let got: Vec<Ack> = decode_one(&stream).iter().filter_map(|b| Ack::parse(b).ok()).collect();
            prop_assert_eq!(got, acks);
        }
    }
}
