//! A decoded B0 → [`ScanPacket`] (everything but `seq` and the stamps, which
//! come from the driver and the timestamp model in [`crate::clock`]).
//!
//! Value mapping (docs/lms2xx-protocol.md §4.2, shared-types `NO_ECHO_*`): the
//! low `distance_bits` of each value are the distance; a distance field in
//! `mask − 8 ..= mask` is a scanner code and becomes
//! `NO_ECHO_MIN + (code − (mask − 8))`; in mode 0x00 a set dazzle bit (15)
//! makes the beam [`NO_ECHO_DAZZLE`]. Values ≥ 8192 are "not a range" in
//! the system (docs/system.md §1, §6.3), so a real distance that large (only
//! possible in the 14/15/16-bit mm modes) is reported as out of range and
//! counted as clamped instead of being mistaken for a code.

use tilt3d_shared_types::{MAX_BEAMS, NO_ECHO_DAZZLE, NO_ECHO_MIN, NO_ECHO_OUT_OF_RANGE, ScanPacket};

use crate::codec::{MeasuringMode, ScanGeometry, ScanTelegram, ValueUnit};

/// What the driver established at initialisation and expects every B0 to match.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScanFormat {
    pub geometry: ScanGeometry,
    pub measuring_mode: MeasuringMode,
}

impl Default for ScanFormat {
    fn default() -> Self {
        Self { geometry: ScanGeometry::DEFAULT, measuring_mode: MeasuringMode::DEFAULT }
    }
}

/// Why a CRC-valid B0 cannot become a [`ScanPacket`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ScanError {
    #[error("B0 carries {actual} values, the configured {fov}°/{res_cdeg}/100° variant has {expected}")]
    ValueCount { expected: usize, actual: usize, fov: u16, res_cdeg: u16 },
    #[error("B0 is a partial scan (count-word bit 13); only complete scans are accepted")]
    Partial,
    #[error("B0 unit bits 14–15 = {0} are undefined (00 = cm, 01 = mm)")]
    UnknownUnit(u8),
}

/// Per-scan beam statistics from the conversion.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ScanSummary {
    /// Beams that became a `NO_ECHO_*` code.
    pub no_echo: u16,
    /// Beams with any bit above the distance field set.
    pub flagged: u16,
    /// Distances ≥ 8192 that the packet cannot carry (reported as out of range).
    pub clamped: u16,
}

/// One value mapped into the packet's range space.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MappedValue {
    pub range: u16,
    pub flagged: bool,
    pub clamped: bool,
}

/// Maps one raw value (see the module docs).
#[inline]
pub fn map_value(raw: u16, mode: MeasuringMode) -> MappedValue {
    let mask = mode.distance_mask();
    let distance = raw & mask;
    let flagged = raw & !mask != 0;
    let code_floor = mask - 8;
    let (range, clamped) = if mode.has_special_codes() && distance >= code_floor {
        (NO_ECHO_MIN + (distance - code_floor), false)
    } else if mode.dazzle_bit().is_some_and(|bit| raw & bit != 0) {
        (NO_ECHO_DAZZLE, false)
    } else if distance >= NO_ECHO_MIN {
        (NO_ECHO_OUT_OF_RANGE, true)
    } else {
        (distance, false)
    };
    MappedValue { range, flagged, clamped }
}

