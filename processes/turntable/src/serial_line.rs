//! Line framing, CRC and device-clock mapping ([`DeviceClock`] for streams,
//! [`RoundTripClock`] for request-response) shared by the two serial
//! protocols of the robot: the turntable's motion controller
//! ([`crate::protocol`]) and the robot base (`tilt3d_pose::protocol`).
//!
//! # Frame
//!
//! ```text
//! '$' <body> '*' <CRC as 4 uppercase hex digits> '\n'
//! ```
//!
//! - `body` is printable ASCII (0x20..=0x7E) without `$` and `*`, at most
//!   [`MAX_BODY`] bytes; its fields are separated by `,`, the first field is
//!   the message tag.
//! - CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final
//!   xor) over the body bytes only. A one-byte XOR (NMEA) misses every
//!   two-bit error in the same bit column; a CRC-16 catches all 1–3-bit
//!   errors in frames of this length.
//! - `\r` before `\n` is tolerated.
//!
//! # Resynchronisation
//!
//! The decoder needs no state beyond the current line: bytes outside a frame
//! are skipped and counted; a `$` anywhere starts a new frame (so a frame cut
//! short by garbage is abandoned at the next `$`); a body longer than
//! [`MAX_BODY`], a non-printable byte inside a frame, a missing `*`, bad hex
//! or a CRC mismatch drop the line and are counted. No valid frame is ever
//! lost to a preceding corrupt one, because corruption can only consume bytes
//! up to the next `$`.

use core::fmt;

/// Longest body a frame may carry, bytes.
pub const MAX_BODY: usize = 120;
/// Longest whole frame: `$` + body + `*` + 4 hex + `\r\n`.
pub const MAX_FRAME: usize = MAX_BODY + 8;

/// CRC-16/CCITT-FALSE (check value of "123456789" is 0x29B1).
pub fn crc16_ccitt(data: &[u8]) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for &b in data {
        crc ^= u16::from(b) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 { (crc << 1) ^ 0x1021 } else { crc << 1 };
        }
    }
    crc
}

/// A frame being written into a fixed buffer (no allocation: encoders run at
/// 200 Hz in the controller's loop).
#[derive(Clone)]
pub struct FrameBuf {
    buf: [u8; MAX_FRAME],
    len: usize,
    overflow: bool,
}

impl fmt::Debug for FrameBuf {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "FrameBuf({:?})", String::from_utf8_lossy(self.as_bytes()))
    }
}

impl FrameBuf {
    /// Formats `body` into a complete frame. Fails when the body exceeds
    /// [`MAX_BODY`] or contains a byte a body may not carry.
    pub fn from_body(body: fmt::Arguments<'_>) -> Result<Self, FrameError> {
        let mut f = Self { buf: [0; MAX_FRAME], len: 1, overflow: false };
        f.buf[0] = b'$';
        // The writer only fails on overflow, which is tracked separately.
        let _ = fmt::write(&mut f, body);
        if f.overflow || f.len - 1 > MAX_BODY {
            return Err(FrameError::Overlong);
        }
        let body = &f.buf[1..f.len];
        if !body.iter().all(|&b| is_body_byte(b)) {
            return Err(FrameError::BadByte);
        }
        let crc = crc16_ccitt(body);
        let tail = [b'*', hex_digit(crc >> 12), hex_digit(crc >> 8), hex_digit(crc >> 4), hex_digit(crc), b'\n'];
        f.buf[f.len..f.len + tail.len()].copy_from_slice(&tail);
        f.len += tail.len();
        Ok(f)
    }

    /// The encoded frame, ready to write to the port.
    pub fn as_bytes(&self) -> &[u8] {
        &self.buf[..self.len]
    }
}

impl fmt::Write for FrameBuf {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        let b = s.as_bytes();
        // Leave room for the 6-byte tail.
        if self.len + b.len() > 1 + MAX_BODY {
            self.overflow = true;
            return Err(fmt::Error);
        }
        self.buf[self.len..self.len + b.len()].copy_from_slice(b);
        self.len += b.len();
        Ok(())
    }
}

fn hex_digit(v: u16) -> u8 {
    b"0123456789ABCDEF"[usize::from(v & 0xF)]
}

fn hex_value(b: u8) -> Option<u16> {
    match b {
        b'0'..=b'9' => Some(u16::from(b - b'0')),
        b'A'..=b'F' => Some(u16::from(b - b'A' + 10)),
        b'a'..=b'f' => Some(u16::from(b - b'a' + 10)),
        _ => None,
    }
}

