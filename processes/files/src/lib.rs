//! Files that are never half-written.
//!
//! Every file a tilt3d tool writes goes through this crate, so a crash, a
//! power cut (SIGKILL at any instant) or a full disk leaves either the old
//! file or the new one, never a truncated or mixed one:
//! - [`AtomicFile`] / [`write_atomic`]: one file, written to `<name>.tmp`,
//!   fsynced, renamed over the target, and the directory fsynced so the
//!   rename itself survives a power cut;
//! - [`StagedDir`]: a set of files that belong together (a map export with
//!   its `meta.json`, a simulator run's outputs) written into a staging
//!   directory and swapped into place in one `renameat2(RENAME_EXCHANGE)`,
//!   so a reader never sees old and new files mixed;
//! - [`set_aside`]: a file that cannot be used (a corrupt checkpoint) is
//!   renamed out of the way, never overwritten;
//! - [`ensure_dir`]: a directory, with an error that says what is wrong
//!   when the path is a file.
//!
//! Errors name the action and the path ([`FileError`]).

use std::ffi::CString;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};

/// What could not be done, to which path, and why.
#[derive(Debug, thiserror::Error)]
#[error("cannot {action} {path}: {source}")]
pub struct FileError {
    pub action: &'static str,
    pub path: PathBuf,
    #[source]
    pub source: io::Error,
}

impl FileError {
    pub fn new(action: &'static str, path: &Path, source: io::Error) -> Self {
        Self { action, path: path.to_path_buf(), source }
    }
}

fn on<'a>(action: &'static str, path: &'a Path) -> impl FnOnce(io::Error) -> FileError + 'a {
    move |e| FileError::new(action, path, e)
}

/// `path` with `suffix` appended to its file name (`a.bin` → `a.bin.tmp`;
/// unlike `with_extension`, never the same path as the input).
pub fn with_suffix(path: &Path, suffix: &str) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(suffix);
    PathBuf::from(s)
}

/// The directory that holds `path` (`.` for a bare file name).
fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// Makes a rename or a new entry in `dir` durable.
pub fn sync_dir(dir: &Path) -> Result<(), FileError> {
    File::open(dir).and_then(|d| d.sync_all()).map_err(on("sync directory", dir))
}

/// Creates `dir` and its parents if missing. A path that exists as
/// something other than a directory is an error that says so.
pub fn ensure_dir(dir: &Path) -> Result<(), FileError> {
    if dir.as_os_str().is_empty() {
        return Err(FileError::new("create directory", dir, io::Error::other("the path is empty")));
    }
    match std::fs::metadata(dir) {
        Ok(m) if m.is_dir() => return Ok(()),
        Ok(_) => {
            return Err(FileError::new("create directory", dir, io::Error::other("it exists and is not a directory")));
        }
        Err(_) => {}
    }
    // A parent that is a file gives ENOTDIR ("Not a directory"), which names the problem.
    std::fs::create_dir_all(dir).map_err(on("create directory", dir))
}

/// One file written atomically; keeps its temporary path between writes
/// (a process that rewrites its state file periodically allocates once).
#[derive(Debug, Clone)]
pub struct AtomicFile {
    path: PathBuf,
    tmp: PathBuf,
}

impl AtomicFile {
    pub fn new(path: &Path) -> Self {
        Self { path: path.to_path_buf(), tmp: with_suffix(path, ".tmp") }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Replaces the file with `bytes`.
    pub fn write(&self, bytes: &[u8]) -> Result<(), FileError> {
        self.write_with(|w| w.write_all(bytes))
    }

    /// Replaces the file with what `fill` writes (buffered). On any error
    /// the old file is untouched and the temporary file removed.
    pub fn write_with(&self, fill: impl FnOnce(&mut BufWriter<&File>) -> io::Result<()>) -> Result<(), FileError> {
        let result = self.write_tmp(fill).and_then(|()| {
            std::fs::rename(&self.tmp, &self.path).map_err(on("rename into place", &self.path))?;
            sync_dir(parent_dir(&self.path))
        });
        if result.is_err() {
            let _ = std::fs::remove_file(&self.tmp);
        }
        result
    }

    fn write_tmp(&self, fill: impl FnOnce(&mut BufWriter<&File>) -> io::Result<()>) -> Result<(), FileError> {
        let f = File::create(&self.tmp).map_err(on("write", &self.tmp))?;
        let mut w = BufWriter::with_capacity(64 * 1024, &f);
        fill(&mut w).and_then(|()| w.flush()).map_err(on("write", &self.tmp))?;
        drop(w);
        f.sync_all().map_err(on("sync", &self.tmp))
    }
}

/// Replaces `path` with `bytes` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), FileError> {
    AtomicFile::new(path).write(bytes)
}

