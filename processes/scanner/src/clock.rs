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

/// Sets `host_receive_stamp_ns`, `last_beam_stamp_ns` and
/// `first_beam_stamp_ns` of a packet whose geometry is already filled.
pub fn stamp_scan(
    packet: &mut ScanPacket,
    last_byte_ns: u64,
    telegram_bytes: usize,
    baud_bps: u32,
    response_latency_ns: u64,
) {
    packet.host_receive_stamp_ns = last_byte_ns;
    let last =
        last_byte_ns.saturating_sub(transfer_time_ns(telegram_bytes, baud_bps)).saturating_sub(response_latency_ns);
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
        stamp_scan(&mut p, t, 732, 500_000, 250_000);
        assert_eq!(p.host_receive_stamp_ns, t);
        assert_eq!(p.last_beam_stamp_ns, t - 14_640_000 - 250_000);
        assert_eq!(p.first_beam_stamp_ns, p.last_beam_stamp_ns - scan_span_ns(ScanGeometry::DEFAULT));
        assert_eq!(p.beam_stamp_ns(0), p.first_beam_stamp_ns);
        assert_eq!(p.beam_stamp_ns(359), p.last_beam_stamp_ns);
    }
}
