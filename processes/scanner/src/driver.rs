//! The LMS291 serial driver (docs/system.md §1, docs/lms2xx-protocol.md §2, §5).
//!
//! [`Lms291Driver::next_scan`] does one step of the acquisition state
//! machine and returns; [`Lms291Driver::run`] loops it until a stop flag is
//! set, handing every scan to a callback. All recovery lives here, so a
//! process only publishes:
//!
//! - **Initialisation** (as a real LMS291 needs it, §5): open at 9600; find
//!   the device's rate with a status request (9600 first: the power-on
//!   rate; then the configured rate, then the others); `20 4x` to the
//!   configured rate, A0 read at the old rate, host rate switched after it,
//!   status re-read at the new rate; `20 25`; type (`3A`, must be an LMS 2xx);
//!   variant (`3B`) only if the status shows another; configuration (`74`)
//!   and, only if the unit differs, installation mode + read-modify-write of
//!   the block with `77` + `20 25` (the EEPROM has limited write cycles);
//!   finally `20 24` if continuous mode is configured.
//! - **Query cycle** (docs/system.md §1): every `cycle_ms` (40 ms) `30 01` → B0.
//!   When the next request falls due while the last reply is still
//!   arriving but the line has carried it whole (an adapter holding its
//!   tail, a reader woken late: `clock::ArrivalLog`), the request goes out
//!   on time and the tail is read after it; the scanner is idle on its
//!   line then, so the request is no different from one sent later.
//! - **Requests** (§2 recommendation): flush input, send the frame, wait
//!   `ack_timeout_ms` for 0x06 (NAK or silence → resend, `retries` tries),
//!   then the reply with a per-command timeout; unrelated telegrams are
//!   skipped. A reply lost to a CRC error is requested again at once.
//! - **Faults** are counted in [`ScannerCounters`] and logged. A request
//!   that exhausts its tries, or a stream that goes quiet, means a stalled
//!   device: the port is closed and the device re-initialised. Port errors
//!   mean the device is gone: reopen with exponential backoff
//!   (`reconnect_min_ms` … `reconnect_max_ms`) until it is back. The driver
//!   never gives up and never exits.
//! - A telegram that fails framing or CRC never becomes a scan; a B0 that
//!   does not match the configured variant is dropped and counted.
//!
//! Host line speed on a pty: Linux ptys take any speed through termios2
//! (serialport asks for 500000 directly, which works here), but if setting
//! the rate fails on a pty (major 136–143) the driver logs a warning and
//! continues, because a pty does not transmit at a line speed at all; the
//! virtual device still paces its bytes at the rate selected by `20 4x`,
//! and the timestamp model always uses that device rate. On a real serial
//! port a failure to set the rate is an initialisation error.
//!
//! Allocation: the per-scan path (request frame, reads, decoding, B0
//! conversion, timestamps) uses only fixed buffers inside the driver.

use std::io::{self, Read, Write};
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use serialport::{ClearBuffer, SerialPort, TTYPort};
use tilt3d_config::{AcquisitionMode, ScannerConfig, ScannerUnit, Validate, Violations};
use tilt3d_shared_types::{LMS_REVOLUTION_NS, ScanPacket};

use crate::clock::{ArrivalLog, monotonic_ns, scan_span_ns, sleep_until_ns, stamp_scan, transfer_time_ns};
use crate::codec::{
    Baud, CONFIG_BLOCK_BYTES, DEFAULT_LMS_ADDRESS, DEFAULT_PASSWORD, MAX_TELEGRAM_BYTES, MeasuringMode, ModeSwitch,
    ModeSwitchResult, Reply, Request, ScanGeometry, StatusByte, ValueUnit, config_offset, parse_telegram, response,
};
use crate::scan::{ScanError, ScanFormat, fill_scan_packet};
use crate::schedule::QuerySchedule;
use crate::stream::{DecoderEvent, Direction, RejectCause, StreamDecoder};

/// Reply timeout of operating-mode switches (STB: 3 s, §2).
const MODE_SWITCH_TIMEOUT_NS: u64 = 3_000_000_000;
/// Reply timeout of an EEPROM write (STB/GBX: 15 s, §2).
const CONFIG_WRITE_TIMEOUT_NS: u64 = 15_000_000_000;
/// Pause after switching the host rate before the first request at it
/// (STB sleeps 250 ms, MRPT 500 ms; the device answers at once, a short
/// settle keeps re-initialisation under a second).
const BAUD_SETTLE: Duration = Duration::from_millis(20);
/// A request goes out early only this long after the wire has carried the
/// last reply whole: the scanner's transmitter is idle by then for certain.
const EARLY_REQUEST_GUARD_NS: u64 = 1_000_000;
/// Longest single wait inside `next_scan` while idle, so that `run` sees
/// its stop flag promptly.
const IDLE_SLICE_NS: u64 = 100_000_000;

/// Health counters, for heartbeats and logs. All monotonic.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ScannerCounters {
    /// Scans delivered.
    pub scans: u64,
    /// Requests written to the port.
    pub requests: u64,
    /// No 0x06 within `ack_timeout_ms`.
    pub ack_timeouts: u64,
    /// 0x15 received (the device saw a bad CRC in our request).
    pub naks: u64,
    /// Telegrams rejected for a CRC mismatch.
    pub crc_failures: u64,
    /// Telegrams cut short (inter-byte gap) — short telegrams.
    pub short_telegrams: u64,
    /// False STX: wrong address byte or LEN out of range.
    pub false_starts: u64,
    /// No reply telegram within its timeout after the ACK.
    pub reply_timeouts: u64,
    /// Valid telegrams nobody asked for (skipped).
    pub unexpected: u64,
    /// 0x92 or a refusal code in A0/BB/F7.
    pub refused: u64,
    /// CRC-valid B0 that did not match the variant (dropped).
    pub bad_scans: u64,
    /// Requests that exhausted their tries / streams that went quiet.
    pub stalls: u64,
    /// Port errors: the device went away.
    pub device_lost: u64,
    /// Successful initialisations (the first one included).
    pub inits: u64,
    pub init_failures: u64,
    /// Bytes outside any telegram.
    pub noise_bytes: u64,
    /// Query cycles that slipped: a reply ended after the next request was
    /// due (the 40 ms deadline missed at the scanner).
    pub cycle_slips: u64,
    /// Requests sent on time while the last reply's tail was still on its
    /// way to us (its bytes had all left the scanner).
    pub early_requests: u64,
}

