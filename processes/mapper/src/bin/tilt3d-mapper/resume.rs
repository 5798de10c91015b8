//! The mapper's checkpoint file: the map plus the receive stamp of the last
//! scan in it, so a restarted mapper replays exactly the scans it missed
//! from the scanner's history (stamps are CLOCK_MONOTONIC, so they stay
//! ordered across a scanner restart, unlike sequence numbers).
//!
//! Layout: `T3DMCK02` | last_receive_stamp_ns u64 LE | last_seq u64 LE |
//! scans_processed_total u64 LE | map checkpoint bytes.

use std::path::Path;

use anyhow::{Context, Result, bail};
use tilt3d_config::CheckpointPolicy;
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

/// The file's bytes for `mapper` at `at`, into `buf` (cleared first).
fn image(mapper: &Mapper, at: ResumePoint, buf: &mut Vec<u8>) {
    buf.clear();
    buf.extend_from_slice(MAGIC);
    buf.extend_from_slice(&at.last_receive_stamp_ns.to_le_bytes());
    buf.extend_from_slice(&at.last_seq.to_le_bytes());
    buf.extend_from_slice(&at.scans_processed_total.to_le_bytes());
    mapper.checkpoint_bytes_into(buf);
}

/// Writes the checkpoint atomically, encoded into `buf` (kept between
/// checkpoints, so it grows with the map instead of being allocated each
/// time). In the loop, not on a thread of its own: a writer thread (at
/// SCHED_OTHER or SCHED_IDLE) measured no fewer missed cycles in the bench's
/// idle mode (13 and 14 in 3 minutes, against 14 inline, same build).
pub fn save(mapper: &Mapper, at: ResumePoint, path: &Path, buf: &mut Vec<u8>) -> Result<()> {
    image(mapper, at, buf);
    Ok(tilt3d_files::write_atomic(path, buf)?)
}

/// Restores a checkpoint into `mapper`: `None` when there is none; the
/// error names the file and what is wrong. The grid is replaced only by a
/// checkpoint that decodes whole.
pub fn load(mapper: &mut Mapper, path: &Path) -> Result<Option<ResumePoint>> {
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).with_context(|| format!("reading checkpoint {}", path.display())),
    };
    if bytes.len() < HEADER || &bytes[..8] != MAGIC {
        bail!("checkpoint {} is not a tilt3d mapper checkpoint (bad magic or truncated header)", path.display());
    }
    let word = |i: usize| u64::from_le_bytes(bytes[i..i + 8].try_into().unwrap_or([0; 8]));
    let at = ResumePoint { last_receive_stamp_ns: word(8), last_seq: word(16), scans_processed_total: word(24) };
    mapper.restore_checkpoint_bytes(&bytes[HEADER..]).with_context(|| format!("checkpoint {}", path.display()))?;
    Ok(Some(at))
}

/// Loads the checkpoint at `path`, or deals with one that cannot be used
/// as `policy` says: it is set aside or refused, never left to be
/// overwritten by the next checkpoint.
pub fn resume(mapper: &mut Mapper, path: &Path, policy: CheckpointPolicy) -> Result<ResumePoint> {
    let e = match load(mapper, path) {
        Ok(Some(at)) => {
            tracing::info!(checkpoint = %path.display(), last_seq = at.last_seq, "resumed from checkpoint");
            return Ok(at);
        }
        Ok(None) => return Ok(ResumePoint::default()),
        Err(e) => e,
    };
    match policy {
        CheckpointPolicy::Refuse => bail!(
            "{e:#}. The file is kept as it is: move it away, start with --fresh, or set \
             mapper.on_incompatible_checkpoint = \"set-aside\""
        ),
        CheckpointPolicy::SetAside => {
            let kept = tilt3d_files::set_aside(path)
                .with_context(|| format!("{e:#}; and it cannot be set aside, so the mapper stops"))?;
            tracing::warn!(
                error = %format!("{e:#}"),
                kept_as = %kept.display(),
                "checkpoint unusable: set aside (not overwritten); starting with an empty map"
            );
            Ok(ResumePoint::default())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tilt3d_config::RobotConfig;

    #[test]
    fn save_writes_what_load_reads_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mapper.ckpt");
        let mut m = Mapper::new(&RobotConfig::default()).unwrap();
        let mut st = tilt3d_mapper::grid::GridScanStats::default();
        let g = m.grid_mut();
        g.begin_scan();
        g.add_point(0.5, 0.2, 0.07, &mut st);
        g.end_scan(None, &mut st);
        let mut buf = Vec::new();
        for seq in [4, 7] {
            let at = ResumePoint { last_receive_stamp_ns: 123, last_seq: seq, scans_processed_total: 5 };
            save(&m, at, &path, &mut buf).unwrap();
        }
        let mut back = Mapper::new(&RobotConfig::default()).unwrap();
        assert_eq!(load(&mut back, &path).unwrap().expect("a checkpoint").last_seq, 7, "the last save wins");
        let cell = back.grid().cell_of(0.5, 0.2).unwrap();
        assert_eq!(back.grid().raw_m(cell.0, cell.1), m.grid().raw_m(cell.0, cell.1));
        assert!(!dir.path().join("mapper.tmp").exists(), "no temp file left");
    }
}
