//! The mapper's checkpoint file: the map plus the receive stamp of the last
//! scan in it, so a restarted mapper replays exactly the scans it missed
//! from the scanner's history (stamps are CLOCK_MONOTONIC, so they stay
//! ordered across a scanner restart, unlike sequence numbers).
//!
//! Layout: `T3DMCK02` | last_receive_stamp_ns u64 LE | last_seq u64 LE |
//! scans_processed_total u64 LE | map checkpoint bytes.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::thread::JoinHandle;
use std::time::Instant;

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

/// The file's bytes for `mapper` at `at`, into `buf` (cleared first).
fn image(mapper: &Mapper, at: ResumePoint, buf: &mut Vec<u8>) {
    buf.clear();
    buf.extend_from_slice(MAGIC);
    buf.extend_from_slice(&at.last_receive_stamp_ns.to_le_bytes());
    buf.extend_from_slice(&at.last_seq.to_le_bytes());
    buf.extend_from_slice(&at.scans_processed_total.to_le_bytes());
    mapper.checkpoint_bytes_into(buf);
}

/// Writes `bytes` to `path` atomically: temp file, fsync, rename.
fn write_atomically(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("tmp");
    let mut f = std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    f.write_all(bytes).with_context(|| format!("writing {}", tmp.display()))?;
    f.sync_all().with_context(|| format!("syncing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
    Ok(())
}

/// Writes the checkpoint here and now (at exit, and in tests).
pub fn save(mapper: &Mapper, at: ResumePoint, path: &Path) -> Result<()> {
    let mut buf = Vec::new();
    image(mapper, at, &mut buf);
    write_atomically(path, &buf)
}

/// Periodic checkpoints written on a thread of their own. The loop only
/// encodes the map into a buffer (about 1 ms for a 1 MB map); the file write
/// and the fsync, which a busy disk can hold for tens of milliseconds, never
/// stand in the 40 ms cycle. One buffer goes back and forth, so a checkpoint
/// allocates nothing once the buffer has grown to the map's size; while it
/// is being written the next checkpoint is skipped (counted), not queued.
pub struct CheckpointWriter {
    path: PathBuf,
    jobs: Option<SyncSender<Vec<u8>>>,
    written: Receiver<Vec<u8>>,
    spare: Option<Vec<u8>>,
    thread: Option<JoinHandle<()>>,
    /// Checkpoints not taken because the previous one was still being written.
    pub skipped: u64,
}

impl CheckpointWriter {
    /// Starts the writer thread for checkpoints at `path`.
    pub fn spawn(path: &Path) -> Result<Self> {
        let (jobs, todo) = std::sync::mpsc::sync_channel::<Vec<u8>>(1);
        let (done, written) = std::sync::mpsc::channel();
        let target = path.to_path_buf();
        let thread = std::thread::Builder::new()
            .name("checkpoint".into())
            .spawn(move || {
                if !tilt3d_common::realtime::run_thread_at_normal_priority() {
                    tracing::warn!("checkpoint thread: cannot leave the real-time class");
                }
                for buf in todo {
                    let t0 = Instant::now();
                    match write_atomically(&target, &buf) {
                        Ok(()) => tracing::debug!(
                            path = %target.display(),
                            bytes = buf.len(),
                            ms = t0.elapsed().as_secs_f64() * 1e3,
                            "checkpoint written"
                        ),
                        Err(e) => tracing::error!(error = %format!("{e:#}"), "checkpoint failed"),
                    }
                    if done.send(buf).is_err() {
                        break;
                    }
                }
            })
            .context("starting the checkpoint thread")?;
        Ok(Self {
            path: path.to_path_buf(),
            jobs: Some(jobs),
            written,
            spare: Some(Vec::new()),
            thread: Some(thread),
            skipped: 0,
        })
    }

    /// Encodes `mapper` at `at` and hands it to the writer thread.
    pub fn submit(&mut self, mapper: &Mapper, at: ResumePoint) {
        let Some(mut buf) = self.spare.take().or_else(|| self.written.try_recv().ok()) else {
            self.skipped += 1;
            tracing::debug!("checkpoint skipped: the last one is still being written");
            return;
        };
        image(mapper, at, &mut buf);
        match self.jobs.as_ref().map(|j| j.try_send(buf)) {
            Some(Ok(())) => {}
            Some(Err(TrySendError::Full(b) | TrySendError::Disconnected(b))) => {
                self.spare = Some(b);
                self.skipped += 1;
            }
            None => {}
        }
    }

    /// Lets the write in flight finish, then writes the last checkpoint of
    /// `mapper` here and now.
    pub fn finish(mut self, mapper: &Mapper, at: ResumePoint) -> Result<()> {
        self.jobs = None;
        if let Some(t) = self.thread.take()
            && t.join().is_err()
        {
            tracing::error!("the checkpoint thread panicked");
        }
        save(mapper, at, &self.path)
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use tilt3d_config::RobotConfig;

    fn mapper_with_a_cell() -> Mapper {
        let mut m = Mapper::new(&RobotConfig::default()).unwrap();
        let g = m.grid_mut();
        let mut st = tilt3d_mapper::grid::GridScanStats::default();
        g.begin_scan();
        g.add_point(0.5, 0.2, 0.07, &mut st);
        g.end_scan(None, &mut st);
        m
    }

    #[test]
    fn the_writer_thread_writes_what_load_reads_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("mapper.ckpt");
        let m = mapper_with_a_cell();
        let at = ResumePoint { last_receive_stamp_ns: 123, last_seq: 4, scans_processed_total: 5 };
        let mut w = CheckpointWriter::spawn(&path).unwrap();
        w.submit(&m, at);
        // The first write may still be running: a second one is skipped, not queued.
        w.submit(&m, ResumePoint { last_seq: 6, ..at });
        let last = ResumePoint { last_seq: 7, ..at };
        w.finish(&m, last).unwrap();
        let mut back = Mapper::new(&RobotConfig::default()).unwrap();
        assert_eq!(load(&mut back, &path).unwrap(), last, "finish writes the last state");
        let cell = back.grid().cell_of(0.5, 0.2).unwrap();
        assert_eq!(back.grid().raw_m(cell.0, cell.1), m.grid().raw_m(cell.0, cell.1));
        assert!(!dir.path().join("mapper.tmp").exists(), "no temp file left");
    }
}