impl ScannerCounters {
    /// Every counter with its heartbeat name (at most `HEARTBEAT_COUNTERS`).
    pub fn named(&self) -> [(&'static str, u64); 18] {
        [
            ("scans", self.scans),
            ("requests", self.requests),
            ("ack_timeouts", self.ack_timeouts),
            ("naks", self.naks),
            ("crc_failures", self.crc_failures),
            ("short_telegrams", self.short_telegrams),
            ("false_starts", self.false_starts),
            ("reply_timeouts", self.reply_timeouts),
            ("unexpected", self.unexpected),
            ("refused", self.refused),
            ("bad_scans", self.bad_scans),
            ("stalls", self.stalls),
            ("device_lost", self.device_lost),
            ("inits", self.inits),
            ("init_failures", self.init_failures),
            ("noise_bytes", self.noise_bytes),
            ("cycle_slips", self.cycle_slips),
            ("early_requests", self.early_requests),
        ]
    }
}

/// What went wrong. Every error is already counted and logged when returned.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DriverError {
    #[error("invalid scanner config:\n{0}")]
    Config(String),
    #[error("cannot open {path}: {message}")]
    Open { path: String, message: String },
    #[error("serial port error (device gone?): {0}")]
    Io(String),
    #[error("cannot set host rate {baud}: {message}")]
    HostBaud { baud: u32, message: String },
    #[error("no LMS answered a status request at 9600, 19200, 38400 or 500000 baud")]
    NoResponse,
    #[error("request 0x{command:02X}: no ACK after {tries} tries")]
    AckTimeout { command: u8, tries: u32 },
    #[error("request 0x{command:02X}: NAK after {tries} tries (our telegrams arrive corrupted)")]
    Nak { command: u8, tries: u32 },
    #[error("request 0x{command:02X}: no reply 0x{expected:02X} after {tries} tries")]
    ReplyTimeout { command: u8, expected: u8, tries: u32 },
    #[error("request 0x{command:02X}: reply lost to corruption ({cause:?}) {tries} times")]
    Corrupt { command: u8, cause: RejectCause, tries: u32 },
    #[error("request 0x{command:02X} refused: {reason}")]
    Refused { command: u8, reason: String },
    #[error("reply 0x{command:02X} does not decode: {message}")]
    BadReply { command: u8, message: String },
    #[error("device type {0:?} is not an LMS 2xx")]
    NotAnLms(String),
    #[error("measuring mode 0x{0:02X} does not report distances")]
    UnsupportedMeasuringMode(u8),
    #[error("scan dropped: {0}")]
    BadScan(ScanError),
    #[error("no scan within {timeout_ms} ms: device stalled")]
    Stalled { timeout_ms: u64 },
}

impl DriverError {
    /// Errors after which the port cannot be used any more.
    fn is_port_loss(&self) -> bool {
        matches!(self, DriverError::Io(_))
    }
}

/// What one [`Lms291Driver::next_scan`] call achieved.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScanOutcome {
    /// `out` holds a new scan.
    Scan,
    /// The device was (re-)initialised; scans follow.
    Connected,
    /// Waiting for the next reconnection attempt (backoff).
    Waiting,
}

/// What [`Lms291Driver::run`] hands its callback.
#[derive(Debug)]
pub enum RunEvent<'a> {
    Scan {
        packet: &'a ScanPacket,
        counters: &'a ScannerCounters,
    },
    /// Nothing new (connecting, backoff); a chance for heartbeats.
    Idle {
        counters: &'a ScannerCounters,
    },
    /// A fault, already counted and logged.
    Fault {
        error: &'a DriverError,
        counters: &'a ScannerCounters,
    },
}

/// A request sent during the previous reply's wait ([`Lms291Driver::send_early`]).
#[derive(Debug, Clone, Copy)]
struct EarlyRequest {
    planned_ns: u64,
    sent_ns: u64,
    /// Stream position when it was sent: the device's answer to it comes
    /// after this.
    sent_pos: u64,
}

/// Whether a reply's wait may send the next query-cycle request when due.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum NextRequest {
    /// Not a query-cycle request: nothing follows it on a schedule.
    None,
    /// A scan request of the query cycle: the next one may go out early.
    MaySendEarly,
}

/// What initialisation established.
#[derive(Debug, Clone, Copy)]
struct Session {
    format: ScanFormat,
    baud: Baud,
    streaming: bool,
}

/// One decoder result, copied out of the decoder's buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ev {
    Ack,
    Nak,
    /// A telegram, now in `reply[..len]`, stamped `reply_stamp_ns`.
    Telegram {
        command: u8,
    },
    Rejected(RejectCause),
    Timeout,
}

