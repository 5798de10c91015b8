//! The host clock and the per-scan timestamp model.
//!
//! [`monotonic_ns`] is the group's clock from `tilt3d_common::clock`
//! (CLOCK_MONOTONIC), re-exported so the driver, the virtual device and the
//! tests stamp with the same function.
//!
//! Timestamp model (docs/system.md §1, docs/lms2xx-protocol.md §4.4): the host stamps
//! the arrival of a telegram's last byte. The telegram left the scanner at
//! the line rate (8N1 = 10 bits per byte), and its first byte went out
//! `response_latency` after the last beam was measured, so
//!
//! ```text
//! last_beam  = t_last_byte − bytes·10/baud − response_latency
//! first_beam = last_beam − last_beam_phase · LMS_REVOLUTION_NS
//! ```
//!
//! where `last_beam_phase` is the interlace model of
//! `ScanPacket::last_beam_phase` (≈ 1.497 revolutions for 180°/0.5°).
//!
//! `t_last_byte` is not simply when the read that completed the telegram
//! returned. A USB–serial adapter holds a partly filled packet for up to its
//! latency timer (16 ms on an FTDI as shipped) and a loaded host reads late,
//! so the last read can trail the wire by milliseconds. Every read is a
//! bound instead: the bytes it returned had left the wire by its stamp, and
//! the scanner clocks a telegram out back to back, so a read that ended `k`
//! bytes before the telegram's end bounds that end at `stamp + k·10/baud`.
//! [`ArrivalLog`] keeps the recent reads and [`ArrivalLog::wire_end_ns`]
//! takes the lowest bound: never earlier than the wire, and as late only as
//! the best-served read was.

pub use tilt3d_common::clock::{monotonic_ns, sleep_until_ns};
use tilt3d_shared_types::{LMS_REVOLUTION_NS, ScanPacket};

use crate::codec::ScanGeometry;

/// Bits on the wire per byte: start + 8 data + stop (8N1, §1.1).
pub const BITS_PER_BYTE: u64 = 10;

/// Time `bytes` take on the wire at `baud_bps`.
pub fn transfer_time_ns(bytes: usize, baud_bps: u32) -> u64 {
    if baud_bps == 0 {
        return 0;
    }
    (bytes as u64 * BITS_PER_BYTE * 1_000_000_000).div_ceil(u64::from(baud_bps))
}

/// From beam 0 of the first revolution to the last beam measured, for a
/// complete scan of `geometry`, by the `ScanPacket` interlace model.
pub fn scan_span_ns(geometry: ScanGeometry) -> u64 {
    let mut p = ScanPacket::zeroed();
    p.value_count = geometry.value_count() as u16;
    p.interlace = geometry.interlace();
    p.field_of_view_deg = geometry.field_of_view_deg();
    span_of(&p)
}

fn span_of(p: &ScanPacket) -> u64 {
    (p.last_beam_phase() * LMS_REVOLUTION_NS as f64).round() as u64
}

/// Reads remembered for the envelope: at 500 kbaud an adapter's 62-byte
/// packets split a 732-byte scan into 12 reads, a pty's 1 ms writes into 15;
/// at 38 400 baud the last 32 reads cover the telegram's last ~30 ms, which
/// is where the best bound lies.
pub const ARRIVALS_KEPT: usize = 32;

/// The stamps of the last reads by their position in the received byte
/// stream (see the module doc). Fixed size: no allocation per read.
#[derive(Debug, Clone)]
pub struct ArrivalLog {
    /// Stream position just past each read's last byte, and the read's stamp.
    ends: [u64; ARRIVALS_KEPT],
    stamps_ns: [u64; ARRIVALS_KEPT],
    next: usize,
    kept: usize,
    position: u64,
}

impl Default for ArrivalLog {
    fn default() -> Self {
        Self { ends: [0; ARRIVALS_KEPT], stamps_ns: [0; ARRIVALS_KEPT], next: 0, kept: 0, position: 0 }
    }
}

impl ArrivalLog {
    /// A read returned `bytes` bytes at `stamp_ns`.
    pub fn record(&mut self, bytes: usize, stamp_ns: u64) {
        self.position += bytes as u64;
        self.ends[self.next] = self.position;
        self.stamps_ns[self.next] = stamp_ns;
        self.next = (self.next + 1) % ARRIVALS_KEPT;
        self.kept = (self.kept + 1).min(ARRIVALS_KEPT);
    }

    /// Bytes read so far: the stream position after the last read.
    pub fn position(&self) -> u64 {
        self.position
    }

    /// Forgets the reads (the input was flushed: what follows is not
    /// contiguous with them on the wire).
    pub fn forget(&mut self) {
        self.kept = 0;
        self.next = 0;
    }

    /// The earliest time consistent with the reads at which the byte just
    /// before stream position `end_pos` finished on the wire, for a
    /// telegram of `telegram_bytes` sent back to back at `baud_bps`. Reads
    /// that ended inside the telegram bound it by their stamp plus the
    /// bytes still to come; the read that reached `end_pos` by its stamp.
    /// Also a prediction when `end_pos` has not been read yet. `None` when
    /// no read of the telegram is kept.
    pub fn wire_end_ns(&self, end_pos: u64, telegram_bytes: usize, baud_bps: u32) -> Option<u64> {
        let start = end_pos.saturating_sub(telegram_bytes as u64);
        let mut best: Option<u64> = None;
        for i in 0..self.kept {
            let (end, stamp) = (self.ends[i], self.stamps_ns[i]);
            if end <= start {
                continue;
            }
            let bound = if end >= end_pos {
                stamp
            } else {
                stamp.saturating_add(transfer_time_ns((end_pos - end) as usize, baud_bps))
            };
            best = Some(best.map_or(bound, |b| b.min(bound)));
        }
        best
    }
}

