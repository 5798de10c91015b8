//! Pseudo-terminals for virtual devices: a pty pair whose slave is linked at
//! the path the robot process opens as its serial port, plus a device
//! thread that can disappear (port gone: the host sees a hang-up and cannot
//! reopen) and reappear (a fresh pty at the same path), go mute, or spit
//! garbage — the faults a real serial device shows.

use std::fs::File;
use std::io::{self, Read, Write};
use std::os::fd::{AsFd, AsRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use nix::fcntl::{FcntlArg, FdFlag, OFlag, fcntl};
use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
use nix::sys::termios::{SetArg, cfmakeraw, tcgetattr, tcsetattr};

/// One pty pair with its slave linked at `link`.
pub struct PtyLink {
    master: File,
    /// Held open so that the master never reads EIO while no host has the
    /// port open, and so that the raw mode set here persists.
    _slave: OwnedFd,
    slave_path: PathBuf,
    link: PathBuf,
    dropped_writes: u64,
}

impl PtyLink {
    /// Opens a pty pair in raw mode and (re)places the symlink `link` to its slave.
    pub fn open(link: &Path) -> io::Result<Self> {
        let pty = nix::pty::openpty(None, None).map_err(io::Error::from)?;
        // Raw on the slave side: no echo (the device would read its own
        // output back), no line editing, no CR/LF translation.
        let mut t = tcgetattr(pty.slave.as_fd()).map_err(io::Error::from)?;
        cfmakeraw(&mut t);
        tcsetattr(pty.slave.as_fd(), SetArg::TCSANOW, &t).map_err(io::Error::from)?;
        // Close-on-exec: a process spawned by the device's owner (a test
        // starting the robot process) must not inherit the master, or closing
        // it here would not hang up the slave.
        for fd in [pty.master.as_raw_fd(), pty.slave.as_raw_fd()] {
            fcntl(fd, FcntlArg::F_SETFD(FdFlag::FD_CLOEXEC)).map_err(io::Error::from)?;
        }
        // Non-blocking master: a host that stops reading must not stall the device.
        let flags =
            OFlag::from_bits_truncate(fcntl(pty.master.as_raw_fd(), FcntlArg::F_GETFL).map_err(io::Error::from)?);
        fcntl(pty.master.as_raw_fd(), FcntlArg::F_SETFL(flags | OFlag::O_NONBLOCK)).map_err(io::Error::from)?;
        let slave_path = nix::unistd::ttyname(pty.slave.as_fd()).map_err(io::Error::from)?;
        match std::fs::remove_file(link) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(e) => return Err(e),
        }
        std::os::unix::fs::symlink(&slave_path, link)?;
        Ok(Self {
            master: File::from(pty.master),
            _slave: pty.slave,
            slave_path,
            link: link.to_path_buf(),
            dropped_writes: 0,
        })
    }

    /// The pty slave the link points at.
    pub fn slave_path(&self) -> &Path {
        &self.slave_path
    }

    /// Bytes written by the host, waiting at most `timeout`; 0 when none came.
    pub fn read_timeout(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        let ms = u16::try_from(timeout.as_millis()).unwrap_or(u16::MAX);
        let mut fds = [PollFd::new(self.master.as_fd(), PollFlags::POLLIN)];
        match poll(&mut fds, PollTimeout::from(ms)) {
            Ok(0) => return Ok(0),
            Ok(_) => {}
            Err(nix::errno::Errno::EINTR) => return Ok(0),
            Err(e) => return Err(e.into()),
        }
        match self.master.read(buf) {
            Ok(n) => Ok(n),
            Err(e) if e.kind() == io::ErrorKind::WouldBlock || e.kind() == io::ErrorKind::Interrupted => Ok(0),
            Err(e) => Err(e),
        }
    }

    /// Writes `bytes` to the host; when the pty buffer is full (the host is
    /// not reading) the rest is dropped and counted, as a real device's
    /// transmitter would drop output nobody clocks in.
    pub fn write_or_drop(&mut self, bytes: &[u8]) -> io::Result<()> {
        let mut off = 0;
        while off < bytes.len() {
            match self.master.write(&bytes[off..]) {
                Ok(0) => break,
                Ok(n) => off += n,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                Err(e) => return Err(e),
            }
        }
        if off < bytes.len() {
            self.dropped_writes += 1;
        }
        Ok(())
    }

    /// Writes that did not fit the pty buffer.
    pub fn dropped_writes(&self) -> u64 {
        self.dropped_writes
    }
}