/// The driver. See the module docs.
pub struct Lms291Driver {
    cfg: ScannerConfig,
    geometry: ScanGeometry,
    target_baud: Baud,
    wanted_unit: ValueUnit,
    port: Option<TTYPort>,
    port_is_pty: bool,
    /// `scanner.low_latency` was refused once and said so.
    low_latency_warned: bool,
    decoder: StreamDecoder,
    rx: [u8; 1024],
    rx_pos: usize,
    rx_len: usize,
    /// When the last read returned.
    rx_stamp_ns: u64,
    /// The reads by stream position, for the wire-time envelope.
    arrivals: ArrivalLog,
    reply: [u8; MAX_TELEGRAM_BYTES],
    reply_len: usize,
    /// When the read that completed `reply` returned.
    reply_stamp_ns: u64,
    /// When `reply`'s last byte left the wire, by the envelope (the
    /// timestamp model's `t_last_byte`).
    reply_wire_end_ns: u64,
    session: Option<Session>,
    /// The rate both ends are at now (what the timestamp model uses).
    line_baud: Baud,
    counters: ScannerCounters,
    seq: u64,
    next_attempt_ns: u64,
    backoff_ms: u32,
    /// The query cycle, phase-locked to the mirror (`schedule`).
    schedule: QuerySchedule,
    /// When the last request frame went out (its reply's `reply_wait_us`).
    request_sent_ns: u64,
    /// When the query schedule wanted that request out.
    request_planned_ns: u64,
    /// The next request, already sent while the last reply's tail arrived.
    early_request: Option<EarlyRequest>,
}

impl Lms291Driver {
    /// A driver for `cfg` that has not touched the port yet; the first
    /// [`Self::next_scan`] connects.
    pub fn new(cfg: ScannerConfig) -> Result<Self, DriverError> {
        let mut v = Violations::default();
        v.section("scanner", |v| cfg.validate(v));
        v.into_result("scanner config").map_err(|e| DriverError::Config(e.to_string()))?;
        let geometry = ScanGeometry::from_degrees(cfg.field_of_view_deg, cfg.resolution_deg).ok_or_else(|| {
            DriverError::Config(format!("{}°/{}° is not an LMS variant", cfg.field_of_view_deg, cfg.resolution_deg))
        })?;
        let target_baud = Baud::from_bits_per_second(cfg.baud)
            .ok_or_else(|| DriverError::Config(format!("baud {} is not an LMS rate", cfg.baud)))?;
        let wanted_unit = match cfg.unit {
            ScannerUnit::Cm => ValueUnit::Cm,
            ScannerUnit::Mm => ValueUnit::Mm,
        };
        let backoff_ms = cfg.reconnect_min_ms;
        let schedule = query_schedule(&cfg, geometry, target_baud);
        Ok(Self {
            cfg,
            geometry,
            target_baud,
            wanted_unit,
            port: None,
            port_is_pty: false,
            low_latency_warned: false,
            decoder: StreamDecoder::new(Direction::FromDevice),
            rx: [0; 1024],
            rx_pos: 0,
            rx_len: 0,
            rx_stamp_ns: 0,
            arrivals: ArrivalLog::default(),
            reply: [0; MAX_TELEGRAM_BYTES],
            reply_len: 0,
            reply_stamp_ns: 0,
            reply_wire_end_ns: 0,
            session: None,
            line_baud: Baud::B9600,
            counters: ScannerCounters::default(),
            seq: 0,
            next_attempt_ns: 0,
            backoff_ms,
            schedule,
            request_sent_ns: 0,
            request_planned_ns: 0,
            early_request: None,
        })
    }

    /// [`Self::new`] plus the first initialisation, which must succeed.
    pub fn open(cfg: ScannerConfig) -> Result<Self, DriverError> {
        let mut d = Self::new(cfg)?;
        d.connect()?;
        Ok(d)
    }

    pub fn counters(&self) -> &ScannerCounters {
        &self.counters
    }

    pub fn config(&self) -> &ScannerConfig {
        &self.cfg
    }

    /// Whether the device is initialised and scanning.
    pub fn is_connected(&self) -> bool {
        self.session.is_some()
    }

    /// The rate the link runs at now.
    pub fn line_baud(&self) -> Baud {
        self.line_baud
    }

    /// One step: connect if needed (respecting the backoff), else acquire
    /// one scan into `out`. Blocks at most about one query cycle, one reply
    /// timeout or [`IDLE_SLICE_NS`].
    pub fn next_scan(&mut self, out: &mut ScanPacket) -> Result<ScanOutcome, DriverError> {
        let Some(session) = self.session else {
            let now = monotonic_ns();
            if now < self.next_attempt_ns {
                sleep_until_ns(self.next_attempt_ns.min(now + IDLE_SLICE_NS));
                return Ok(ScanOutcome::Waiting);
            }
            return self.connect().map(|_| ScanOutcome::Connected);
        };
        let result = if session.streaming { self.streamed_scan(session) } else { self.queried_scan(session) };
        match result {
            Ok(()) => {}
            Err(e) => {
                self.fault(&e);
                return Err(e);
            }
        }
        let Some(Reply::Scan(scan)) =
            parse_telegram(&self.reply[..self.reply_len]).ok().and_then(|t| Reply::decode(&t).ok())
        else {
            let e = DriverError::BadReply { command: response::SCAN, message: "B0 does not decode".into() };
            self.counters.bad_scans += 1;
            tracing::warn!(error = %e, "scan dropped");
            return Err(e);
        };
        if let Err(e) = fill_scan_packet(&scan, &session.format, out) {
            self.counters.bad_scans += 1;
            tracing::warn!(error = %e, "scan dropped");
            return Err(DriverError::BadScan(e));
        }
        if !StatusByte(scan.status()).is_healthy() {
            tracing::debug!(status = scan.status(), "LMS reports a degraded status");
        }
        stamp_scan(
            out,
            self.reply_stamp_ns,
            self.reply_wire_end_ns,
            self.reply_len,
            session.baud.bits_per_second(),
            u64::from(self.cfg.response_latency_us) * 1000,
        );
        if !session.streaming {
            out.reply_wait_us = u32::try_from(self.reply_stamp_ns.saturating_sub(self.request_sent_ns) / 1000)
                .unwrap_or(u32::MAX)
                .max(1);
            self.schedule.completed(out.last_beam_stamp_ns, self.request_sent_ns, monotonic_ns());
            if self.schedule.slips() > self.counters.cycle_slips {
                // Which side was late: the request (host) or the reply (mirror, wire).
                tracing::warn!(
                    request_late_us = self.request_sent_ns.saturating_sub(self.request_planned_ns) / 1000,
                    reply_wait_us = out.reply_wait_us,
                    "query cycle slipped: the reply ended after the next request was due"
                );
            }
            self.counters.cycle_slips = self.schedule.slips();
        }
        self.seq += 1;
        out.seq = self.seq;
        out.publish_stamp_ns = 0;
        self.counters.scans += 1;
        Ok(ScanOutcome::Scan)
    }