fn is_body_byte(b: u8) -> bool {
    (0x20..=0x7E).contains(&b) && b != b'$' && b != b'*'
}

/// Why a line was dropped (each is counted in [`DecodeStats`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("frame body longer than {MAX_BODY} bytes")]
    Overlong,
    #[error("non-printable byte inside a frame")]
    BadByte,
    #[error("frame without a well-formed '*HHHH' checksum")]
    Malformed,
    #[error("frame checksum mismatch")]
    BadCrc,
}

/// What the decoder has seen, for heartbeat counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeStats {
    /// Frames with a valid CRC handed to the caller.
    pub frames: u64,
    /// Bytes skipped outside any frame.
    pub garbage_bytes: u64,
    /// Frames dropped for a CRC mismatch.
    pub bad_crc: u64,
    /// Frames dropped as overlong, with a bad byte, or without a checksum.
    pub malformed: u64,
    /// Frames abandoned because a new `$` started before their end.
    pub truncated: u64,
}

impl DecodeStats {
    /// Every dropped frame, whatever the reason.
    pub fn dropped(&self) -> u64 {
        self.bad_crc + self.malformed + self.truncated
    }
}

/// Byte-at-a-time frame decoder with resynchronisation (see module docs).
#[derive(Clone)]
pub struct LineDecoder {
    buf: [u8; MAX_BODY + 5],
    len: usize,
    in_frame: bool,
    /// The current frame already failed (overlong or bad byte); skip to its end.
    poisoned: Option<FrameError>,
    stats: DecodeStats,
}

impl Default for LineDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl fmt::Debug for LineDecoder {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("LineDecoder").field("in_frame", &self.in_frame).field("stats", &self.stats).finish()
    }
}

/// One step of the decoder.
#[derive(Debug, PartialEq, Eq)]
pub enum Decoded<'a> {
    /// A frame with a valid CRC: its body (without `$`, `*HHHH`, line end).
    Frame(&'a [u8]),
    /// A frame was dropped for this reason.
    Dropped(FrameError),
}

impl LineDecoder {
    pub fn new() -> Self {
        Self { buf: [0; MAX_BODY + 5], len: 0, in_frame: false, poisoned: None, stats: DecodeStats::default() }
    }

    pub fn stats(&self) -> DecodeStats {
        self.stats
    }

    /// Forgets a partial frame (after reopening the port).
    pub fn reset(&mut self) {
        self.in_frame = false;
        self.len = 0;
        self.poisoned = None;
    }

    /// Feeds one byte; returns a frame body or a drop when a line ends.
    pub fn push(&mut self, b: u8) -> Option<Decoded<'_>> {
        if b == b'$' {
            if self.in_frame && (self.len > 0 || self.poisoned.is_some()) {
                self.stats.truncated += 1;
            }
            self.in_frame = true;
            self.len = 0;
            self.poisoned = None;
            return None;
        }
        if !self.in_frame {
            self.stats.garbage_bytes += 1;
            return None;
        }
        if b == b'\n' {
            self.in_frame = false;
            if let Some(e) = self.poisoned.take() {
                self.stats.malformed += 1;
                return Some(Decoded::Dropped(e));
            }
            return match self.finish_line() {
                Ok(n) => {
                    self.stats.frames += 1;
                    Some(Decoded::Frame(&self.buf[..n]))
                }
                Err(e) => {
                    if e == FrameError::BadCrc {
                        self.stats.bad_crc += 1;
                    } else {
                        self.stats.malformed += 1;
                    }
                    Some(Decoded::Dropped(e))
                }
            };
        }
        if self.poisoned.is_some() {
            return None;
        }
        if b == b'\r' {
            return None;
        }
        if !(is_body_byte(b) || b == b'*') {
            self.poisoned = Some(FrameError::BadByte);
            return None;
        }
        if self.len == self.buf.len() {
            self.poisoned = Some(FrameError::Overlong);
            return None;
        }
        self.buf[self.len] = b;
        self.len += 1;
        None
    }

    /// Checks `body*HHHH` in the buffer; returns the body length.
    fn finish_line(&self) -> Result<usize, FrameError> {
        let line = &self.buf[..self.len];
        if line.len() < 5 || line[line.len() - 5] != b'*' {
            return Err(FrameError::Malformed);
        }
        let body_len = line.len() - 5;
        let body = &line[..body_len];
        if body.contains(&b'*') {
            return Err(FrameError::Malformed);
        }
        if body_len > MAX_BODY {
            return Err(FrameError::Overlong);
        }
        let mut crc: u16 = 0;
        for &h in &line[body_len + 1..] {
            crc = (crc << 4) | hex_value(h).ok_or(FrameError::Malformed)?;
        }
        if crc != crc16_ccitt(body) {
            return Err(FrameError::BadCrc);
        }
        Ok(body_len)
    }
}

