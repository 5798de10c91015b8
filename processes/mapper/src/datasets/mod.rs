//! Loaders for the real data sets in `tests/data` (tests/data/README.md), shared
//! by tests and the replay tool.

pub mod tdtk;

use tilt3d_shared_types::{LMS_REVOLUTION_NS, RangeUnit, ScanPacket};

/// The beam layout of an LMS scan packet (shared-types `ScanPacket` fields).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LmsLayout {
    pub start_angle_cdeg: i16,
    pub resolution_cdeg: u16,
    pub field_of_view_deg: u16,
    /// Mirror revolutions per scan: 1 (1°), 2 (0.5°), 4 (0.25°).
    pub interlace: u8,
}

/// A logged scan as the scanner process would have published it: cm mode,
/// `words` as the ranges (at most `MAX_BEAMS`), beam 0 at
/// `first_beam_stamp_ns`, the last beam by the interlace model, received
/// 15 ms later.
pub fn cm_scan_packet(
    layout: &LmsLayout,
    seq: u64,
    first_beam_stamp_ns: u64,
    words: impl IntoIterator<Item = u16>,
) -> ScanPacket {
    let mut p = ScanPacket::zeroed();
    p.seq = seq;
    p.start_angle_cdeg = layout.start_angle_cdeg;
    p.resolution_cdeg = layout.resolution_cdeg;
    p.field_of_view_deg = layout.field_of_view_deg;
    p.interlace = layout.interlace;
    p.unit = RangeUnit::Centimetre as u8;
    let mut n = 0u16;
    for (w, v) in p.ranges.iter_mut().zip(words) {
        *w = v;
        n += 1;
    }
    p.value_count = n;
    p.first_beam_stamp_ns = first_beam_stamp_ns;
    p.last_beam_stamp_ns = first_beam_stamp_ns + (p.last_beam_phase() * LMS_REVOLUTION_NS as f64).round() as u64;
    p.host_receive_stamp_ns = p.last_beam_stamp_ns + 15_000_000;
    p.publish_stamp_ns = p.host_receive_stamp_ns;
    p
}

/// Why a data file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{path}: {source}")]
    Io { path: std::path::PathBuf, source: std::io::Error },
    #[error("{origin} line {line}: {message}")]
    Parse { origin: String, line: usize, message: String },
}