    /// Loops [`Self::next_scan`] until `stop` is set, then returns the
    /// device to on-request mode at 9600 baud.
    pub fn run(&mut self, stop: &AtomicBool, mut on_event: impl FnMut(RunEvent<'_>)) {
        let mut packet = ScanPacket::zeroed();
        while !stop.load(Ordering::Relaxed) {
            match self.next_scan(&mut packet) {
                Ok(ScanOutcome::Scan) => on_event(RunEvent::Scan { packet: &packet, counters: &self.counters }),
                Ok(_) => on_event(RunEvent::Idle { counters: &self.counters }),
                Err(e) => on_event(RunEvent::Fault { error: &e, counters: &self.counters }),
            }
        }
        self.shutdown();
    }

    /// Best effort: stop streaming, back to 9600 (what the next start
    /// expects, STB `Uninitialize`), close the port.
    pub fn shutdown(&mut self) {
        if self.session.take().is_some() && self.port.is_some() {
            let quick = 500_000_000;
            let _ = self.transact(&Request::SwitchMode(ModeSwitch::OnRequest), quick, 1);
            if self.line_baud != Baud::B9600
                && self.transact(&Request::SwitchMode(ModeSwitch::Baud(Baud::B9600)), quick, 1).is_ok()
            {
                let _ = self.set_host_rate(Baud::B9600);
            }
            tracing::info!(counters = ?self.counters, "LMS291 driver stopped");
        }
        self.port = None;
    }

    // ------------------------------------------------------------ faults

    /// Books an acquisition fault: port loss and stalls end the session.
    fn fault(&mut self, e: &DriverError) {
        if e.is_port_loss() {
            self.counters.device_lost += 1;
            tracing::warn!(error = %e, "LMS291 lost; reconnecting");
            self.drop_session(self.cfg.reconnect_min_ms);
        } else if matches!(
            e,
            DriverError::AckTimeout { .. }
                | DriverError::ReplyTimeout { .. }
                | DriverError::Nak { .. }
                | DriverError::Corrupt { .. }
                | DriverError::Stalled { .. }
        ) {
            self.counters.stalls += 1;
            tracing::warn!(error = %e, "LMS291 stalled; re-initialising");
            self.drop_session(0);
        } else {
            tracing::warn!(error = %e, "LMS291 fault");
        }
    }

    fn drop_session(&mut self, delay_ms: u32) {
        self.session = None;
        self.port = None;
        self.forget_input();
        self.next_attempt_ns = monotonic_ns() + u64::from(delay_ms) * 1_000_000;
    }

    // ------------------------------------------------------------ initialisation

    fn connect(&mut self) -> Result<(), DriverError> {
        match self.initialize() {
            Ok(s) => {
                self.session = Some(s);
                self.counters.inits += 1;
                self.backoff_ms = self.cfg.reconnect_min_ms;
                self.schedule = query_schedule(&self.cfg, s.format.geometry, s.baud);
                tracing::info!(
                    device = %self.cfg.device.display(),
                    baud = s.baud.bits_per_second(),
                    fov_deg = s.format.geometry.field_of_view_deg(),
                    resolution_cdeg = s.format.geometry.resolution_cdeg(),
                    measuring_mode = s.format.measuring_mode.0,
                    streaming = s.streaming,
                    "LMS291 initialised"
                );
                Ok(())
            }
            Err(e) => {
                self.counters.init_failures += 1;
                if self.port.is_some() && e.is_port_loss() {
                    self.counters.device_lost += 1;
                }
                tracing::warn!(error = %e, retry_in_ms = self.backoff_ms, "LMS291 initialisation failed");
                self.drop_session(self.backoff_ms);
                self.backoff_ms = self.backoff_ms.saturating_mul(2).min(self.cfg.reconnect_max_ms);
                Err(e)
            }
        }
    }

    fn initialize(&mut self) -> Result<Session, DriverError> {
        let path = self.cfg.device.display().to_string();
        let port = serialport::new(&path, Baud::B9600.bits_per_second())
            .timeout(Duration::from_millis(10))
            .open_native()
            .map_err(|e| DriverError::Open { path: path.clone(), message: e.to_string() })?;
        self.port_is_pty = is_pty(&port);
        if self.cfg.low_latency
            && let Err(e) = crate::low_latency::set_low_latency(port.as_raw_fd(), true)
            && !self.low_latency_warned
        {
            self.low_latency_warned = true;
            tracing::warn!(
                device = %path,
                error = %e,
                "scanner.low_latency: this port has no low-latency setting (a pty, or an adapter without it); \
                 replies may reach the driver up to the adapter's latency timer late"
            );
        }
        self.port = Some(port);
        self.line_baud = Baud::B9600;
        self.forget_input();

        // 1. Find the device: power-on rate first, then the configured one, then the rest.
        let order = [Baud::B9600, self.target_baud, Baud::B38400, Baud::B19200, Baud::B500000];
        let mut found = None;
        for i in 0..order.len() {
            let b = order[i];
            if order[..i].contains(&b) {
                continue;
            }
            self.set_host_rate(b)?;
            match self.transact(&Request::Status, self.reply_timeout_ns(160), if i == 0 { 2 } else { 1 }) {
                Ok(()) => {
                    found = Some(b);
                    break;
                }
                Err(e) if e.is_port_loss() => return Err(e),
                Err(e) => tracing::debug!(baud = b.bits_per_second(), error = %e, "no LMS at this rate"),
            }
        }
        let Some(found) = found else { return Err(DriverError::NoResponse) };
        let mut status_variant = self.status_variant()?;

        // 2. Switch to the configured rate: A0 at the old rate, then the host (§3.1).
        if found != self.target_baud {
            self.transact(
                &Request::SwitchMode(ModeSwitch::Baud(self.target_baud)),
                self.reply_timeout_ns(9),
                self.cfg.retries,
            )?;
            self.expect_mode_switched(ModeSwitch::Baud(self.target_baud))?;
            self.set_host_rate(self.target_baud)?;
            std::thread::sleep(BAUD_SETTLE);
            // Confirm at the new rate (MRPT checks the status after a change).
            self.transact(&Request::Status, self.reply_timeout_ns(160), self.cfg.retries)?;
            status_variant = self.status_variant()?;
        }

        // 3. Values on request (also stops a stream left running).
        self.switch_mode(ModeSwitch::OnRequest)?;

        // 4. An LMS 2xx?
        self.transact(&Request::Type, self.reply_timeout_ns(30), self.cfg.retries)?;
        let type_string = match self.decoded_reply()? {
            Reply::Type { type_string, .. } => String::from_utf8_lossy(type_string).trim().to_string(),
            other => return Err(wrong_reply(&other)),
        };
        if !type_string.contains("LMS2") {
            return Err(DriverError::NotAnLms(type_string));
        }
        if !type_string.contains("LMS291") {
            tracing::warn!(type_string, "not an LMS291; continuing as an LMS 2xx");
        }

        // 5. Variant, only if it differs (it is not stored, §3.5).
        if status_variant != Some(self.geometry) {
            let want = self.geometry.variant();
            self.transact(&Request::SetVariant(want), self.reply_timeout_ns(13), self.cfg.retries)?;
            match self.decoded_reply()? {
                Reply::Variant { accepted: true, variant, .. } if variant == want => {}
                Reply::Variant { variant, .. } => {
                    return Err(self.refused(0x3B, &format!("asked {want:?}, LMS is at {variant:?}")));
                }
                other => return Err(wrong_reply(&other)),
            }
        }

        // 6. Configuration: measuring mode, and the unit by read-modify-write (§3.6).
        self.transact(&Request::ReadConfig, self.reply_timeout_ns(42), self.cfg.retries)?;
        let (mut block, block_len, measuring_mode, unit) = match self.decoded_reply()? {
            Reply::Config { block, .. } => {
                let mut b = [0u8; CONFIG_BLOCK_BYTES];
                let n = block.bytes().len().min(CONFIG_BLOCK_BYTES);
                b[..n].copy_from_slice(&block.bytes()[..n]);
                (b, block.bytes().len(), block.measuring_mode(), block.unit())
            }
            other => return Err(wrong_reply(&other)),
        };
        if measuring_mode == MeasuringMode(0x3F) || !measuring_mode.is_known() {
            return Err(DriverError::UnsupportedMeasuringMode(measuring_mode.0));
        }
        if unit != self.wanted_unit {
            if block_len != CONFIG_BLOCK_BYTES {
                return Err(DriverError::BadReply {
                    command: response::CONFIG,
                    message: format!("{block_len}-byte configuration; cannot write it back as 34 bytes"),
                });
            }
            self.switch_mode(ModeSwitch::Installation(DEFAULT_PASSWORD))?;
            block[config_offset::UNIT] = self.wanted_unit.config_code();
            self.transact(&Request::WriteConfig(&block), CONFIG_WRITE_TIMEOUT_NS, self.cfg.retries)?;
            match self.decoded_reply()? {
                Reply::ConfigWritten { accepted: true, block: now, .. } if now.bytes() == block => {}
                Reply::ConfigWritten { accepted, .. } => {
                    return Err(self.refused(0x77, &format!("accepted = {accepted}, block not as written")));
                }
                other => return Err(wrong_reply(&other)),
            }
            self.switch_mode(ModeSwitch::OnRequest)?;
            tracing::info!(from = ?unit, to = ?self.wanted_unit, "LMS291 unit changed (EEPROM written)");
        }

        // 7. Acquisition mode.
        let streaming = self.cfg.mode == AcquisitionMode::Continuous;
        if streaming {
            self.switch_mode(ModeSwitch::StreamAll)?;
        }
        Ok(Session {
            format: ScanFormat { geometry: self.geometry, measuring_mode },
            baud: self.target_baud,
            streaming,
        })
    }

    /// The variant in the B1 reply held in `reply`.
    fn status_variant(&mut self) -> Result<Option<ScanGeometry>, DriverError> {
        match self.decoded_reply()? {
            Reply::Status(s) => {
                tracing::debug!(
                    software = %String::from_utf8_lossy(s.software_version()),
                    mode = s.operating_mode(),
                    baud_code = s.baud_code(),
                    "LMS status"
                );
                Ok(s.variant().geometry())
            }
            other => Err(wrong_reply(&other)),
        }
    }

    fn switch_mode(&mut self, m: ModeSwitch<'_>) -> Result<(), DriverError> {
        self.transact(&Request::SwitchMode(m), MODE_SWITCH_TIMEOUT_NS, self.cfg.retries)?;
        self.expect_mode_switched(m)
    }

    fn expect_mode_switched(&mut self, m: ModeSwitch<'_>) -> Result<(), DriverError> {
        match self.decoded_reply()? {
            Reply::ModeSwitched { result: ModeSwitchResult::Accepted, .. } => Ok(()),
            Reply::ModeSwitched { result, .. } => Err(self.refused(0x20, &format!("{m:?} answered {result:?}"))),
            other => Err(wrong_reply(&other)),
        }
    }

    /// Decodes the reply telegram in `reply` (the command was checked by `transact`).
    fn decoded_reply(&self) -> Result<Reply<'_>, DriverError> {
        let bytes = &self.reply[..self.reply_len];
        let t = parse_telegram(bytes).map_err(|e| DriverError::BadReply {
            command: bytes.get(4).copied().unwrap_or(0),
            message: e.to_string(),
        })?;
        Reply::decode(&t).map_err(|e| DriverError::BadReply { command: t.command(), message: e.to_string() })
    }