/// Replaces `path` with what `fill` writes, atomically.
pub fn write_atomic_with(
    path: &Path,
    fill: impl FnOnce(&mut BufWriter<&File>) -> io::Result<()>,
) -> Result<(), FileError> {
    AtomicFile::new(path).write_with(fill)
}

/// Renames an unusable file to `<path>.rejected-<unix seconds>` (with a
/// counter if that exists too) and returns where it went. It is never
/// overwritten or deleted: the user decides what to do with it.
pub fn set_aside(path: &Path) -> Result<PathBuf, FileError> {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let mut to = with_suffix(path, &format!(".rejected-{secs}"));
    let mut n = 1;
    while std::fs::symlink_metadata(&to).is_ok() {
        to = with_suffix(path, &format!(".rejected-{secs}-{n}"));
        n += 1;
    }
    std::fs::rename(path, &to).map_err(on("set aside", path))?;
    sync_dir(parent_dir(path))?;
    Ok(to)
}

/// A set of files written together and put into place at once.
///
/// Files go into a staging directory beside the target
/// (`.<name>.staging-<pid>`); [`StagedDir::commit`] fsyncs it and swaps it
/// with the target in one atomic rename. Entries of the old target that the
/// new set does not contain (files a user put there) are carried over, so
/// committing never loses a file. Dropped without a commit, the staging
/// directory is removed and the target is untouched.
#[derive(Debug)]
pub struct StagedDir {
    target: PathBuf,
    staging: PathBuf,
    committed: bool,
}

impl StagedDir {
    /// Starts a staging directory for `target` (whose parent is created if missing).
    pub fn begin(target: &Path) -> Result<Self, FileError> {
        if std::fs::metadata(target).is_ok_and(|m| !m.is_dir()) {
            return Err(FileError::new("write into", target, io::Error::other("it exists and is not a directory")));
        }
        let name = target
            .file_name()
            .ok_or_else(|| FileError::new("write into", target, io::Error::other("the path names no directory")))?;
        let parent = parent_dir(target);
        ensure_dir(parent)?;
        let mut staged_name = std::ffi::OsString::from(".");
        staged_name.push(name);
        staged_name.push(format!(".staging-{}", std::process::id()));
        let staging = parent.join(staged_name);
        if std::fs::symlink_metadata(&staging).is_ok() {
            // Left by a process of ours that died (same pid reused): ours to remove.
            std::fs::remove_dir_all(&staging).map_err(on("clear", &staging))?;
        }
        std::fs::create_dir(&staging).map_err(on("create directory", &staging))?;
        Ok(Self { target: target.to_path_buf(), staging, committed: false })
    }

    /// Where to write the set's files.
    pub fn path(&self) -> &Path {
        &self.staging
    }

    /// The directory the files will be in after the commit.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Puts the set into place: fsync, carry over foreign entries, swap.
    pub fn commit(mut self) -> Result<(), FileError> {
        for entry in std::fs::read_dir(&self.staging).map_err(on("read", &self.staging))? {
            let entry = entry.map_err(on("read", &self.staging))?;
            if entry.file_type().is_ok_and(|t| t.is_file()) {
                let p = entry.path();
                File::open(&p).and_then(|f| f.sync_all()).map_err(on("sync", &p))?;
            }
        }
        let exists = std::fs::symlink_metadata(&self.target).is_ok();
        if exists {
            self.carry_over()?;
        }
        sync_dir(&self.staging)?;
        if exists {
            exchange(&self.staging, &self.target)?;
        } else {
            std::fs::rename(&self.staging, &self.target).map_err(on("rename into place", &self.target))?;
        }
        sync_dir(parent_dir(&self.target))?;
        self.committed = true;
        if exists {
            // The staging path now holds the old set; every file in it that
            // mattered was carried over (hard links), so this removes nothing
            // that is not in the new directory too.
            if let Err(e) = std::fs::remove_dir_all(&self.staging) {
                tracing::warn!(dir = %self.staging.display(), error = %e, "cannot remove the previous output set");
            }
        }
        Ok(())
    }

    /// Entries of the old target the new set lacks: regular files are hard
    /// linked in (the old directory keeps its link until the swap), other
    /// entries (directories) moved.
    fn carry_over(&self) -> Result<(), FileError> {
        for entry in std::fs::read_dir(&self.target).map_err(on("read", &self.target))? {
            let entry = entry.map_err(on("read", &self.target))?;
            let to = self.staging.join(entry.file_name());
            if std::fs::symlink_metadata(&to).is_ok() {
                continue;
            }
            let from = entry.path();
            let is_file = entry.file_type().is_ok_and(|t| t.is_file());
            let moved = if is_file { std::fs::hard_link(&from, &to) } else { std::fs::rename(&from, &to) };
            moved.map_err(on("carry over", &from))?;
        }
        Ok(())
    }
}

impl Drop for StagedDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}

