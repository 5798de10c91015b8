//! The serial line between a virtual device and its host, modelled as the
//! real one behaves rather than as a pty does.
//!
//! A real LMS291 never sees back-pressure: it clocks bytes out at the line
//! rate whether or not anyone reads them. The host's UART and tty layer hold
//! a few KiB (Linux's N_TTY read buffer is 4 KiB); bytes are lost only when
//! the host leaves that much unread, an overrun. A pty behaves differently:
//! a write into a full master fails with `EAGAIN`, and a device that took
//! that as "lost" would drop bytes a real host would have buffered.
//!
//! So the device hands every byte that finished on the wire to a
//! [`HostLine`], which
//! - optionally holds it in a USB–serial adapter's FIFO first (FTDI chips
//!   forward a USB packet when it is full or when their latency timer
//!   expires, 16 ms by default),
//! - then puts it into the modelled host buffer: what the host has not yet
//!   read from the pty (`FIONREAD` on the slave) plus what the pty has not
//!   yet taken from us; only bytes beyond that buffer's capacity are lost,
//!   counted as an overrun,
//! - and retries a refused pty write on the next tick instead of dropping it.

use std::collections::VecDeque;
use std::io::{self, Write};

/// Linux's N_TTY read buffer: what a host holds before an overrun.
pub const DEFAULT_HOST_BUFFER_BYTES: usize = 4096;
/// How often a refused pty write is retried, ns.
const RETRY_NS: u64 = 1_000_000;
/// Overruns are logged at most this often, ns (a flood stays one line a second).
const OVERRUN_LOG_NS: u64 = 1_000_000_000;

/// A USB–serial adapter between the line and the host (FTDI FT232-style).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UsbSerialAdapter {
    /// The latency timer: a partly filled packet waits this long, ms (FTDI default 16).
    pub latency_timer_ms: u32,
    /// Payload bytes of one USB packet (62 for a full-speed FTDI: 64 less 2 status bytes).
    pub packet_bytes: usize,
}

impl UsbSerialAdapter {
    /// An FTDI adapter as it ships: 16 ms latency timer, 62-byte packets.
    pub const FTDI_DEFAULT: Self = Self { latency_timer_ms: 16, packet_bytes: 62 };
    /// The same adapter after `setserial low_latency` (latency timer 1 ms).
    pub const FTDI_LOW_LATENCY: Self = Self { latency_timer_ms: 1, packet_bytes: 62 };
}

/// How the line and the host's receive side are modelled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HostLineConfig {
    /// The host's receive buffer (UART FIFO + tty layer), bytes.
    pub host_buffer_bytes: usize,
    /// An adapter between the line and the host; `None` for a native UART.
    pub adapter: Option<UsbSerialAdapter>,
}

impl Default for HostLineConfig {
    fn default() -> Self {
        Self { host_buffer_bytes: DEFAULT_HOST_BUFFER_BYTES, adapter: None }
    }
}

/// Counters of the line, bytes unless named otherwise.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HostLineStats {
    /// Bytes the pty took (they reached the host).
    pub delivered: u64,
    /// Bytes lost because the host left its buffer full (a real overrun).
    pub overrun: u64,
    /// Separate overrun episodes (a run of lost bytes counts once).
    pub overrun_events: u64,
    /// Writes the pty refused or took in part; the rest was retried, not lost.
    pub pty_refusals: u64,
    /// The largest host backlog seen (unread + not yet taken by the pty).
    pub max_backlog: u64,
}

/// The line's state: adapter FIFO, bytes the pty has not taken yet, counters.
#[derive(Debug)]
pub struct HostLine {
    cfg: HostLineConfig,
    adapter_fifo: VecDeque<u8>,
    /// When the adapter last sent a packet (its latency timer runs from there).
    adapter_last_release_ns: u64,
    /// In the host buffer already, but the pty has not taken them yet.
    pending: VecDeque<u8>,
    stats: HostLineStats,
    in_overrun: bool,
    last_overrun_log_ns: Option<u64>,
    overrun_since_log: u64,
}

impl HostLine {
    pub fn new(cfg: HostLineConfig) -> Self {
        let cap = cfg.host_buffer_bytes.max(1);
        Self {
            cfg,
            adapter_fifo: VecDeque::with_capacity(cfg.adapter.map_or(0, |a| a.packet_bytes.max(1) * 4)),
            adapter_last_release_ns: 0,
            pending: VecDeque::with_capacity(cap),
            stats: HostLineStats::default(),
            in_overrun: false,
            last_overrun_log_ns: None,
            overrun_since_log: 0,
        }
    }