/// A field of a frame body that does not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FieldError {
    #[error("message tag {0:?} is not known")]
    UnknownTag(String),
    #[error("field {index} ({name}) is missing")]
    Missing { index: usize, name: &'static str },
    #[error("field {index} ({name}) = {text:?} is not a valid number")]
    BadNumber { index: usize, name: &'static str, text: String },
    #[error("{0} extra field(s) after the last one")]
    Extra(usize),
}

/// Comma-separated fields of a frame body, parsed in order.
pub struct Fields<'a> {
    parts: core::str::Split<'a, char>,
    index: usize,
}

impl<'a> Fields<'a> {
    /// Splits `body`; returns the fields and the tag (field 0).
    pub fn new(body: &'a [u8]) -> (&'a str, Self) {
        // Bodies are printable ASCII (checked by the decoder and encoder);
        // anything else becomes an empty tag, which no message has.
        let text = core::str::from_utf8(body).unwrap_or("");
        let mut parts = text.split(',');
        let tag = parts.next().unwrap_or("");
        (tag, Self { parts, index: 1 })
    }

    fn next_text(&mut self, name: &'static str) -> Result<(usize, &'a str), FieldError> {
        let i = self.index;
        self.index += 1;
        self.parts.next().map(|t| (i, t)).ok_or(FieldError::Missing { index: i, name })
    }

    /// A decimal integer field of type `T`.
    pub fn int<T: core::str::FromStr>(&mut self, name: &'static str) -> Result<T, FieldError> {
        let (index, text) = self.next_text(name)?;
        text.parse().map_err(|_| FieldError::BadNumber { index, name, text: text.to_string() })
    }

    /// A hexadecimal `u32` field (status bit sets).
    pub fn hex(&mut self, name: &'static str) -> Result<u32, FieldError> {
        let (index, text) = self.next_text(name)?;
        let bad = || FieldError::BadNumber { index, name, text: text.to_string() };
        if text.is_empty() || text.len() > 8 {
            return Err(bad());
        }
        u32::from_str_radix(text, 16).map_err(|_| bad())
    }

    /// Succeeds when every field was consumed.
    pub fn end(mut self) -> Result<(), FieldError> {
        let extra = self.parts.by_ref().count();
        if extra == 0 { Ok(()) } else { Err(FieldError::Extra(extra)) }
    }
}

/// Maps a device's own clock onto the host's CLOCK_MONOTONIC.
///
/// The offset is `host_receive − device_time`: the true offset plus the
/// transfer delay, which is never negative. The smallest offset seen is the
/// best estimate (least-delay filter); it is let rise by `max_drift_ppm` of
/// the elapsed time so that a device clock running slower than the host's is
/// followed, while a faster one pulls the minimum down at once. A device time
/// that goes backwards (device restarted) or a jump of more than a second
/// against the estimate restarts the filter.
#[derive(Debug, Clone, Copy)]
pub struct DeviceClock {
    offset_ns: Option<i128>,
    last_device_ns: u64,
    last_host_ns: u64,
    max_drift_ppm: f64,
    resets: u64,
}

impl Default for DeviceClock {
    fn default() -> Self {
        Self::new(200.0)
    }
}

impl DeviceClock {
    pub fn new(max_drift_ppm: f64) -> Self {
        Self { offset_ns: None, last_device_ns: 0, last_host_ns: 0, max_drift_ppm, resets: 0 }
    }

