//! The mapper's checkpoint file: the map plus the receive stamp of the last
//! scan in it, so a restarted mapper replays exactly the scans it missed
//! from the scanner's history (stamps are CLOCK_MONOTONIC, so they stay
//! ordered across a scanner restart, unlike sequence numbers).
//!
//! Layout: `T3DMCK02` | last_receive_stamp_ns u64 LE | last_seq u64 LE |
//! scans_processed_total u64 LE | map checkpoint bytes.

use std::io::Write;
use std::path::Path;

use anyhow::{Context, Result, bail};
use tilt3d_mapper::Mapper;

const MAGIC: &[u8; 8] = b"T3DMCK02";
const HEADER: usize = 32;

/// Where a restored mapper continues.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ResumePoint {
    pub last_receive_stamp_ns: u64,
    pub last_seq: u64,
    /// Scans mapped by every instance of the mapper in this run so far.
    pub scans_processed_total: u64,
}

/// Writes the checkpoint atomically: temp file, fsync, rename.
pub fn save(mapper: &Mapper, at: ResumePoint, path: &Path) -> Result<()> {
    let tmp = path.with_extension("tmp");
    let mut f = std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    f.write_all(MAGIC)?;
    f.write_all(&at.last_receive_stamp_ns.to_le_bytes())?;
    f.write_all(&at.last_seq.to_le_bytes())?;
    f.write_all(&at.scans_processed_total.to_le_bytes())?;
    f.write_all(&mapper.checkpoint_bytes())?;
    f.sync_all()?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
    Ok(())
}

/// Restores a checkpoint into `mapper`; the error names the file and what is wrong.
pub fn load(mapper: &mut Mapper, path: &Path) -> Result<ResumePoint> {
    let bytes = std::fs::read(path).with_context(|| format!("reading checkpoint {}", path.display()))?;
    if bytes.len() < HEADER || &bytes[..8] != MAGIC {
        bail!("checkpoint {} is not a tilt3d mapper checkpoint (bad magic or truncated header)", path.display());
    }
    let word = |i: usize| u64::from_le_bytes(bytes[i..i + 8].try_into().unwrap_or([0; 8]));
    let at = ResumePoint { last_receive_stamp_ns: word(8), last_seq: word(16), scans_processed_total: word(24) };
    mapper.restore_checkpoint_bytes(&bytes[HEADER..]).with_context(|| format!("checkpoint {}", path.display()))?;
    Ok(at)
}
