//! [`MotionController`] over a serial port ([`tilt3d_serial_line::LineReader`]): the real
//! controller on RS-232/USB, or the virtual one on a pty.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use tilt3d_common::clock::monotonic_ns;
use tilt3d_serial_line::{DecodeStats, LineReader, open_port};

use crate::controller::{MotionController, MotionError, Received};
use crate::protocol::{Ack, HostCommand};

/// The motion controller on a serial port.
pub struct SerialMotionController {
    path: PathBuf,
    baud: u32,
    timeout: Duration,
    line: LineReader,
    stale_acks: u64,
    bad_messages: u64,
}

impl SerialMotionController {
    /// Opens the controller's port; `ack_timeout` bounds each transaction.
    pub fn open(path: &Path, baud: u32, ack_timeout: Duration) -> Result<Self, MotionError> {
        let port = open_port(path, baud, ack_timeout).map_err(|e| MotionError::Lost(e.to_string()))?;
        let mut c = Self::connect_later(path, baud, ack_timeout);
        c.line.attach(port);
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
            line: LineReader::new(),
            stale_acks: 0,
            bad_messages: 0,
        }
    }

    /// Frames seen, garbage and CRC failures on the receive side.
    pub fn decode_stats(&self) -> DecodeStats {
        self.line.decode_stats()
    }
    /// Acks of an earlier command (its reply came after the timeout).
    pub fn stale_acks(&self) -> u64 {
        self.stale_acks
    }
    /// Frames with a valid CRC that are not a valid ack.
    pub fn bad_messages(&self) -> u64 {
        self.bad_messages
    }
}

impl MotionController for SerialMotionController {
    fn transact(&mut self, cmd: &HostCommand, _now_ns: u64) -> Result<Received, MotionError> {
        let frame = cmd.encode();
        let Some(port) = self.line.port_mut() else {
            return Err(MotionError::Lost(format!("{} is closed", self.path.display())));
        };
        let sent = monotonic_ns();
        if let Err(e) = port.write_all(frame.as_bytes()) {
            self.line.close();
            return Err(MotionError::Lost(format!("{} write: {e}", self.path.display())));
        }
        let seq = cmd.seq();
        let deadline = Instant::now() + self.timeout;
        // Bytes left over from the previous transaction come first.
        loop {
            match self.line.next_line(deadline) {
                Ok(Some(line)) => match Ack::parse(line.body) {
                    Ok(ack) if ack.seq == seq => {
                        return Ok(Received { ack, host_send_ns: sent, host_receive_ns: line.host_receive_ns });
                    }
                    Ok(_) => self.stale_acks += 1,
                    Err(e) => {
                        self.bad_messages += 1;
                        tracing::debug!(error = %e, "unparsable frame from motion controller");
                    }
                },
                // The port timed out before the deadline (a signal): the ack may still come.
                Ok(None) if Instant::now() < deadline => {}
                Ok(None) => return Err(MotionError::Timeout { ms: self.timeout.as_millis() as u64 }),
                Err(e) => return Err(MotionError::Lost(format!("{} {e}", self.path.display()))),
            }
        }
    }

    fn reconnect(&mut self) -> Result<(), MotionError> {
        self.line.close();
        let port = open_port(&self.path, self.baud, self.timeout).map_err(|e| MotionError::Lost(e.to_string()))?;
        self.line.attach(port);
        Ok(())
    }
}