/// Fills `out` from `scan`: geometry, interlace, unit, status, ranges (with
/// the tail beyond `value_count` zeroed), flagged-beam count. Leaves `seq`
/// and every `*_stamp_ns` untouched. On error `out` is unchanged.
pub fn fill_scan_packet(
    scan: &ScanTelegram<'_>,
    format: &ScanFormat,
    out: &mut ScanPacket,
) -> Result<ScanSummary, ScanError> {
    let g = format.geometry;
    let n = scan.value_count();
    if scan.is_partial() {
        return Err(ScanError::Partial);
    }
    if n != g.value_count() || n > MAX_BEAMS {
        return Err(ScanError::ValueCount {
            expected: g.value_count(),
            actual: n,
            fov: g.field_of_view_deg(),
            res_cdeg: g.resolution_cdeg(),
        });
    }
    let unit = match scan.unit() {
        ValueUnit::Unknown(bits) => return Err(ScanError::UnknownUnit(bits)),
        u => u.range_unit().map(|u| u as u8).unwrap_or_default(),
    };
    let mut summary = ScanSummary::default();
    for (dst, raw) in out.ranges[..n].iter_mut().zip(scan.raw_values()) {
        let m = map_value(raw, format.measuring_mode);
        *dst = m.range;
        summary.no_echo += u16::from(m.range >= NO_ECHO_MIN);
        summary.flagged += u16::from(m.flagged);
        summary.clamped += u16::from(m.clamped);
    }
    out.ranges[n..].fill(0);
    out.start_angle_cdeg = g.start_angle_cdeg();
    out.resolution_cdeg = g.resolution_cdeg();
    out.field_of_view_deg = g.field_of_view_deg();
    out.value_count = n as u16;
    out.interlace = g.interlace();
    out.unit = unit;
    out.telegram_status = scan.status();
    out._reserved = 0;
    out.flagged_beams = summary.flagged;
    out._reserved2 = [0; 2];
    out.reply_wait_us = 0;
    out._pad = [0; 2];
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tilt3d_shared_types::{NO_ECHO_CHANNEL_ERROR, NO_ECHO_INVALID, NO_ECHO_LOW_SNR, NO_ECHO_OVERFLOW};

    #[test]
    fn every_13_bit_code_maps_to_its_named_constant() {
        let m = MeasuringMode::DEFAULT;
        let cases = [
            (0x1FF7, NO_ECHO_OUT_OF_RANGE),
            (0x1FFA, NO_ECHO_CHANNEL_ERROR),
            (0x1FFB, NO_ECHO_LOW_SNR),
            (0x1FFD, NO_ECHO_OVERFLOW),
            (0x1FFE, NO_ECHO_DAZZLE),
            (0x1FFF, NO_ECHO_INVALID),
        ];
        for (raw, want) in cases {
            assert_eq!(map_value(raw, m).range, want, "0x{raw:04X}");
        }
        // 8182 is the largest distance (RL: 81.82 m in cm mode).
        assert_eq!(map_value(8182, m).range, 8182);
    }

    #[test]
    fn dazzle_bit_and_field_flags() {
        let m = MeasuringMode::DEFAULT;
        // bit 15 in mode 0x00 = dazzle.
        assert_eq!(map_value(0x8000 | 1500, m), MappedValue { range: NO_ECHO_DAZZLE, flagged: true, clamped: false });
        // bit 13 = field A: a flag, the distance stays.
        assert_eq!(map_value(0x2000 | 1234, m), MappedValue { range: 1234, flagged: true, clamped: false });
        // mode 0x01: bits 13–15 are reflector levels, bit 15 is not dazzle.
        assert_eq!(map_value(0x8000 | 1500, MeasuringMode(0x01)).range, 1500);
    }

    #[test]
    fn wide_modes_use_their_own_codes_and_clamp_long_distances() {
        let m14 = MeasuringMode(0x03);
        assert_eq!(map_value(0x3FF7, m14).range, NO_ECHO_OUT_OF_RANGE);
        assert_eq!(map_value(0x3FFE, m14).range, NO_ECHO_DAZZLE);
        assert_eq!(map_value(0x1FFF, m14).range, 0x1FFF);
        assert_eq!(map_value(0x2000, m14), MappedValue { range: NO_ECHO_OUT_OF_RANGE, flagged: false, clamped: true });
        assert!(map_value(16_000, m14).clamped);
        let m15 = MeasuringMode(0x05);
        assert_eq!(map_value(0x7FFF, m15).range, NO_ECHO_INVALID);
        assert_eq!(map_value(0x8000 | 4000, m15), MappedValue { range: 4000, flagged: true, clamped: false });
    }
}
