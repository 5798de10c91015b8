//! The receive side of a line-protocol device on a serial port: the port
//! opened raw, a fixed receive buffer fed to the [`LineDecoder`], each line
//! stamped with the host time of the read that brought its last byte, and a
//! timeout told apart from a lost port. What a line means (acks, stale acks,
//! samples) stays with the caller.

use std::io::{self, Read};
use std::path::Path;
use std::time::{Duration, Instant};

use serialport::SerialPort;
use tilt3d_common::clock::monotonic_ns;

use crate::{DecodeStats, Decoded, LineDecoder, MAX_BODY, MAX_FRAME};

/// Receive buffer, bytes: four whole frames, so that one read takes what
/// queued up while the process was busy.
const RX_BUF_BYTES: usize = 4 * MAX_FRAME;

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

/// A frame read from the port.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Line<'a> {
    /// The frame's body, as [`Decoded::Frame`] gives it.
    pub body: &'a [u8],
    /// Host CLOCK_MONOTONIC just after the read that brought the line's last
    /// byte, ns. Lines that came in one read share it.
    pub host_receive_ns: u64,
}

/// Why no line can be read. Every variant but `Closed` has just dropped the
/// port: the device is reached again by [`LineReader::attach`]ing a new one.
/// The text completes a sentence that starts with the port's path.
#[derive(Debug, thiserror::Error)]
pub enum PortLost {
    #[error("is closed")]
    Closed,
    #[error("set timeout: {0}")]
    SetTimeout(serialport::Error),
    #[error("read: {0}")]
    Read(io::Error),
}

/// Lines from a serial port (see the module docs).
pub struct LineReader {
    port: Option<Box<dyn SerialPort>>,
    decoder: LineDecoder,
    rx: [u8; RX_BUF_BYTES],
    rx_start: usize,
    rx_end: usize,
    /// When the bytes in `rx` were read, host CLOCK_MONOTONIC ns.
    rx_stamp_ns: u64,
    /// The body of the last line handed out. Copied out of the decoder
    /// (≤ [`MAX_BODY`] bytes) because a borrow of it cannot be returned from
    /// inside the read loop.
    line: [u8; MAX_BODY],
}

impl Default for LineReader {
    fn default() -> Self {
        Self::new()
    }
}

impl LineReader {
    /// A reader without a port yet (the device may be unplugged at start).
    pub fn new() -> Self {
        Self {
            port: None,
            decoder: LineDecoder::new(),
            rx: [0; RX_BUF_BYTES],
            rx_start: 0,
            rx_end: 0,
            rx_stamp_ns: 0,
            line: [0; MAX_BODY],
        }
    }

    /// Reads from `port` from now on. Bytes and a partial frame from an
    /// earlier port are forgotten: they cannot be completed by the new one.
    pub fn attach(&mut self, port: Box<dyn SerialPort>) {
        self.port = Some(port);
        self.decoder.reset();
        self.rx_start = 0;
        self.rx_end = 0;
    }

    /// Drops the port (a write to it failed, or it is about to be reopened).
    pub fn close(&mut self) {
        self.port = None;
    }

    /// The port, for writing requests to the device; `None` while closed.
    pub fn port_mut(&mut self) -> Option<&mut (dyn SerialPort + 'static)> {
        self.port.as_deref_mut()
    }

    /// Frames, garbage and CRC failures seen on this reader, across ports.
    pub fn decode_stats(&self) -> DecodeStats {
        self.decoder.stats()
    }

    /// The next line with a valid CRC. Lines already read come first, even
    /// when `deadline` has passed; then the port is read until `deadline`.
    ///
    /// `Ok(None)`: no line by `deadline`, or the port timed out early (a
    /// signal interrupted the read); a caller that must wait the whole time
    /// asks again until `deadline`. Corrupt lines are skipped and counted in
    /// [`Self::decode_stats`].
    pub fn next_line(&mut self, deadline: Instant) -> Result<Option<Line<'_>>, PortLost> {
        loop {
            if let Some(len) = self.drain() {
                return Ok(Some(Line { body: &self.line[..len], host_receive_ns: self.rx_stamp_ns }));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            let Some(port) = self.port.as_mut() else {
                return Err(PortLost::Closed);
            };
            if let Err(e) = port.set_timeout(left) {
                self.port = None;
                return Err(PortLost::SetTimeout(e));
            }
            match port.read(&mut self.rx) {
                Ok(0) => {
                    self.port = None;
                    return Err(PortLost::Read(io::Error::from(io::ErrorKind::UnexpectedEof)));
                }
                Ok(n) => {
                    self.rx_stamp_ns = monotonic_ns();
                    self.rx_start = 0;
                    self.rx_end = n;
                }
                Err(e) if is_timeout(&e) => return Ok(None),
                Err(e) => {
                    self.port = None;
                    return Err(PortLost::Read(e));
                }
            }
        }
    }