    fn set_host_rate(&mut self, b: Baud) -> Result<(), DriverError> {
        let Some(port) = self.port.as_mut() else { return Err(DriverError::Io("port closed".into())) };
        match port.set_baud_rate(b.bits_per_second()) {
            Ok(()) => {}
            Err(e) if self.port_is_pty => {
                // A pty has no line speed; the device side still paces at `b`.
                tracing::warn!(baud = b.bits_per_second(), error = %e, "pty refuses the rate; continuing (no line speed on a pty)");
            }
            Err(e) => return Err(DriverError::HostBaud { baud: b.bits_per_second(), message: e.to_string() }),
        }
        self.line_baud = b;
        Ok(())
    }

    /// Reply timeout for a reply of `bytes` bytes at the current rate: the
    /// configured default, stretched when the transfer itself takes longer.
    fn reply_timeout_ns(&self, bytes: usize) -> u64 {
        let cfg = u64::from(self.cfg.reply_timeout_ms) * 1_000_000;
        cfg.max(2 * transfer_time_ns(bytes, self.line_baud.bits_per_second()) + 100_000_000)
    }

    // ------------------------------------------------------------ acquisition

    fn queried_scan(&mut self, session: Session) -> Result<(), DriverError> {
        // Fixed rate, phase-locked to the mirror; after a reply that overran
        // the cycle, the next request goes out at once (no burst to catch up).
        if self.early_request.is_none() {
            let planned = self.schedule.request_at(monotonic_ns());
            sleep_until_ns(planned);
            // The cycle's grid is the plan, not the write: oversleeping must not
            // stretch the 40 ms.
            self.schedule.sent(planned);
            self.request_planned_ns = planned;
        }
        let g = session.format.geometry;
        // Worst case: a full scan period until the next scan completes, then its transfer.
        let b0_bytes = 2 * g.value_count() + 9;
        let timeout = u64::from(self.cfg.reply_timeout_ms) * 1_000_000
            + scan_span_ns(g)
            + transfer_time_ns(b0_bytes, session.baud.bits_per_second());
        self.transact_then(&Request::RequestScan, timeout, self.cfg.retries, NextRequest::MaySendEarly)
    }