    /// Records that a message stamped `device_ns` by the device arrived at `host_receive_ns`.
    pub fn observe(&mut self, device_ns: u64, host_receive_ns: u64) {
        let sample = i128::from(host_receive_ns) - i128::from(device_ns);
        match self.offset_ns {
            Some(off) if device_ns >= self.last_device_ns && (sample - off).abs() < 1_000_000_000 => {
                let elapsed = host_receive_ns.saturating_sub(self.last_host_ns) as f64;
                let aged = off + (elapsed * self.max_drift_ppm * 1e-6) as i128;
                self.offset_ns = Some(aged.min(sample));
            }
            Some(_) => {
                self.resets += 1;
                self.offset_ns = Some(sample);
            }
            None => self.offset_ns = Some(sample),
        }
        self.last_device_ns = device_ns;
        self.last_host_ns = host_receive_ns;
    }

    /// The host time of device time `device_ns` (None before the first observation).
    pub fn to_host_ns(&self, device_ns: u64) -> Option<u64> {
        self.offset_ns.map(|off| (i128::from(device_ns) + off).clamp(0, i128::from(u64::MAX)) as u64)
    }

    /// How often the filter restarted (device restarts, clock jumps).
    pub fn resets(&self) -> u64 {
        self.resets
    }
}

/// Maps the clock of a device that answers requests onto the host's: each
/// exchange brackets the device's stamp between the host's send and receive
/// times, so `offset = (send + receive)/2 − device` with an error of at most
/// half the round trip. The exchange with the shortest round trip wins (NTP's
/// clock filter); a held estimate ages by `2 · max_drift_ppm` of its age so
/// that a drifting device clock is followed. A device time that goes
/// backwards, or an offset jump of more than a second, restarts the filter.
#[derive(Debug, Clone, Copy)]
pub struct RoundTripClock {
    /// (offset, round trip, host time of the exchange), ns.
    best: Option<(i128, u64, u64)>,
    last_device_ns: u64,
    max_drift_ppm: f64,
    resets: u64,
}

impl Default for RoundTripClock {
    fn default() -> Self {
        Self::new(200.0)
    }
}

impl RoundTripClock {
    pub fn new(max_drift_ppm: f64) -> Self {
        Self { best: None, last_device_ns: 0, max_drift_ppm, resets: 0 }
    }

    /// Records an exchange: sent at `host_send_ns`, stamped `device_ns` by
    /// the device, answer received at `host_receive_ns`.
    pub fn observe(&mut self, device_ns: u64, host_send_ns: u64, host_receive_ns: u64) {
        let send = host_send_ns.min(host_receive_ns);
        let rtt = host_receive_ns - send;
        let offset = (i128::from(send) + i128::from(host_receive_ns)) / 2 - i128::from(device_ns);
        match self.best {
            Some((off, best_rtt, at)) if device_ns >= self.last_device_ns && (offset - off).abs() < 1_000_000_000 => {
                let aged =
                    best_rtt as f64 + 2.0 * self.max_drift_ppm * 1e-6 * host_receive_ns.saturating_sub(at) as f64;
                if rtt as f64 <= aged {
                    self.best = Some((offset, rtt, host_receive_ns));
                }
            }
            Some(_) => {
                self.resets += 1;
                self.best = Some((offset, rtt, host_receive_ns));
            }
            None => self.best = Some((offset, rtt, host_receive_ns)),
        }
        self.last_device_ns = device_ns;
    }

    /// The host time of device time `device_ns` (None before the first exchange).
    pub fn to_host_ns(&self, device_ns: u64) -> Option<u64> {
        self.best.map(|(off, _, _)| (i128::from(device_ns) + off).clamp(0, i128::from(u64::MAX)) as u64)
    }

    /// Half the round trip of the exchange in use: the bound on the mapping error, ns.
    pub fn error_bound_ns(&self) -> Option<u64> {
        self.best.map(|(_, rtt, _)| rtt / 2)
    }

