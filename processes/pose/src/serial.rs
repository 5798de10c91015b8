//! [`BaseDevice`] over a serial port: the real base, or the virtual one on a pty.

use std::io::{self, Read};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serialport::SerialPort;
use tilt3d_common::clock::monotonic_ns;
use tilt3d_turntable::serial::{is_timeout, open_port};
use tilt3d_turntable::serial_line::{DecodeStats, Decoded, LineDecoder};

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
    port: Option<Box<dyn SerialPort>>,
    decoder: LineDecoder,
    rx: [u8; 512],
    rx_start: usize,
    rx_end: usize,
    rx_stamp_ns: u64,
    bad_messages: u64,
}

impl SerialBase {
    pub fn open(path: &Path, baud: u32) -> Result<Self, BaseError> {
        let port = open_port(path, baud, Duration::from_millis(10)).map_err(|e| BaseError::Lost(e.to_string()))?;
        let mut b = Self::connect_later(path, baud);
        b.port = Some(port);
        Ok(b)
    }

    /// A base whose port is opened by the first reconnect (the process
    /// starts while the base is unplugged and publishes invalid poses).
    pub fn connect_later(path: &Path, baud: u32) -> Self {
        Self {
            path: path.to_path_buf(),
            baud,
            port: None,
            decoder: LineDecoder::new(),
            rx: [0; 512],
            rx_start: 0,
            rx_end: 0,
            rx_stamp_ns: 0,
            bad_messages: 0,
        }
    }

    /// Frames, garbage and CRC failures seen.
    pub fn decode_stats(&self) -> DecodeStats {
        self.decoder.stats()
    }
    /// Frames with a valid CRC that are not a valid sample.
    pub fn bad_messages(&self) -> u64 {
        self.bad_messages
    }

    fn drain(&mut self) -> Option<BaseSample> {
        while self.rx_start < self.rx_end {
            let b = self.rx[self.rx_start];
            self.rx_start += 1;
            if let Some(Decoded::Frame(body)) = self.decoder.push(b) {
                match BaseSample::parse(body) {
                    Ok(s) => return Some(s),
                    Err(e) => {
                        self.bad_messages += 1;
                        tracing::debug!(error = %e, "unparsable frame from robot base");
                    }
                }
            }
        }
        None
    }

    fn lost(&mut self, e: io::Error) -> BaseError {
        self.port = None;
        BaseError::Lost(format!("{} read: {e}", self.path.display()))
    }
}

impl BaseDevice for SerialBase {
    fn next_sample(&mut self, timeout: Duration) -> Result<Option<Timed>, BaseError> {
        // Samples still buffered carry the receive time of their read.
        if let Some(sample) = self.drain() {
            return Ok(Some(Timed { sample, host_receive_ns: self.rx_stamp_ns }));
        }
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            let Some(port) = self.port.as_mut() else {
                return Err(BaseError::Lost(format!("{} is closed", self.path.display())));
            };
            if let Err(e) = port.set_timeout(left) {
                return Err(self.lost(io::Error::other(e)));
            }
            match port.read(&mut self.rx) {
                Ok(0) => return Err(self.lost(io::Error::from(io::ErrorKind::UnexpectedEof))),
                Ok(n) => {
                    self.rx_stamp_ns = monotonic_ns();
                    self.rx_start = 0;
                    self.rx_end = n;
                    if let Some(sample) = self.drain() {
                        return Ok(Some(Timed { sample, host_receive_ns: self.rx_stamp_ns }));
                    }
                }
                Err(e) if is_timeout(&e) => return Ok(None),
                Err(e) => return Err(self.lost(e)),
            }
        }
    }

    fn reconnect(&mut self) -> Result<(), BaseError> {
        self.port = None;
        let port =
            open_port(&self.path, self.baud, Duration::from_millis(10)).map_err(|e| BaseError::Lost(e.to_string()))?;
        self.port = Some(port);
        self.decoder.reset();
        self.rx_start = 0;
        self.rx_end = 0;
        Ok(())
    }
}