    fn streamed_scan(&mut self, session: Session) -> Result<(), DriverError> {
        let g = session.format.geometry;
        let b0_bytes = 2 * g.value_count() + 9;
        let period = 2 * scan_span_ns(g) + transfer_time_ns(b0_bytes, session.baud.bits_per_second());
        let timeout = (u64::from(self.cfg.reply_timeout_ms) * 1_000_000).max(3 * period);
        let deadline = monotonic_ns() + timeout;
        self.decoder.set_ack_wanted(false);
        loop {
            match self.next_event(deadline)? {
                Ev::Telegram { command: response::SCAN } => return Ok(()),
                Ev::Telegram { .. } => self.counters.unexpected += 1,
                Ev::Rejected(_) | Ev::Ack | Ev::Nak => {}
                Ev::Timeout => return Err(DriverError::Stalled { timeout_ms: timeout / 1_000_000 }),
            }
        }
    }

    /// Sends `req` and waits for its reply, which is left in `reply`.
    ///
    /// Silent failures (no ACK, no reply, NAK) use up `tries`; a reply lost
    /// to corruption is re-requested at once and may use up `2 · tries`, as
    /// it proves the device is alive.
    fn transact(&mut self, req: &Request<'_>, reply_timeout_ns: u64, tries: u32) -> Result<(), DriverError> {
        self.transact_then(req, reply_timeout_ns, tries, NextRequest::None)
    }