    pub fn resets(&self) -> u64 {
        self.resets
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn decode_all(bytes: &[u8]) -> (Vec<Vec<u8>>, DecodeStats) {
        let mut d = LineDecoder::new();
        let mut out = Vec::new();
        for &b in bytes {
            if let Some(Decoded::Frame(body)) = d.push(b) {
                out.push(body.to_vec());
            }
        }
        (out, d.stats())
    }

    #[test]
    fn crc_check_value() {
        assert_eq!(crc16_ccitt(b"123456789"), 0x29B1);
    }

    #[test]
    fn frame_layout() {
        let f = FrameBuf::from_body(format_args!("A,1,2")).unwrap();
        let crc = crc16_ccitt(b"A,1,2");
        assert_eq!(f.as_bytes(), format!("$A,1,2*{crc:04X}\n").as_bytes());
    }

    #[test]
    fn overlong_body_is_refused_by_encoder_and_decoder() {
        let long = "x".repeat(MAX_BODY + 1);
        assert_eq!(FrameBuf::from_body(format_args!("{long}")).unwrap_err(), FrameError::Overlong);
        let crc = crc16_ccitt(long.as_bytes());
        let (frames, stats) = decode_all(format!("${long}*{crc:04X}\n").as_bytes());
        assert!(frames.is_empty());
        assert_eq!(stats.malformed, 1);
    }

    #[test]
    fn flipped_bit_is_caught() {
        let f = FrameBuf::from_body(format_args!("T,17,-80,40,5000")).unwrap();
        let mut bytes = f.as_bytes().to_vec();
        bytes[4] ^= 0x01;
        let (frames, stats) = decode_all(&bytes);
        assert!(frames.is_empty());
        assert_eq!(stats.bad_crc + stats.malformed, 1);
    }

    #[test]
    fn cut_frame_is_abandoned_at_next_dollar() {
        let good = FrameBuf::from_body(format_args!("A,2")).unwrap();
        let mut bytes = b"$A,1,23".to_vec();
        bytes.extend_from_slice(good.as_bytes());
        let (frames, stats) = decode_all(&bytes);
        assert_eq!(frames, vec![b"A,2".to_vec()]);
        assert_eq!(stats.truncated, 1);
    }

    #[test]
    fn clock_takes_least_delay_and_restarts_on_device_reset() {
        let mut c = DeviceClock::new(0.0);
        c.observe(1_000, 5_000_300);
        c.observe(2_000, 5_001_100);
        // Offsets 4_999_300 and 4_999_100: the smaller wins.
        assert_eq!(c.to_host_ns(3_000), Some(5_002_100));
        c.observe(10, 6_000_000); // device time went backwards
        assert_eq!(c.resets(), 1);
        assert_eq!(c.to_host_ns(10), Some(6_000_000));
    }

    #[test]
    fn round_trip_clock_keeps_the_tightest_exchange() {
        let mut c = RoundTripClock::new(0.0);
        // True offset 1_000_000 ns. A slow exchange (device answered late on
        // the way out), then a fast one.
        c.observe(5_000, 999_000 + 4_000, 1_000_000 + 5_500);
        c.observe(20_000, 1_000_000 + 19_900, 1_000_000 + 20_100);
        assert_eq!(c.to_host_ns(30_000), Some(1_030_000));
        assert_eq!(c.error_bound_ns(), Some(100));
        // A slower one later does not displace it (no drift allowed).
        c.observe(40_000, 1_000_000 + 38_000, 1_000_000 + 45_000);
        assert_eq!(c.to_host_ns(30_000), Some(1_030_000));
    }

    #[test]
    fn fields_parse_and_name_the_bad_one() {
        let (tag, mut f) = Fields::new(b"A,12,-5,zz");
        assert_eq!(tag, "A");
        assert_eq!(f.int::<u32>("seq").unwrap(), 12);
        assert_eq!(f.int::<i64>("count").unwrap(), -5);
        let e = f.int::<i64>("target").unwrap_err();
        assert_eq!(e, FieldError::BadNumber { index: 3, name: "target", text: "zz".into() });
    }

    proptest! {
        #[test]
        fn bodies_round_trip_through_garbage(
            bodies in proptest::collection::vec("[ -#%-)+-~]{0,40}", 1..8),
            garbage in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..30), 8),
        ) {
            // Garbage between frames must not eat a frame. Garbage containing
            // '$' opens a frame that the next frame's '$' abandons, unless it
            // also holds a '\n'; and garbage may itself form no valid frame
            // (CRC-16 makes a random valid frame vanishingly unlikely).
            let mut stream = Vec::new();
            for (i, b) in bodies.iter().enumerate() {
                let g: Vec<u8> = garbage[i].clone();
                stream.extend_from_slice(&g);
                stream.extend_from_slice(FrameBuf::from_body(format_args!("{b}")).unwrap().as_bytes());
            }
            let (frames, stats) = decode_all(&stream);
            let want: Vec<Vec<u8>> = bodies.iter().map(|b| b.as_bytes().to_vec()).collect();
            prop_assert_eq!(frames, want);
            prop_assert_eq!(stats.frames as usize, bodies.len());
        }
    }
}