/// Sets `host_receive_stamp_ns` (when the read that completed the telegram
/// returned), `last_beam_stamp_ns` and `first_beam_stamp_ns` (from
/// `wire_end_ns`, when its last byte left the wire: [`ArrivalLog`]) of a
/// packet whose geometry is already filled.
pub fn stamp_scan(
    packet: &mut ScanPacket,
    received_ns: u64,
    wire_end_ns: u64,
    telegram_bytes: usize,
    baud_bps: u32,
    response_latency_ns: u64,
) {
    packet.host_receive_stamp_ns = received_ns;
    let last =
        wire_end_ns.saturating_sub(transfer_time_ns(telegram_bytes, baud_bps)).saturating_sub(response_latency_ns);
    packet.last_beam_stamp_ns = last;
    packet.first_beam_stamp_ns = last.saturating_sub(span_of(packet));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transfer_times_of_protocol_section_4_4() {
        // 732 bytes: 0.76 s at 9600, 0.19 s at 38400, 14.6 ms at 500 k.
        assert_eq!(transfer_time_ns(732, 9600), 762_500_000);
        assert_eq!(transfer_time_ns(732, 38_400), 190_625_000);
        assert_eq!(transfer_time_ns(732, 500_000), 14_640_000);
    }

    #[test]
    fn half_degree_scan_spans_two_interlaced_revolutions() {
        // Last beam = beam 359 of revolution 2: phase 1 + (179/180)·0.5.
        let want = (1.0 + 179.0 / 180.0 * 0.5) * LMS_REVOLUTION_NS as f64;
        assert_eq!(scan_span_ns(ScanGeometry::DEFAULT), want.round() as u64);
        // 1° scan: one revolution, the field is half of it (180/360).
        let one = ScanGeometry::new(180, 100).unwrap();
        assert_eq!(scan_span_ns(one), (0.5 * LMS_REVOLUTION_NS as f64).round() as u64);
    }

    #[test]
    fn stamps_follow_the_model() {
        let mut p = ScanPacket::zeroed();
        p.value_count = 361;
        p.interlace = 2;
        p.field_of_view_deg = 180;
        let t = 10_000_000_000;
        stamp_scan(&mut p, t + 16_000_000, t, 732, 500_000, 250_000);
        assert_eq!(p.host_receive_stamp_ns, t + 16_000_000);
        assert_eq!(p.last_beam_stamp_ns, t - 14_640_000 - 250_000);
        assert_eq!(p.first_beam_stamp_ns, p.last_beam_stamp_ns - scan_span_ns(ScanGeometry::DEFAULT));
        assert_eq!(p.beam_stamp_ns(0), p.first_beam_stamp_ns);
        assert_eq!(p.beam_stamp_ns(359), p.last_beam_stamp_ns);
    }

    /// Reads of one 732-byte telegram at 500 kbaud (2 µs a byte) whose wire
    /// ends at `end_ns`, delivered as an FTDI adapter does: 62-byte packets
    /// `usb_ns` after their last byte, the 50-byte tail after the 16 ms
    /// latency timer.
    fn ftdi_reads(log: &mut ArrivalLog, end_ns: u64, usb_ns: u64) {
        let byte_ns = 20_000; // 10 bits at 500 kbaud
        let t0 = end_ns - 732 * byte_ns;
        let mut sent = 0;
        while sent + 62 <= 732 {
            sent += 62;
            log.record(62, t0 + sent as u64 * byte_ns + usb_ns);
        }
        log.record(732 - sent, end_ns + 16_000_000);
    }

    #[test]
    fn envelope_sees_through_an_adapter_latency_timer() {
        let mut log = ArrivalLog::default();
        // Noise before the telegram, read long after: outside it, ignored.
        log.record(5, 1);
        let end = 20_000_000_000;
        ftdi_reads(&mut log, end, 300_000);
        let e = log.wire_end_ns(log.position(), 732, 500_000).unwrap();
        // Every read is late by ≥ 0.3 ms: the bound is never early, and the
        // last full packet (50 bytes before the end) gives end + 0.3 ms,
        // where the last read alone would say end + 16 ms.
        assert_eq!(e, end + 300_000);
    }

    #[test]
    fn envelope_predicts_the_end_of_a_telegram_still_arriving() {
        let mut log = ArrivalLog::default();
        // 100 of 732 bytes read, the 100th on time at 1 s.
        log.record(100, 1_000_000_000);
        let e = log.wire_end_ns(log.position() + 632, 732, 500_000).unwrap();
        assert_eq!(e, 1_000_000_000 + transfer_time_ns(632, 500_000));
        // After a flush nothing is known.
        log.forget();
        assert_eq!(log.wire_end_ns(log.position(), 732, 500_000), None);
    }

    #[test]
    fn envelope_uses_only_reads_of_the_telegram() {
        let mut log = ArrivalLog::default();
        // A read that ended exactly where the telegram starts says nothing
        // about it (the line may have been idle in between).
        log.record(10, 5);
        log.record(20, 1_000);
        assert_eq!(log.wire_end_ns(30, 20, 500_000), Some(1_000));
    }
}