    /// [`Self::transact`]; with [`NextRequest::MaySendEarly`] the reply's
    /// wait also sends the next request of the query cycle when it falls due
    /// ([`Self::send_early`]), and a request sent so by the last call is
    /// taken as this one's first try.
    fn transact_then(
        &mut self,
        req: &Request<'_>,
        reply_timeout_ns: u64,
        tries: u32,
        next: NextRequest,
    ) -> Result<(), DriverError> {
        let frame = req
            .frame(DEFAULT_LMS_ADDRESS)
            .map_err(|e| DriverError::BadReply { command: req.command(), message: e.to_string() })?;
        let command = req.command();
        let expected = req.expected_response();
        let ack_timeout = u64::from(self.cfg.ack_timeout_ms) * 1_000_000;
        let mut silent = 0;
        let mut garbled = 0;
        let mut last: Option<DriverError> = None;
        let mut already_sent = self.early_request.take().filter(|_| next == NextRequest::MaySendEarly);
        while silent < tries && garbled < 2 * tries {
            if let Some(early) = already_sent.take() {
                // Sent while the last reply's tail arrived: what follows that
                // tail (this request's ACK) is kept.
                self.request_planned_ns = early.planned_ns;
                self.request_sent_ns = early.sent_ns;
            } else {
                // Stale bytes belong to nobody (STB flushes before each send).
                if let Some(p) = self.port.as_mut() {
                    let _ = p.clear(ClearBuffer::Input);
                }
                self.forget_input();
                self.write(frame.as_bytes())?;
                self.request_sent_ns = monotonic_ns();
                self.counters.requests += 1;
            }

            // ACK phase.
            self.decoder.set_ack_wanted(true);
            let mut deadline = monotonic_ns() + ack_timeout;
            let mut acked = false;
            let mut retry = false;
            while !acked && !retry {
                match self.next_event(deadline)? {
                    Ev::Ack => acked = true,
                    Ev::Nak => {
                        self.counters.naks += 1;
                        tracing::debug!(command, "NAK");
                        last = Some(DriverError::Nak { command, tries });
                        silent += 1;
                        retry = true;
                    }
                    Ev::Telegram { command: c } if c == expected => {
                        // sicktoolbox-style devices may omit the ACK (§7).
                        self.decoder.set_ack_wanted(false);
                        return Ok(());
                    }
                    Ev::Telegram { command: response::INCORRECT_COMMAND } => {
                        return Err(self.refused(command, "92 incorrect command"));
                    }
                    Ev::Telegram { .. } => {
                        // The device is busy sending something else (a stream): wait on.
                        self.counters.unexpected += 1;
                        deadline = monotonic_ns() + ack_timeout;
                    }
                    Ev::Rejected(_) => {}
                    Ev::Timeout => {
                        self.counters.ack_timeouts += 1;
                        tracing::debug!(command, "ACK timeout");
                        last = Some(DriverError::AckTimeout { command, tries });
                        silent += 1;
                        retry = true;
                    }
                }
            }
            self.decoder.set_ack_wanted(false);
            if retry {
                continue;
            }

            // Reply phase.
            let deadline = monotonic_ns() + reply_timeout_ns;
            let mut early_at = match next {
                NextRequest::MaySendEarly => self.schedule.next_request_ns(),
                NextRequest::None => None,
            };
            loop {
                match self.next_event(early_at.map_or(deadline, |t| t.min(deadline)))? {
                    Ev::Timeout if monotonic_ns() < deadline => {
                        early_at = self.send_early(frame.as_bytes(), expected)?;
                    }
                    Ev::Telegram { command: c } if c == expected => return Ok(()),
                    Ev::Telegram { command: response::INCORRECT_COMMAND } => {
                        return Err(self.refused(command, "92 incorrect command"));
                    }
                    Ev::Telegram { .. } => self.counters.unexpected += 1,
                    Ev::Ack | Ev::Nak => {}
                    Ev::Rejected(cause @ (RejectCause::BadCrc | RejectCause::Truncated)) => {
                        tracing::debug!(command, ?cause, "reply lost; asking again");
                        last = Some(DriverError::Corrupt { command, cause, tries: garbled + 1 });
                        garbled += 1;
                        // A request sent early is the new try: its ACK and
                        // reply follow in the stream after it. What came
                        // before is the lost reply's (its data may hold 06
                        // or 15 bytes): only the newer bytes are searched again.
                        already_sent = self.early_request.take();
                        if let Some(early) = already_sent {
                            let newer = self.decoded_position().saturating_sub(early.sent_pos);
                            self.decoder.keep_last(newer as usize);
                        }
                        break;
                    }
                    Ev::Rejected(_) => {}
                    Ev::Timeout => {
                        self.early_request = None;
                        self.counters.reply_timeouts += 1;
                        tracing::debug!(command, "reply timeout");
                        last = Some(DriverError::ReplyTimeout { command, expected, tries });
                        silent += 1;
                        break;
                    }
                }
            }
        }
        Err(last.unwrap_or(DriverError::AckTimeout { command, tries }))
    }

    /// The next query-cycle request is due while `expected` is still
    /// arriving: sends it (`frame`) if the wire has carried that reply whole
    /// by the envelope (`clock::ArrivalLog`), so that a tail an adapter
    /// holds, or a read woken late, does not push the cycle back. Returns
    /// when to look again, `None` when the reply's wait should just go on:
    /// the request went out, or nothing of the reply has arrived (the
    /// scanner may still be sending it, or not have begun).
    fn send_early(&mut self, frame: &[u8], expected: u8) -> Result<Option<u64>, DriverError> {
        if self.early_request.is_some() {
            return Ok(None);
        }
        let Some(planned) = self.schedule.next_request_ns() else { return Ok(None) };
        let now = monotonic_ns();
        if now < planned {
            return Ok(Some(planned));
        }
        let Some(p) = self.decoder.partial_telegram().filter(|p| p.command == expected) else { return Ok(None) };
        let end = (self.decoded_position() - p.held as u64) + p.declared as u64;
        let Some(wire_end) = self.arrivals.wire_end_ns(end, p.declared, self.line_baud.bits_per_second()) else {
            return Ok(None);
        };
        let free_at = wire_end + EARLY_REQUEST_GUARD_NS;
        if now < free_at {
            return Ok(Some(free_at));
        }
        self.write(frame)?;
        let sent_ns = monotonic_ns();
        self.schedule.sent(planned);
        let sent_pos = self.decoded_position();
        self.early_request = Some(EarlyRequest { planned_ns: planned, sent_ns, sent_pos });
        self.counters.requests += 1;
        self.counters.early_requests += 1;
        Ok(None)
    }

    /// Stream position of the next byte the decoder has not taken: bytes
    /// read, less those of the last read still in `rx`.
    fn decoded_position(&self) -> u64 {
        self.arrivals.position() - (self.rx_len - self.rx_pos) as u64
    }

    /// Forgets every received byte not yet decoded (the port was flushed,
    /// reopened or closed), and a request sent early with them.
    fn forget_input(&mut self) {
        self.decoder.reset();
        self.rx_pos = 0;
        self.rx_len = 0;
        self.arrivals.forget();
        self.early_request = None;
    }

    fn refused(&mut self, command: u8, reason: &str) -> DriverError {
        self.counters.refused += 1;
        DriverError::Refused { command, reason: reason.to_string() }
    }

    fn write(&mut self, bytes: &[u8]) -> Result<(), DriverError> {
        let Some(port) = self.port.as_mut() else { return Err(DriverError::Io("port closed".into())) };
        let _ = port.set_timeout(Duration::from_millis(100));
        port.write_all(bytes).map_err(|e| DriverError::Io(e.to_string()))?;
        Ok(())
    }