    pub fn config(&self) -> HostLineConfig {
        self.cfg
    }

    pub fn stats(&self) -> HostLineStats {
        self.stats
    }

    /// Bytes in flight on our side (adapter FIFO and not yet in the pty).
    pub fn backlog(&self) -> usize {
        self.adapter_fifo.len() + self.pending.len()
    }

    /// Forgets everything in flight (the device was unplugged or reset).
    pub fn clear(&mut self) {
        self.adapter_fifo.clear();
        self.pending.clear();
        self.in_overrun = false;
    }

    /// `bytes` finished on the wire at `now_ns`. `host_unread` is what the
    /// host has not read from the pty yet.
    pub fn clock_in(&mut self, bytes: &[u8], now_ns: u64, host_unread: usize) {
        match self.cfg.adapter {
            None => self.put_in_host_buffer(bytes, now_ns, host_unread),
            Some(_) => {
                if self.adapter_fifo.is_empty() && self.adapter_last_release_ns + self.latency_ns() <= now_ns {
                    // An idle adapter's timer restarts with the first byte it holds.
                    self.adapter_last_release_ns = now_ns;
                }
                self.adapter_fifo.extend(bytes);
                self.release_adapter(now_ns, host_unread);
            }
        }
    }

    /// Moves what is due: adapter packets whose time has come, then as much
    /// of the host buffer as the pty takes. A refusal (`EAGAIN`, short
    /// write) keeps the bytes for the next call.
    pub fn flush(&mut self, now_ns: u64, pty: &mut impl Write, host_unread: usize) -> io::Result<()> {
        self.release_adapter(now_ns, host_unread);
        while !self.pending.is_empty() {
            let (front, _) = self.pending.as_slices();
            let offered = front.len();
            match pty.write(front) {
                Ok(0) => {
                    self.stats.pty_refusals += 1;
                    break;
                }
                Ok(n) => {
                    self.pending.drain(..n);
                    self.stats.delivered += n as u64;
                    if n < offered {
                        self.stats.pty_refusals += 1;
                        break;
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                // serialport's TTYPort reports a full pty as TimedOut (it polls
                // for writability first); a raw fd says WouldBlock.
                Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut) => {
                    self.stats.pty_refusals += 1;
                    break;
                }
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }

    /// When [`HostLine::flush`] next has work: a retry of refused bytes or
    /// the adapter's latency timer.
    pub fn next_due_ns(&self, now_ns: u64) -> Option<u64> {
        let retry = (!self.pending.is_empty()).then_some(now_ns + RETRY_NS);
        let timer = (!self.adapter_fifo.is_empty()).then(|| self.adapter_last_release_ns + self.latency_ns());
        match (retry, timer) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    fn latency_ns(&self) -> u64 {
        self.cfg.adapter.map_or(0, |a| u64::from(a.latency_timer_ms) * 1_000_000)
    }

    /// The adapter forwards full packets at once and a partial one when its
    /// latency timer expires.
    fn release_adapter(&mut self, now_ns: u64, host_unread: usize) {
        let Some(a) = self.cfg.adapter else { return };
        let packet = a.packet_bytes.max(1);
        while self.adapter_fifo.len() >= packet {
            self.adapter_last_release_ns = now_ns;
            self.move_from_fifo(packet, now_ns, host_unread);
        }
        if !self.adapter_fifo.is_empty() && self.adapter_last_release_ns + self.latency_ns() <= now_ns {
            self.adapter_last_release_ns = now_ns;
            self.move_from_fifo(self.adapter_fifo.len(), now_ns, host_unread);
        }
    }

    fn move_from_fifo(&mut self, n: usize, now_ns: u64, host_unread: usize) {
        let kept = self.admit(n, now_ns, host_unread);
        self.pending.extend(self.adapter_fifo.drain(..kept));
        self.adapter_fifo.drain(..n - kept);
    }

    fn put_in_host_buffer(&mut self, bytes: &[u8], now_ns: u64, host_unread: usize) {
        let kept = self.admit(bytes.len(), now_ns, host_unread);
        self.pending.extend(&bytes[..kept]);
    }

    /// How many of `len` bytes arriving at the host fit its buffer; the rest
    /// are lost (an overrun), counted and logged.
    fn admit(&mut self, len: usize, now_ns: u64, host_unread: usize) -> usize {
        let cap = self.cfg.host_buffer_bytes.max(1);
        let room = cap.saturating_sub(host_unread + self.pending.len());
        let kept = len.min(room);
        let backlog = (host_unread + self.pending.len() + kept) as u64;
        self.stats.max_backlog = self.stats.max_backlog.max(backlog);
        let lost = (len - kept) as u64;
        if lost == 0 {
            self.in_overrun = false;
            return kept;
        }
        self.stats.overrun += lost;
        self.overrun_since_log += lost;
        if !self.in_overrun {
            self.stats.overrun_events += 1;
            self.in_overrun = true;
        }
        if self.last_overrun_log_ns.is_none_or(|t| now_ns >= t + OVERRUN_LOG_NS) {
            tracing::warn!(
                lost_bytes = self.overrun_since_log,
                host_backlog_bytes = backlog,
                host_buffer_bytes = cap,
                "serial overrun: the host left its receive buffer full, bytes lost on the line"
            );
            self.last_overrun_log_ns = Some(now_ns);
            self.overrun_since_log = 0;
        }
        kept
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pty that takes at most `room` bytes, then refuses (`EAGAIN`).
    struct FullPty {
        taken: Vec<u8>,
        room: usize,
    }

    impl Write for FullPty {
        fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
            if self.room == 0 {
                // What serialport's TTYPort returns for a full pty.
                return Err(io::ErrorKind::TimedOut.into());
            }
            let n = buf.len().min(self.room);
            self.room -= n;
            self.taken.extend_from_slice(&buf[..n]);
            Ok(n)
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_refused_write_is_retried_not_lost() {
        let mut line = HostLine::new(HostLineConfig::default());
        let mut pty = FullPty { taken: Vec::new(), room: 10 };
        let bytes: Vec<u8> = (0..100u8).collect();
        line.clock_in(&bytes, 0, 0);
        line.flush(0, &mut pty, 0).unwrap();
        assert_eq!(pty.taken.len(), 10);
        assert_eq!(line.stats().pty_refusals, 1);
        pty.room = 1000;
        line.flush(1_000_000, &mut pty, 0).unwrap();
        assert_eq!(pty.taken, bytes, "every byte arrives, in order");
        assert_eq!(line.stats().overrun, 0);
        assert_eq!(line.stats().delivered, 100);
    }

    #[test]
    fn only_bytes_beyond_the_host_buffer_are_lost() {
        let mut line = HostLine::new(HostLineConfig { host_buffer_bytes: 64, adapter: None });
        let mut pty = FullPty { taken: Vec::new(), room: 0 };
        // The host has 40 bytes unread; 30 more arrive: 24 fit, 6 are an overrun.
        line.clock_in(&[7u8; 30], 0, 40);
        assert_eq!(line.stats().overrun, 6);
        assert_eq!(line.stats().overrun_events, 1);
        line.flush(0, &mut pty, 40).unwrap();
        assert_eq!(line.backlog(), 24);
        // A second lost run is a second episode only after bytes fit again.
        line.clock_in(&[7u8; 5], 1, 40);
        assert_eq!(line.stats().overrun_events, 1);
        pty.room = 100;
        line.flush(2, &mut pty, 0).unwrap();
        line.clock_in(&[1u8; 3], 3, 0);
        line.clock_in(&[1u8; 100], 4, 0);
        assert_eq!(line.stats().overrun_events, 2);
    }

    #[test]
    fn the_adapter_sends_full_packets_at_once_and_a_tail_after_its_latency_timer() {
        let cfg = HostLineConfig { host_buffer_bytes: 4096, adapter: Some(UsbSerialAdapter::FTDI_DEFAULT) };
        let mut line = HostLine::new(cfg);
        let mut pty = FullPty { taken: Vec::new(), room: usize::MAX };
        let ms = 1_000_000;
        line.clock_in(&[1u8; 100], 0, 0);
        line.flush(0, &mut pty, 0).unwrap();
        assert_eq!(pty.taken.len(), 62, "one full packet");
        assert_eq!(line.next_due_ns(0), Some(16 * ms));
        line.flush(15 * ms, &mut pty, 0).unwrap();
        assert_eq!(pty.taken.len(), 62, "the tail waits for the timer");
        line.flush(16 * ms, &mut pty, 0).unwrap();
        assert_eq!(pty.taken.len(), 100);
        assert_eq!(line.next_due_ns(16 * ms), None);
    }
}
