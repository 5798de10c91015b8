//! [`BaseDevice`] over a serial port: the real base, or the virtual one on a pty.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use tilt3d_serial_line::{DecodeStats, LineReader, open_port};

use crate::protocol::BaseSample;

/// A sample and when its last byte arrived (host CLOCK_MONOTONIC).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timed {
    pub sample: BaseSample,
    pub host_receive_ns: u64,
}

/// Why the base cannot be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BaseError {
    #[error("robot base {0}")]
    Lost(String),
}

/// The robot base's sensor stream (protocol in [`crate::protocol`]).
pub trait BaseDevice: Send {
    /// The next sample, waiting at most `timeout`; `Ok(None)` when none came.
    fn next_sample(&mut self, timeout: Duration) -> Result<Option<Timed>, BaseError>;

    /// Tries to reach a lost base again.
    fn reconnect(&mut self) -> Result<(), BaseError> {
        Ok(())
    }
}

/// The base on a serial port.
pub struct SerialBase {
    path: PathBuf,
    baud: u32,
    line: LineReader,
    bad_messages: u64,
}

impl SerialBase {
    pub fn open(path: &Path, baud: u32) -> Result<Self, BaseError> {
        let port = open_port(path, baud, Duration::from_millis(10)).map_err(|e| BaseError::Lost(e.to_string()))?;
        let mut b = Self::connect_later(path, baud);
        b.line.attach(port);
        Ok(b)
    }

    /// A base whose port is opened by the first reconnect (the process
    /// starts while the base is unplugged and publishes invalid poses).
    pub fn connect_later(path: &Path, baud: u32) -> Self {
        Self { path: path.to_path_buf(), baud, line: LineReader::new(), bad_messages: 0 }
    }

    /// Frames, garbage and CRC failures seen.
    pub fn decode_stats(&self) -> DecodeStats {
        self.line.decode_stats()
    }
    /// Frames with a valid CRC that are not a valid sample.
    pub fn bad_messages(&self) -> u64 {
        self.bad_messages
    }
}

impl BaseDevice for SerialBase {
    fn next_sample(&mut self, timeout: Duration) -> Result<Option<Timed>, BaseError> {
        // Samples still buffered come first and carry the receive time of their read.
        let deadline = Instant::now() + timeout;
        loop {
            let line = match self.line.next_line(deadline) {
                Ok(Some(line)) => line,
                Ok(None) => return Ok(None),
                Err(e) => return Err(BaseError::Lost(format!("{} {e}", self.path.display()))),
            };
            match BaseSample::parse(line.body) {
                Ok(sample) => return Ok(Some(Timed { sample, host_receive_ns: line.host_receive_ns })),
                Err(e) => {
                    self.bad_messages += 1;
                    tracing::debug!(error = %e, "unparsable frame from robot base");
                }
            }
        }
    }

    fn reconnect(&mut self) -> Result<(), BaseError> {
        self.line.close();
        let port =
            open_port(&self.path, self.baud, Duration::from_millis(10)).map_err(|e| BaseError::Lost(e.to_string()))?;
        self.line.attach(port);
        Ok(())
    }
}