    /// The next decoder event before `deadline_ns`. A telegram is copied to
    /// `reply` with the arrival time of the read that completed it.
    fn next_event(&mut self, deadline_ns: u64) -> Result<Ev, DriverError> {
        // The gap that ends a partial telegram (STB: 35 ms, §2), plus 20 byte times.
        let gap = u64::from(self.cfg.inter_byte_timeout_ms) * 1_000_000
            + transfer_time_ns(20, self.line_baud.bits_per_second());
        loop {
            // Decode what is buffered.
            let mut input: &[u8] = &self.rx[self.rx_pos..self.rx_len];
            let before = input.len();
            let ev = self.decoder.decode(&mut input);
            let consumed = before - input.len();
            let out = match ev {
                None => None,
                Some(DecoderEvent::Ack) => Some(Ev::Ack),
                Some(DecoderEvent::Nak) => Some(Ev::Nak),
                Some(DecoderEvent::Telegram(t)) => {
                    let b = t.bytes();
                    self.reply[..b.len()].copy_from_slice(b);
                    self.reply_len = b.len();
                    Some(Ev::Telegram { command: b[4] })
                }
                Some(DecoderEvent::Rejected(c)) => Some(Ev::Rejected(c)),
            };
            self.rx_pos += consumed;
            let stats = *self.decoder.stats();
            self.counters.crc_failures = stats.bad_crc;
            self.counters.short_telegrams = stats.truncated;
            self.counters.false_starts = stats.bad_address + stats.bad_length;
            self.counters.noise_bytes = stats.noise_bytes;
            if let Some(ev) = out {
                if matches!(ev, Ev::Telegram { .. }) {
                    self.reply_stamp_ns = self.rx_stamp_ns;
                    // The telegram ends where the decoder stopped taking bytes.
                    let end = self.decoded_position();
                    self.reply_wire_end_ns = self
                        .arrivals
                        .wire_end_ns(end, self.reply_len, self.line_baud.bits_per_second())
                        .map_or(self.rx_stamp_ns, |t| t.min(self.rx_stamp_ns));
                }
                return Ok(ev);
            }
            // Need more bytes.
            let now = monotonic_ns();
            if now >= deadline_ns {
                return Ok(Ev::Timeout);
            }
            let partial = self.decoder.has_partial();
            let wait = if partial { (deadline_ns - now).min(gap) } else { deadline_ns - now };
            let Some(port) = self.port.as_mut() else { return Err(DriverError::Io("port closed".into())) };
            // Wait with poll(2) first: serialport's own timed read builds an
            // `io::Error` with a message (an allocation) each time it times
            // out, and waiting out a timeout is routine here (hot path: no
            // allocation per scan).
            match wait_readable(port, wait) {
                Ok(true) => {}
                Ok(false) => {
                    if partial && wait == gap {
                        // The telegram stopped arriving: it was cut short.
                        if let Some(c) = self.decoder.abort_partial() {
                            self.counters.short_telegrams = self.decoder.stats().truncated;
                            return Ok(Ev::Rejected(c));
                        }
                    }
                    continue;
                }
                // Hang-up or error: the read below reports it.
                Err(()) => {}
            }
            let _ = port.set_timeout(Duration::from_millis(1));
            match port.read(&mut self.rx) {
                Ok(0) => return Err(DriverError::Io("end of file on the serial port".into())),
                Ok(n) => {
                    self.rx_stamp_ns = monotonic_ns();
                    self.arrivals.record(n, self.rx_stamp_ns);
                    self.rx_pos = 0;
                    self.rx_len = n;
                }
                Err(e) if e.kind() == io::ErrorKind::TimedOut => {
                    if partial && wait == gap {
                        // The telegram stopped arriving: it was cut short.
                        if let Some(c) = self.decoder.abort_partial() {
                            self.counters.short_telegrams = self.decoder.stats().truncated;
                            return Ok(Ev::Rejected(c));
                        }
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(DriverError::Io(e.to_string())),
            }
        }
    }
}

/// The query cycle of `cfg` against scans of `g`, which complete every
/// `interlace` mirror revolutions (docs/lms2xx-protocol.md §4.4) and reach the
/// host after the response latency and their transfer at `baud`.
fn query_schedule(cfg: &ScannerConfig, g: ScanGeometry, baud: Baud) -> QuerySchedule {
    let b0_bytes = 2 * g.value_count() + 9;
    let tail = u64::from(cfg.response_latency_us) * 1000 + transfer_time_ns(b0_bytes, baud.bits_per_second());
    QuerySchedule::new(u64::from(cfg.cycle_ms) * 1_000_000, u64::from(g.interlace()) * LMS_REVOLUTION_NS, tail)
}

/// A reply of another kind than the request's (`transact` matched the
/// response code, so this only guards against decoder/codec disagreement).
fn wrong_reply(r: &Reply<'_>) -> DriverError {
    DriverError::BadReply { command: r.command(), message: "reply of an unexpected kind".into() }
}

/// Whether `port` has bytes to read within `wait_ns`: `Ok(false)` on a
/// timeout (or a signal), `Err(())` on a hang-up or error, which the next
/// read reports with its cause.
fn wait_readable(port: &TTYPort, wait_ns: u64) -> Result<bool, ()> {
    use nix::poll::{PollFd, PollFlags, ppoll};
    use std::os::fd::BorrowedFd;
    // SAFETY: the fd belongs to `port`, which outlives this call.
    let fd = unsafe { BorrowedFd::borrow_raw(port.as_raw_fd()) };
    let mut fds = [PollFd::new(fd, PollFlags::POLLIN)];
    let timeout = nix::sys::time::TimeSpec::from_duration(Duration::from_nanos(wait_ns));
    match ppoll(&mut fds, Some(timeout), None) {
        Ok(0) | Err(nix::errno::Errno::EINTR) => Ok(false),
        Ok(_) => match fds[0].revents() {
            Some(r) if r.contains(PollFlags::POLLIN) => Ok(true),
            _ => Err(()),
        },
        Err(_) => Err(()),
    }
}

/// Whether the port is a Unix98 pty slave (character major 136–143).
fn is_pty(port: &TTYPort) -> bool {
    nix::sys::stat::fstat(port.as_raw_fd())
        .map(|st| (136..=143).contains(&nix::sys::stat::major(st.st_rdev)))
        .unwrap_or(false)
}