impl Drop for PtyLink {
    fn drop(&mut self) {
        // Only remove the link if it is still ours (a new device may own it).
        if std::fs::read_link(&self.link).is_ok_and(|t| t == self.slave_path) {
            let _ = std::fs::remove_file(&self.link);
        }
    }
}

/// Fault switches of a running device, shared with its thread.
#[derive(Debug, Default)]
pub struct DeviceControl {
    stop: AtomicBool,
    absent: AtomicBool,
    mute: AtomicBool,
    garbage_bytes: AtomicUsize,
}

impl DeviceControl {
    pub fn stopping(&self) -> bool {
        self.stop.load(Ordering::Acquire)
    }
    pub fn absent(&self) -> bool {
        self.absent.load(Ordering::Acquire)
    }
    /// Silent: the device reads but sends nothing.
    pub fn mute(&self) -> bool {
        self.mute.load(Ordering::Acquire)
    }
    /// Garbage bytes the device should send before its next message.
    pub fn take_garbage(&self) -> usize {
        self.garbage_bytes.swap(0, Ordering::AcqRel)
    }
}

/// A device thread serving a pty at a path; dropping it stops the thread and
/// removes the link.
pub struct DeviceHandle {
    control: Arc<DeviceControl>,
    thread: Option<JoinHandle<()>>,
    path: PathBuf,
}

impl DeviceHandle {
    /// Runs `serve` on its own thread. The runner opens the pty at `path`
    /// (again after each absence) and calls `serve(link, control)` in a loop;
    /// each call should return within ~10 ms. The first pty is open (and the
    /// link in place) when this returns.
    pub fn spawn<F>(name: &str, path: &Path, mut serve: F) -> io::Result<Self>
    where
        F: FnMut(&mut PtyLink, &DeviceControl) -> io::Result<()> + Send + 'static,
    {
        let control = Arc::new(DeviceControl::default());
        let first = PtyLink::open(path)?;
        let ctl = Arc::clone(&control);
        let link_path = path.to_path_buf();
        let thread = std::thread::Builder::new().name(name.to_string()).spawn(move || {
            let mut link = Some(first);
            while !ctl.stopping() {
                if ctl.absent() {
                    link = None;
                    std::thread::sleep(Duration::from_millis(5));
                    continue;
                }
                let Some(l) = link.as_mut() else {
                    match PtyLink::open(&link_path) {
                        Ok(l) => link = Some(l),
                        Err(e) => {
                            tracing::warn!(path = %link_path.display(), error = %e, "virtual device cannot reopen its pty");
                            std::thread::sleep(Duration::from_millis(50));
                        }
                    }
                    continue;
                };
                if let Err(e) = serve(l, &ctl) {
                    tracing::warn!(path = %link_path.display(), error = %e, "virtual device I/O error; reopening");
                    link = None;
                    std::thread::sleep(Duration::from_millis(5));
                }
            }
        })?;
        Ok(Self { control, thread: Some(thread), path: path.to_path_buf() })
    }

    /// The path the host opens.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The device vanishes: its pty closes (the host's reads hang up) and
    /// the path disappears.
    pub fn disappear(&self) {
        self.control.absent.store(true, Ordering::Release);
    }

    /// The device comes back on a fresh pty at the same path.
    pub fn reappear(&self) {
        self.control.absent.store(false, Ordering::Release);
    }

    /// Mute: the device keeps its port but sends nothing (host timeouts).
    pub fn set_mute(&self, mute: bool) {
        self.control.mute.store(mute, Ordering::Release);
    }

    /// Sends `n` random bytes before the next message.
    pub fn inject_garbage(&self, n: usize) {
        self.control.garbage_bytes.fetch_add(n, Ordering::AcqRel);
    }

    /// Stops the thread (and removes the link).
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.control.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for DeviceHandle {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// Line noise for garbage injection (may contain `$` and `\n`: the
/// receiver must resynchronise on its own).
pub fn garbage(n: usize, rng: &mut impl rand::RngCore) -> Vec<u8> {
    let mut v = vec![0u8; n];
    rng.fill_bytes(&mut v);
    v
}