/// Swaps two directory entries atomically (Linux `renameat2(RENAME_EXCHANGE)`).
fn exchange(a: &Path, b: &Path) -> Result<(), FileError> {
    let ca = CString::new(a.as_os_str().as_bytes()).map_err(|e| FileError::new("rename", a, io::Error::other(e)))?;
    let cb = CString::new(b.as_os_str().as_bytes()).map_err(|e| FileError::new("rename", b, io::Error::other(e)))?;
    // SAFETY: two valid NUL-terminated paths; AT_FDCWD resolves them like rename(2).
    let rc =
        unsafe { libc::renameat2(libc::AT_FDCWD, ca.as_ptr(), libc::AT_FDCWD, cb.as_ptr(), libc::RENAME_EXCHANGE) };
    if rc == 0 { Ok(()) } else { Err(FileError::new("swap into place", b, io::Error::last_os_error())) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_atomic_write_replaces_the_whole_file_and_leaves_no_temporary() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("state.bin");
        write_atomic(&p, b"first version, longer").unwrap();
        write_atomic(&p, b"second").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
        assert!(!with_suffix(&p, ".tmp").exists());
    }

    #[test]
    fn a_failed_write_keeps_the_old_file() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("map.npy");
        write_atomic(&p, b"old").unwrap();
        let e = write_atomic_with(&p, |w| {
            w.write_all(b"half")?;
            Err(io::Error::other("disk full"))
        })
        .unwrap_err();
        assert!(e.to_string().contains("map.npy.tmp"), "{e}");
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        assert!(!with_suffix(&p, ".tmp").exists());
    }

    #[test]
    fn ensure_dir_says_when_the_path_is_a_file() {
        let d = tempfile::tempdir().unwrap();
        let f = d.path().join("out");
        std::fs::write(&f, b"x").unwrap();
        let e = ensure_dir(&f).unwrap_err().to_string();
        assert!(e.contains("exists and is not a directory"), "{e}");
        let e = ensure_dir(&f.join("sub")).unwrap_err().to_string();
        assert!(e.to_lowercase().contains("not a directory"), "{e}");
        assert!(ensure_dir(Path::new("")).is_err());
        ensure_dir(&d.path().join("a/b")).unwrap();
    }

    #[test]
    fn a_set_aside_file_keeps_its_bytes_under_a_new_name() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("map.ckpt");
        std::fs::write(&p, b"corrupt").unwrap();
        let a = set_aside(&p).unwrap();
        std::fs::write(&p, b"corrupt again").unwrap();
        let b = set_aside(&p).unwrap();
        assert_ne!(a, b);
        assert_eq!(std::fs::read(&a).unwrap(), b"corrupt");
        assert_eq!(std::fs::read(&b).unwrap(), b"corrupt again");
        assert!(!p.exists());
        assert!(a.file_name().unwrap().to_string_lossy().starts_with("map.ckpt.rejected-"));
    }

    #[test]
    fn a_staged_dir_replaces_the_set_whole_and_keeps_foreign_files() {
        let d = tempfile::tempdir().unwrap();
        let target = d.path().join("map");
        let s = StagedDir::begin(&target).unwrap();
        std::fs::write(s.path().join("elevation.npy"), b"old e").unwrap();
        std::fs::write(s.path().join("meta.json"), b"old m").unwrap();
        s.commit().unwrap();
        std::fs::write(target.join("notes.txt"), b"the user's").unwrap();

        let s = StagedDir::begin(&target).unwrap();
        std::fs::write(s.path().join("elevation.npy"), b"new e").unwrap();
        // Not committed yet: the old set is intact.
        assert_eq!(std::fs::read(target.join("elevation.npy")).unwrap(), b"old e");
        std::fs::write(s.path().join("meta.json"), b"new m").unwrap();
        s.commit().unwrap();
        assert_eq!(std::fs::read(target.join("elevation.npy")).unwrap(), b"new e");
        assert_eq!(std::fs::read(target.join("meta.json")).unwrap(), b"new m");
        assert_eq!(std::fs::read(target.join("notes.txt")).unwrap(), b"the user's");
        let left: Vec<_> = std::fs::read_dir(d.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(left, vec![std::ffi::OsString::from("map")], "no staging directory left");
    }

    #[test]
    fn an_abandoned_staged_dir_leaves_the_target_alone() {
        let d = tempfile::tempdir().unwrap();
        let target = d.path().join("out");
        std::fs::create_dir(&target).unwrap();
        std::fs::write(target.join("metrics.json"), b"old").unwrap();
        {
            let s = StagedDir::begin(&target).unwrap();
            std::fs::write(s.path().join("metrics.json"), b"half").unwrap();
        }
        assert_eq!(std::fs::read(target.join("metrics.json")).unwrap(), b"old");
        assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 1);
    }
}
