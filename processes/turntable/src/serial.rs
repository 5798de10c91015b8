//! [`MotionController`] over a serial port (`serialport`): the real
//! controller on RS-232/USB, or the virtual one on a pty.

use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serialport::SerialPort;

use crate::controller::{MotionController, MotionError, Received};
use crate::protocol::{Ack, HostCommand};
use tilt3d_common::clock::monotonic_ns;

use crate::serial_line::{DecodeStats, Decoded, LineDecoder};

/// Opens `path` as a raw 8N1 serial port with `timeout` for reads and writes
/// and drops whatever the device sent before we were listening.
pub fn open_port(path: &Path, baud: u32, timeout: Duration) -> io::Result<Box<dyn SerialPort>> {
    let port = serialport::new(path.to_string_lossy(), baud)
        .timeout(timeout)
        .data_bits(serialport::DataBits::Eight)
        .parity(serialport::Parity::None)
        .stop_bits(serialport::StopBits::One)
        .flow_control(serialport::FlowControl::None)
        .open()
        .map_err(|e| io::Error::other(format!("cannot open {}: {e}", path.display())))?;
    // Stale bytes would only be dropped by the decoder one by one.
    let _ = port.clear(serialport::ClearBuffer::Input);
    Ok(port)
}

/// Whether a read error is a timeout rather than a lost port.
pub fn is_timeout(e: &io::Error) -> bool {
    matches!(e.kind(), io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted)
}

/// The motion controller on a serial port.
pub struct SerialMotionController {
    path: PathBuf,
    baud: u32,
    timeout: Duration,
    port: Option<Box<dyn SerialPort>>,
    decoder: LineDecoder,
    rx: [u8; 512],
    rx_start: usize,
    rx_end: usize,
    stale_acks: u64,
    bad_messages: u64,
}

impl SerialMotionController {
    /// Opens the controller's port; `ack_timeout` bounds each transaction.
    pub fn open(path: &Path, baud: u32, ack_timeout: Duration) -> Result<Self, MotionError> {
        let port = open_port(path, baud, ack_timeout).map_err(|e| MotionError::Lost(e.to_string()))?;
        let mut c = Self::connect_later(path, baud, ack_timeout);
        c.port = Some(port);
        Ok(c)
    }

    /// A controller whose port is opened by the first reconnect (the
    /// process starts even while the controller is unplugged, reporting
    /// DEVICE_LOST until it appears).
    pub fn connect_later(path: &Path, baud: u32, ack_timeout: Duration) -> Self {
        Self {
            path: path.to_path_buf(),
            baud,
            timeout: ack_timeout,
            port: None,
            decoder: LineDecoder::new(),
            rx: [0; 512],
            rx_start: 0,
            rx_end: 0,
            stale_acks: 0,
            bad_messages: 0,
        }
    }

    /// Frames seen, garbage and CRC failures on the receive side.
    pub fn decode_stats(&self) -> DecodeStats {
        self.decoder.stats()
    }
    /// Acks of an earlier command (its reply came after the timeout).
    pub fn stale_acks(&self) -> u64 {
        self.stale_acks
    }
    /// Frames with a valid CRC that are not a valid ack.
    pub fn bad_messages(&self) -> u64 {
        self.bad_messages
    }

    fn lost(&mut self, what: &str, e: io::Error) -> MotionError {
        self.port = None;
        MotionError::Lost(format!("{} {what}: {e}", self.path.display()))
    }

    /// Feeds buffered bytes to the decoder; returns the ack for `seq` if one completes.
    fn drain(&mut self, seq: u32) -> Option<Ack> {
        while self.rx_start < self.rx_end {
            let b = self.rx[self.rx_start];
            self.rx_start += 1;
            if let Some(Decoded::Frame(body)) = self.decoder.push(b) {
                match Ack::parse(body) {
                    Ok(ack) if ack.seq == seq => return Some(ack),
                    Ok(_) => self.stale_acks += 1,
                    Err(e) => {
                        self.bad_messages += 1;
                        tracing::debug!(error = %e, "unparsable frame from motion controller");
                    }
                }
            }
        }
        None
    }
}

impl MotionController for SerialMotionController {
    fn transact(&mut self, cmd: &HostCommand, _now_ns: u64) -> Result<Received, MotionError> {
        let frame = cmd.encode();
        let Some(port) = self.port.as_mut() else {
            return Err(MotionError::Lost(format!("{} is closed", self.path.display())));
        };
        let sent = monotonic_ns();
        if let Err(e) = port.write_all(frame.as_bytes()) {
            return Err(self.lost("write", e));
        }
        let seq = cmd.seq();
        // Bytes left over from the previous transaction come first.
        if let Some(ack) = self.drain(seq) {
            return Ok(Received { ack, host_send_ns: sent, host_receive_ns: monotonic_ns() });
        }
        let deadline = Instant::now() + self.timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(MotionError::Timeout { ms: self.timeout.as_millis() as u64 });
            }
            let port = self.port.as_mut().expect("port is open");
            if let Err(e) = port.set_timeout(left) {
                return Err(self.lost("set timeout", io::Error::other(e)));
            }
            match port.read(&mut self.rx) {
                Ok(0) => return Err(self.lost("read", io::Error::from(io::ErrorKind::UnexpectedEof))),
                Ok(n) => {
                    let t = monotonic_ns();
                    self.rx_start = 0;
                    self.rx_end = n;
                    if let Some(ack) = self.drain(seq) {
                        return Ok(Received { ack, host_send_ns: sent, host_receive_ns: t });
                    }
                }
                Err(e) if is_timeout(&e) => {}
                Err(e) => return Err(self.lost("read", e)),
            }
        }
    }

    fn reconnect(&mut self) -> Result<(), MotionError> {
        self.port = None;
        let port = open_port(&self.path, self.baud, self.timeout).map_err(|e| MotionError::Lost(e.to_string()))?;
        self.port = Some(port);
        self.decoder.reset();
        self.rx_start = 0;
        self.rx_end = 0;
        Ok(())
    }
}
