//! The per-beam decision files of docs/interfaces.md (`beams_seq.npy`,
//! `beams_range_cm.npy`, `beams_decision.npy`): written from the mapper's
//! scan reports, read back by tests and tools.

use std::path::Path;

use crate::error::MapperError;
use crate::npy;
use crate::pipeline::ScanReport;

/// Per-scan beam decisions accumulated over a run (one row per scan that
/// reached the mapper, in scan order). Appending grows vectors: this is
/// run-recording, outside the mapper's per-scan hot path.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BeamLog {
    pub width: usize,
    pub seq: Vec<u32>,
    pub range_cm: Vec<u16>,
    pub decision: Vec<u8>,
}

impl BeamLog {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn rows(&self) -> usize {
        self.seq.len()
    }

    /// Appends a report's row. Every row must have the same beam count
    /// (361 at 0.5°); a different one is an error naming both counts.
    pub fn push(&mut self, r: &ScanReport) -> Result<(), MapperError> {
        if self.seq.is_empty() {
            self.width = r.value_count;
        } else if r.value_count != self.width {
            return Err(MapperError::BeamLogWidth { seq: r.seq, expected: self.width, got: r.value_count });
        }
        // beams_seq.npy is uint32 (docs/interfaces.md): the wire seq modulo 2³².
        self.seq.push(r.seq as u32);
        self.range_cm.extend_from_slice(r.ranges());
        self.decision.extend_from_slice(r.decisions());
        Ok(())
    }

    /// Writes the three beam files into `dir` (created if missing).
    pub fn write(&self, dir: &Path) -> Result<(), MapperError> {
        tilt3d_files::ensure_dir(dir)?;
        let s = self.rows();
        let w = if s == 0 { 361 } else { self.width };
        npy::write(&dir.join("beams_seq.npy"), &[s], &self.seq)?;
        npy::write(&dir.join("beams_range_cm.npy"), &[s, w], &self.range_cm)?;
        npy::write(&dir.join("beams_decision.npy"), &[s, w], &self.decision)?;
        Ok(())
    }

    /// Reads the three beam files back, checking their shapes agree.
    pub fn read(dir: &Path) -> Result<Self, MapperError> {
        let seq = npy::read::<u32>(&dir.join("beams_seq.npy"))?;
        let range = npy::read::<u16>(&dir.join("beams_range_cm.npy"))?;
        let dec = npy::read::<u8>(&dir.join("beams_decision.npy"))?;
        let ok = seq.shape.len() == 1
            && range.shape.len() == 2
            && range.shape == dec.shape
            && range.shape[0] == seq.shape[0];
        if !ok {
            return Err(MapperError::Export {
                path: dir.to_path_buf(),
                message: format!(
                    "beam file shapes disagree: seq {:?}, range {:?}, decision {:?}",
                    seq.shape, range.shape, dec.shape
                ),
            });
        }
        Ok(Self { width: range.shape[1], seq: seq.data, range_cm: range.data, decision: dec.data })
    }
}
