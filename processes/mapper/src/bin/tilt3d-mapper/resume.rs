//! The mapper's checkpoint file: the map plus the receive stamp of the last
//! scan in it, so a restarted mapper replays exactly the scans it missed
//! from the scanner's history (stamps are CLOCK_MONOTONIC, so they stay
//! ordered across a scanner restart, unlike sequence numbers).
//!
//! Layout: `T3DMCK02` | last_receive_stamp_ns u64 LE | last_seq u64 LE |
//! scans_processed_total u64 LE | map checkpoint bytes.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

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
/// time), on the calling thread: the final checkpoint at exit.
pub fn save(mapper: &Mapper, at: ResumePoint, path: &Path, buf: &mut Vec<u8>) -> Result<()> {
    image(mapper, at, buf);
    Ok(tilt3d_files::write_atomic(path, buf)?)
}

/// A finished background write: how long write, fsync and rename took, or
/// why they failed.
pub type WriteOutcome = Result<Duration>;

/// The periodic checkpoints' writer: the loop encodes the image (its
/// consistent copy of the map, a few ms) and hands the buffer to a thread
/// of its own at SCHED_OTHER, which writes it atomically. In the loop, write,
/// fsync and rename took 18 ms at the median and over the cycle's 39 ms of
/// slack in 1 % of checkpoints (62 ms at most; `tilt3d-bench latency
/// --mode rt-idle`, 583 checkpoints), each then delaying the next scan. One
/// buffer goes back and forth, so nothing is allocated once it has grown to
/// the map's size.
pub struct CheckpointWriter {
    to_writer: SyncSender<Vec<u8>>,
    from_writer: Receiver<(Vec<u8>, WriteOutcome)>,
    /// The buffer to encode the next checkpoint into; `None` while the
    /// writer holds it.
    spare: Option<Vec<u8>>,
    thread: JoinHandle<()>,
}

impl CheckpointWriter {
    /// Starts the writer thread for checkpoints at `path`.
    pub fn spawn(path: PathBuf) -> Result<Self> {
        let (to_writer, jobs) = sync_channel::<Vec<u8>>(1);
        let (done, from_writer) = sync_channel::<(Vec<u8>, WriteOutcome)>(1);
        let thread = std::thread::Builder::new()
            .name("checkpoint".into())
            .spawn(move || {
                tilt3d_common::realtime::demote_this_thread("checkpoint");
                for buf in jobs {
                    let t0 = Instant::now();
                    let outcome = tilt3d_files::write_atomic(&path, &buf).map(|()| t0.elapsed()).map_err(Into::into);
                    if done.send((buf, outcome)).is_err() {
                        break;
                    }
                }
            })
            .context("starting the checkpoint writer thread")?;
        Ok(Self { to_writer, from_writer, spare: Some(Vec::new()), thread })
    }

    /// The outcome of the write handed over last, once it has finished.
    pub fn poll(&mut self) -> Option<WriteOutcome> {
        let (buf, outcome) = self.from_writer.try_recv().ok()?;
        self.spare = Some(buf);
        Some(outcome)
    }

    /// Encodes the checkpoint of `mapper` at `at` and hands it to the
    /// writer. `false`: the previous write has not finished, nothing was
    /// encoded (the next period tries again).
    pub fn submit(&mut self, mapper: &Mapper, at: ResumePoint) -> Result<bool> {
        let Some(mut buf) = self.spare.take() else { return Ok(false) };
        image(mapper, at, &mut buf);
        self.to_writer.send(buf).map_err(|_| anyhow::anyhow!("the checkpoint writer thread has stopped"))?;
        Ok(true)
    }

    /// Waits for the write in progress, stops the thread and returns the
    /// outcome of that last write (if one was in progress) and a buffer for
    /// the final checkpoint.
    pub fn finish(mut self) -> (Option<WriteOutcome>, Vec<u8>) {
        let last = if self.spare.is_none() {
            self.from_writer.recv().ok().map(|(buf, outcome)| {
                self.spare = Some(buf);
                outcome
            })
        } else {
            None
        };
        let Self { to_writer, thread, spare, .. } = self;
        drop(to_writer);
        let _ = thread.join();
        (last, spare.unwrap_or_default())
    }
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