    /// Feeds buffered bytes to the decoder until a frame completes; copies
    /// its body to `line` and returns its length.
    fn drain(&mut self) -> Option<usize> {
        while self.rx_start < self.rx_end {
            let b = self.rx[self.rx_start];
            self.rx_start += 1;
            if let Some(Decoded::Frame(body)) = self.decoder.push(b) {
                self.line[..body.len()].copy_from_slice(body);
                return Some(body.len());
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use std::io::Write;

    use serialport::TTYPort;

    use super::*;
    use crate::FrameBuf;

    /// A reader on the slave of a real pty pair; the test writes to the master.
    fn reader_on_pty() -> (TTYPort, LineReader) {
        let (master, slave) = TTYPort::pair().expect("pty pair");
        let mut reader = LineReader::new();
        reader.attach(Box::new(slave));
        (master, reader)
    }

    fn frame(body: &str) -> Vec<u8> {
        FrameBuf::from_body(format_args!("{body}")).unwrap().as_bytes().to_vec()
    }

    fn within(ms: u64) -> Instant {
        Instant::now() + Duration::from_millis(ms)
    }

    fn next_body(reader: &mut LineReader, ms: u64) -> Option<(Vec<u8>, u64)> {
        reader.next_line(within(ms)).expect("port is open").map(|l| (l.body.to_vec(), l.host_receive_ns))
    }

    #[test]
    fn a_line_split_across_reads_carries_the_stamp_of_its_last_read() {
        let (mut device, mut reader) = reader_on_pty();
        let f = frame("B,1,2,3");
        let (head, tail) = f.split_at(5);
        device.write_all(head).unwrap();
        assert_eq!(next_body(&mut reader, 30), None, "half a line is no line");
        let before_tail_ns = monotonic_ns();
        device.write_all(tail).unwrap();
        let (body, stamp_ns) = next_body(&mut reader, 1000).expect("the completed line");
        assert_eq!(body, b"B,1,2,3");
        assert!(stamp_ns >= before_tail_ns, "stamped by the first read, not the last");
        assert_eq!(reader.decode_stats().frames, 1);
    }

    #[test]
    fn a_corrupt_line_is_counted_and_skipped() {
        let (mut device, mut reader) = reader_on_pty();
        let mut bad = frame("A,1,0");
        bad[3] ^= 0x01; // a flipped bit in the body
        device.write_all(&bad).unwrap();
        device.write_all(&frame("A,2,0")).unwrap();
        let (body, _) = next_body(&mut reader, 1000).expect("the good line after the corrupt one");
        assert_eq!(body, b"A,2,0");
        let stats = reader.decode_stats();
        assert_eq!((stats.frames, stats.bad_crc), (1, 1), "{stats:?}");
    }

    #[test]
    fn a_timeout_returns_no_line_without_error_and_keeps_the_port() {
        let (mut device, mut reader) = reader_on_pty();
        let start = Instant::now();
        assert!(matches!(reader.next_line(within(30)), Ok(None)));
        assert!(start.elapsed() >= Duration::from_millis(25), "returned before the deadline: {:?}", start.elapsed());
        assert!(reader.port_mut().is_some(), "a silent device is not a lost one");
        device.write_all(&frame("A,3,0")).unwrap();
        assert_eq!(next_body(&mut reader, 1000).map(|(b, _)| b), Some(b"A,3,0".to_vec()));
    }

    #[test]
    fn lines_of_one_read_come_even_after_the_deadline_with_its_stamp() {
        let (mut device, mut reader) = reader_on_pty();
        let mut two = frame("A,4,0");
        two.extend_from_slice(&frame("A,5,0"));
        device.write_all(&two).unwrap();
        let (first, first_ns) = next_body(&mut reader, 1000).unwrap();
        // The deadline has passed: the second line must come from the buffer.
        let second = reader.next_line(Instant::now()).unwrap().expect("the buffered line");
        assert_eq!((first.as_slice(), second.body), (&b"A,4,0"[..], &b"A,5,0"[..]));
        assert_eq!(second.host_receive_ns, first_ns);
    }

    #[test]
    fn a_hung_up_port_is_lost_then_closed() {
        let (device, mut reader) = reader_on_pty();
        drop(device);
        match reader.next_line(within(1000)) {
            Err(PortLost::Read(e)) => assert!(!is_timeout(&e), "{e}"),
            other => panic!("hang-up read as {other:?}"),
        }
        assert!(reader.port_mut().is_none());
        assert!(matches!(reader.next_line(within(10)), Err(PortLost::Closed)));
    }

    #[test]
    fn attach_forgets_the_partial_line_of_the_old_port() {
        let (mut old, mut reader) = reader_on_pty();
        old.write_all(b"$A,6").unwrap();
        assert_eq!(next_body(&mut reader, 30), None);
        let (mut device, slave) = TTYPort::pair().unwrap();
        reader.attach(Box::new(slave));
        device.write_all(&frame("A,7,0")).unwrap();
        assert_eq!(next_body(&mut reader, 1000).map(|(b, _)| b), Some(b"A,7,0".to_vec()));
        // Without the reset the new '$' would have abandoned the old line.
        assert_eq!(reader.decode_stats().truncated, 0);
    }
}
