//! Virtual SICK LMS291 on a pseudo-terminal (docs/lms2xx-protocol.md).
//!
//! [`VirtualLms291::start`] opens a pty pair, symlinks the slave at the
//! path the user gave and runs the device on its own thread. It behaves as
//! the protocol document describes a real LMS291, not as our driver happens
//! to use it:
//!
//! - power-on at 9600 baud, operating mode 0x25 (values on request),
//!   variant 180°/0.5°, the unprompted 0x90 power-on telegram (§1.3, §3.5);
//! - a lone 0x06 before the reply to every request with a good CRC, a lone
//!   0x15 and nothing else for a bad CRC; 0x92 for an unknown or malformed
//!   command; status byte 0x10 in every reply (§1.4, §2);
//! - `20 4x` switches the rate after A0 has gone out at the old one (§3.1),
//!   and every byte the device sends is paced at the selected rate (8N1,
//!   10 bits per byte) so transfer times are real. If the host's tty is set
//!   to a different speed (read from the slave's termios), bytes in both
//!   directions are garbled, as on a real line ([`VirtualLmsConfig::enforce_line_speed`]);
//! - `20 00 <password>` installation mode, `77` EEPROM write (kept across
//!   power cycles), `74` read, `3B` variant, `31` status, `3A` type, `32`
//!   errors, `10` reset (91, restart, 90 at 9600);
//! - the mirror turns at 75 Hz from power-on; a complete scan takes
//!   `interlace` revolutions (§4.4). `30 01` is answered with the scan that
//!   completes next after the request; `20 24` streams every complete scan
//!   while the line is free and skips the ones that find it busy.
//!
//! Ranges come from a [`RangeSource`]; [`TestPattern`] is a fixed one.
//! Faults are injected through [`Lms291Handle`]: corrupted, dropped and
//! garbage bytes, CRC corruption of telegrams, stalls, disappearing and
//! reappearing. [`encode_measured_scan`] is the pure B0 encoder used here
//! and by the offline simulator.
//!
//! Not emulated (answered with 0x92): the other streaming modes (0x26–0x2E,
//! 0x50), `30` sub-modes other than 01, 0x35, 0x66 and the field/contour
//! commands.

use std::collections::VecDeque;
use std::io::{self, Read};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serialport::{SerialPort, TTYPort};
use tilt3d_scanner::clock::{monotonic_ns, scan_span_ns, transfer_time_ns};
use tilt3d_scanner::codec::{
    Baud, CONFIG_BLOCK_BYTES, ConfigView, DEFAULT_LMS_ADDRESS, DEFAULT_PASSWORD, EncodeError, HEALTHY_STATUS,
    MAX_SCAN_VALUES, MAX_TELEGRAM_BYTES, MeasuringMode, ModeSwitch, ModeSwitchResult, Reply, Request,
    STATUS_DATA_BYTES, ScanGeometry, StatusTelegram, ValueUnit, config_offset, encode_scan_reply, mode,
};
use tilt3d_scanner::stream::{DecoderEvent, Direction, RejectCause, StreamDecoder};
use tilt3d_shared_types::LMS_REVOLUTION_NS;

use crate::host_line::{HostLine, HostLineConfig};
use crate::truth::{Echo, RangeSource, ScanTiming};

/// Type string of BA / 90: 20 characters and a space (docs/lms2xx-protocol.md §3.4:
/// sicktoolbox looks for `LMS291;S05`, RL expects 21 data bytes).
pub const DEFAULT_TYPE_STRING: [u8; 21] = *b"LMS291;S05;X01.27    ";
/// B1 p[1..7].
pub const SOFTWARE_VERSION: [u8; 7] = *b"X01.27 ";
/// B1 p[124..130].
pub const BOOT_VERSION: [u8; 7] = *b"X01.00 ";

/// The EEPROM as delivered: 8 m / cm mode 0x00, standard sensitivity, no
/// real-time indices, GBX's defaults for multiple evaluation and restart.
pub const FACTORY_CONFIG: [u8; CONFIG_BLOCK_BYTES] = {
    let mut c = [0u8; CONFIG_BLOCK_BYTES];
    c[9] = 2; // multiple evaluation
    c[10] = 2; // restart
    c[32] = 2; // multiple evaluation for dazzle (u16)
    c
};

// ------------------------------------------------------------ pure encoding

/// How the device encodes a scan (from its configuration).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScanEncoding {
    pub lms_address: u8,
    pub unit: ValueUnit,
    pub measuring_mode: MeasuringMode,
    /// Present when config c[4] & 0x02 enables real-time indices.
    pub realtime_index: Option<u8>,
    pub status: u8,
}

impl Default for ScanEncoding {
    fn default() -> Self {
        Self {
            lms_address: DEFAULT_LMS_ADDRESS,
            unit: ValueUnit::Cm,
            measuring_mode: MeasuringMode::DEFAULT,
            realtime_index: None,
            status: HEALTHY_STATUS,
        }
    }
}

/// The 16-bit value the LMS sends for one beam (docs/lms2xx-protocol.md §4.2):
/// millimetres converted to the unit and rounded; beyond the largest valid
/// reading (`mask − 9`: 8182 in 13-bit modes, RL) the ">max" code
/// `mask − 8`; the special codes for the [`Echo`] outcomes; a non-finite
/// range is "measurement not valid" (`mask`).
pub fn echo_value(echo: Echo, unit: ValueUnit, measuring_mode: MeasuringMode) -> u16 {
    let mask = measuring_mode.distance_mask();
    let (max_valid, out_of_range, low_signal, dazzle, invalid) = if measuring_mode.has_special_codes() {
        (mask - 9, mask - 8, mask - 4, mask - 1, mask)
    } else {
        (mask, mask, mask, mask, mask)
    };
    match echo {
        Echo::OutOfRange => out_of_range,
        Echo::LowSignal => low_signal,
        Echo::Dazzle => dazzle,
        Echo::Range(mm) if !mm.is_finite() => invalid,
        Echo::Range(mm) => {
            let v = match unit {
                ValueUnit::Mm => mm,
                _ => mm / 10.0,
            }
            .round()
            .max(0.0);
            if v > f64::from(max_valid) { out_of_range } else { v as u16 }
        }
    }
}

/// Encodes a measured scan into the exact B0 telegram the device sends
/// (`02 80 LEN B0 count values [rt] status CRC`); returns its length.
pub fn encode_measured_scan(echoes: &[Echo], enc: &ScanEncoding, out: &mut [u8]) -> Result<usize, EncodeError> {
    if echoes.len() > MAX_SCAN_VALUES {
        return Err(EncodeError::Invalid("more than 401 beams"));
    }
    let mut values = [0u16; MAX_SCAN_VALUES];
    for (v, e) in values.iter_mut().zip(echoes) {
        *v = echo_value(*e, enc.unit, enc.measuring_mode);
    }
    encode_scan_reply(enc.lms_address, enc.unit, &values[..echoes.len()], enc.realtime_index, enc.status, out)
}

/// The timing of complete scan `k` after power-on at `epoch_ns` (§4.4):
/// scans start on multiples of `interlace` revolutions.
pub fn scan_timing(geometry: ScanGeometry, epoch_ns: u64, k: u64) -> ScanTiming {
    let il = u64::from(geometry.interlace());
    let first = epoch_ns + k * il * LMS_REVOLUTION_NS;
    ScanTiming {
        first_beam_stamp_ns: first,
        last_beam_stamp_ns: first + scan_span_ns(geometry),
        start_angle_deg: f64::from(geometry.start_angle_cdeg()) / 100.0,
        resolution_deg: f64::from(geometry.resolution_cdeg()) / 100.0,
        field_of_view_deg: geometry.field_of_view_deg(),
        interlace: geometry.interlace(),
        value_count: geometry.value_count(),
    }
}

/// A fixed, scan-dependent pattern: beam `j` of the `s`-th measured scan is
/// `1000 + (7919·j + 104729·s) mod 6000` mm, so every scan differs from its
/// neighbours; optionally beams `j ≡ 1, 2, 3 (mod 60)` are no-echo outcomes.
#[derive(Debug, Clone, Default)]
pub struct TestPattern {
    scans: u64,
    pub with_no_echo: bool,
}

impl TestPattern {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn with_no_echo() -> Self {
        Self { scans: 0, with_no_echo: true }
    }

    /// The range of beam `j` in scan number `s` (mm).
    pub fn range_mm(s: u64, j: usize) -> f64 {
        1000.0 + ((7919 * j as u64 + 104_729 * s) % 6000) as f64
    }
}

impl RangeSource for TestPattern {
    fn measure(&mut self, _timing: &ScanTiming, out: &mut [Echo]) {
        let s = self.scans;
        self.scans += 1;
        for (j, e) in out.iter_mut().enumerate() {
            *e = match (self.with_no_echo, j % 60) {
                (true, 1) => Echo::OutOfRange,
                (true, 2) => Echo::LowSignal,
                (true, 3) => Echo::Dazzle,
                _ => Echo::Range(Self::range_mm(s, j)),
            };
        }
    }
}

// ------------------------------------------------------------ configuration

/// Injected faults. Rates are probabilities in [0, 1].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FaultConfig {
    /// Per byte sent: flip one random bit.
    pub corrupt_byte_rate: f64,
    /// Per byte sent: leave it out.
    pub drop_byte_rate: f64,
    /// Per telegram sent: 1–16 random bytes before it.
    pub garbage_rate: f64,
    /// Per B0 telegram: a wrong CRC.
    pub scan_crc_corrupt_rate: f64,
    /// Per other reply telegram: a wrong CRC.
    pub reply_crc_corrupt_rate: f64,
}

/// Settings of the virtual device.
#[derive(Debug, Clone)]
pub struct VirtualLmsConfig {
    /// Where the slave pty is symlinked (an existing symlink there is replaced).
    pub link_path: PathBuf,
    pub lms_address: u8,
    pub type_string: [u8; 21],
    /// The EEPROM at first start; it survives power cycles and reappearances.
    pub initial_config: [u8; CONFIG_BLOCK_BYTES],
    /// Send the 0x90 telegram at power-on (a real LMS does, §1.3).
    pub power_on_telegram: bool,
    /// Garble bytes while the host's tty speed differs from the device's rate.
    pub enforce_line_speed: bool,
    /// Last beam → first byte of the B0 on the wire, µs.
    pub response_latency_us: u32,
    /// Request received → ACK byte, µs (§2: within 60 ms).
    pub ack_delay_us: u32,
    /// ACK → A0 of an operating-mode switch (a real one takes up to 3 s), ms.
    pub mode_switch_delay_ms: u32,
    /// ACK → F7 of an EEPROM write (a real one takes up to 7 s), ms.
    pub config_write_delay_ms: u32,
    /// 91 → 90 of a reset, ms.
    pub reset_restart_ms: u32,
    pub faults: FaultConfig,
    /// Seed of the fault RNG (runs are reproducible).
    pub seed: u64,
    /// Keep a [`SentScan`] record of every B0 (tests compare with what arrived).
    pub record_scans: bool,
    /// The line to the host: its receive buffer and an optional USB adapter.
    pub line: HostLineConfig,
}

impl VirtualLmsConfig {
    pub fn new(link_path: impl Into<PathBuf>) -> Self {
        Self {
            link_path: link_path.into(),
            lms_address: DEFAULT_LMS_ADDRESS,
            type_string: DEFAULT_TYPE_STRING,
            initial_config: FACTORY_CONFIG,
            power_on_telegram: true,
            enforce_line_speed: true,
            response_latency_us: 0,
            ack_delay_us: 300,
            mode_switch_delay_ms: 5,
            config_write_delay_ms: 50,
            reset_restart_ms: 300,
            faults: FaultConfig::default(),
            seed: 0x4C4D_5332_3931,
            record_scans: false,
            line: HostLineConfig::default(),
        }
    }
}

/// One B0 the device put on the wire.
#[derive(Debug, Clone, PartialEq)]
pub struct SentScan {
    /// Scan number since power-on (revolution / interlace).
    pub scan_index: u64,
    /// Power cycles before this scan (0 for the first power-on).
    pub power_cycle: u64,
    pub first_beam_stamp_ns: u64,
    pub last_beam_stamp_ns: u64,
    /// When the first / last byte went out (0 until sent).
    pub tx_start_ns: u64,
    pub tx_end_ns: u64,
    /// The values as sent (device unit, raw 16-bit words).
    pub values: Vec<u16>,
    pub unit: ValueUnit,
    pub streamed: bool,
    pub crc_corrupted: bool,
    /// Bytes of this telegram dropped or corrupted on the wire.
    pub byte_faults: u32,
    /// Garbage was sent right before it.
    pub garbage_before: bool,
}

/// Counters of the device.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DeviceStats {
    pub requests: u64,
    pub naks_sent: u64,
    pub incorrect_commands: u64,
    pub scans_sent: u64,
    /// Streamed scans skipped because the line was busy.
    pub scans_skipped: u64,
    /// Bytes put on the wire.
    pub bytes_sent: u64,
    pub bytes_corrupted: u64,
    pub bytes_dropped: u64,
    /// Bytes lost because the host left its receive buffer full (an overrun).
    pub bytes_overrun: u64,
    /// Separate overrun episodes.
    pub overrun_events: u64,
    /// Pty writes refused or short (retried, nothing lost).
    pub pty_refusals: u64,
    /// The largest backlog the host left unread, bytes.
    pub max_host_backlog: u64,
    pub garbage_bursts: u64,
    pub crc_corruptions: u64,
    pub power_ons: u64,
    /// Host bytes garbled by a line-speed mismatch.
    pub mismatched_bytes: u64,
    /// Times the device's own thread woke more than [`DEVICE_LATE_NS`] after
    /// its next byte or scan was due: the stand-in for hardware was starved
    /// (its bytes reach the host late, which no real LMS291 does).
    pub late_wakeups: u64,
    /// The latest such wake-up, µs.
    pub max_wake_late_us: u64,
}

/// A device wake-up later than this counts in [`DeviceStats::late_wakeups`]:
/// twice the line model's write quantum (~1 ms of line time per write).
pub const DEVICE_LATE_NS: u64 = 2_000_000;

impl DeviceStats {
    /// The counters by name, as the simulator's heartbeat carries them.
    pub fn counters(&self) -> [(&'static str, u64); 14] {
        [
            ("lms_requests", self.requests),
            ("lms_scans_sent", self.scans_sent),
            ("lms_scans_skipped", self.scans_skipped),
            ("lms_bytes_sent", self.bytes_sent),
            ("lms_bytes_overrun", self.bytes_overrun),
            ("lms_overrun_events", self.overrun_events),
            ("lms_pty_refusals", self.pty_refusals),
            ("lms_max_host_backlog", self.max_host_backlog),
            ("lms_bytes_dropped", self.bytes_dropped),
            ("lms_bytes_corrupted", self.bytes_corrupted),
            ("lms_crc_corruptions", self.crc_corruptions),
            ("lms_naks_sent", self.naks_sent),
            ("lms_late_wakeups", self.late_wakeups),
            ("lms_max_wake_late_us", self.max_wake_late_us),
        ]
    }
}

impl std::fmt::Display for DeviceStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} requests, {} scans sent ({} skipped: line busy), {} bytes on the wire, \
             {} lost to host overruns in {} episodes (largest host backlog {} B), \
             {} pty refusals retried, {} bytes dropped and {} corrupted by injected faults, {} CRCs corrupted, \
             {} late wake-ups of the device (latest {} µs)",
            self.requests,
            self.scans_sent,
            self.scans_skipped,
            self.bytes_sent,
            self.bytes_overrun,
            self.overrun_events,
            self.max_host_backlog,
            self.pty_refusals,
            self.bytes_dropped,
            self.bytes_corrupted,
            self.crc_corruptions,
            self.late_wakeups,
            self.max_wake_late_us
        )
    }
}

/// What the device is doing, for tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DeviceSnapshot {
    pub present: bool,
    pub baud: Baud,
    pub operating_mode: u8,
    pub streaming: bool,
    pub geometry: ScanGeometry,
    pub unit: ValueUnit,
    pub config: [u8; CONFIG_BLOCK_BYTES],
}

struct Control {
    faults: FaultConfig,
    stall_until_ns: u64,
    want_present: bool,
}

struct Shared {
    stop: AtomicBool,
    control: Mutex<Control>,
    stats: Mutex<DeviceStats>,
    sent: Mutex<Vec<SentScan>>,
    snapshot: Mutex<DeviceSnapshot>,
    /// Every request telegram received with a good CRC, for protocol tests.
    requests: Mutex<Vec<Vec<u8>>>,
    link_path: PathBuf,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panicked device thread must not take the test's handle down with it.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Control and observation of a running virtual LMS291 (cheap to clone).
#[derive(Clone)]
pub struct Lms291Handle {
    shared: Arc<Shared>,
}

impl Lms291Handle {
    pub fn link_path(&self) -> &Path {
        &self.shared.link_path
    }

    pub fn set_faults(&self, faults: FaultConfig) {
        lock(&self.shared.control).faults = faults;
    }

    pub fn faults(&self) -> FaultConfig {
        lock(&self.shared.control).faults
    }

    /// The device goes silent for `d`: it neither answers nor sends, and the
    /// bytes it receives meanwhile are lost (a hung scanner).
    pub fn stall_for(&self, d: Duration) {
        lock(&self.shared.control).stall_until_ns = monotonic_ns() + d.as_nanos() as u64;
    }

    /// Unplugs the device: the symlink disappears and the pty closes (the
    /// host's reads fail). Waits until it is gone.
    pub fn disappear(&self) {
        lock(&self.shared.control).want_present = false;
        self.wait_present(false);
    }

    /// Plugs it back in: a new pty at the same path, powered on afresh
    /// (9600 baud, on-request mode, default variant; the EEPROM is kept).
    pub fn reappear(&self) {
        lock(&self.shared.control).want_present = true;
        self.wait_present(true);
    }

    fn wait_present(&self, present: bool) {
        for _ in 0..400 {
            if lock(&self.shared.snapshot).present == present || self.shared.stop.load(Ordering::Relaxed) {
                return;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    pub fn stats(&self) -> DeviceStats {
        *lock(&self.shared.stats)
    }

    pub fn snapshot(&self) -> DeviceSnapshot {
        *lock(&self.shared.snapshot)
    }

    /// The B0 telegrams sent so far (with `record_scans`).
    pub fn sent_scans(&self) -> Vec<SentScan> {
        lock(&self.shared.sent).clone()
    }

    pub fn clear_sent_scans(&self) {
        lock(&self.shared.sent).clear();
    }

    /// Every well-formed request received, as bytes.
    pub fn received_requests(&self) -> Vec<Vec<u8>> {
        lock(&self.shared.requests).clone()
    }
}

/// A running virtual LMS291; stops (and removes its symlink) when dropped.
pub struct VirtualLms291 {
    handle: Lms291Handle,
    thread: Option<JoinHandle<()>>,
}

impl VirtualLms291 {
    /// Opens the pty, creates the symlink, powers the device on and starts its thread.
    pub fn start(cfg: VirtualLmsConfig, source: Box<dyn RangeSource>) -> io::Result<Self> {
        let shared = Arc::new(Shared {
            stop: AtomicBool::new(false),
            control: Mutex::new(Control { faults: cfg.faults, stall_until_ns: 0, want_present: true }),
            stats: Mutex::new(DeviceStats::default()),
            sent: Mutex::new(Vec::new()),
            snapshot: Mutex::new(DeviceSnapshot {
                present: false,
                baud: Baud::B9600,
                operating_mode: mode::ON_REQUEST,
                streaming: false,
                geometry: ScanGeometry::DEFAULT,
                unit: ValueUnit::from_config_code(cfg.initial_config[config_offset::UNIT]),
                config: cfg.initial_config,
            }),
            requests: Mutex::new(Vec::new()),
            link_path: cfg.link_path.clone(),
        });
        let mut device = Device::new(cfg, source, shared.clone());
        // Open the first pty here so that a bad link path fails `start`.
        device.power_up()?;
        let thread = std::thread::Builder::new().name("virtual-lms291".into()).spawn(move || device.run())?;
        Ok(Self { handle: Lms291Handle { shared }, thread: Some(thread) })
    }

    pub fn handle(&self) -> Lms291Handle {
        self.handle.clone()
    }

    pub fn link_path(&self) -> &Path {
        self.handle.link_path()
    }

    /// Stops the thread, closes the pty and removes the symlink.
    pub fn stop(mut self) {
        self.stop_inner();
    }

    fn stop_inner(&mut self) {
        self.handle.shared.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for VirtualLms291 {
    fn drop(&mut self) {
        self.stop_inner();
    }
}

// ------------------------------------------------------------ the device

struct Pty {
    master: TTYPort,
    /// Held open so the master never sees a hang-up while the host is away,
    /// and to read the host's line speed from the slave's termios.
    slave: TTYPort,
}

#[derive(Debug, Clone, Copy)]
enum After {
    Nothing,
    SetBaud(Baud),
    /// 91 is out: restart (9600, silent) until the 90 goes out.
    BeginRestart,
}

struct TxItem {
    bytes: Vec<u8>,
    not_before_ns: u64,
    after: After,
    /// Index into the sent-scan record, for B0.
    record: Option<usize>,
}

struct Active {
    item: TxItem,
    offset: usize,
    start_ns: u64,
    byte_ns: u64,
    faults: u32,
}

struct ScanJob {
    k: u64,
    due_ns: u64,
    streamed: bool,
}

struct Device {
    cfg: VirtualLmsConfig,
    source: Box<dyn RangeSource>,
    shared: Arc<Shared>,
    rng: ChaCha8Rng,
    pty: Option<Pty>,
    decoder: StreamDecoder,
    // Device state (power-on defaults, §3.1, §3.5).
    baud: Baud,
    op_mode: u8,
    installation: bool,
    streaming: bool,
    geometry: ScanGeometry,
    eeprom: [u8; CONFIG_BLOCK_BYTES],
    epoch_ns: u64,
    next_stream_k: u64,
    restart_until_ns: Option<u64>,
    power_cycles: u64,
    // Output.
    queue: VecDeque<TxItem>,
    active: Option<Active>,
    scan_jobs: VecDeque<ScanJob>,
    last_rx_ns: u64,
    echoes: Vec<Echo>,
    faults: FaultConfig,
    stalled: bool,
    line: HostLine,
}

impl Device {
    fn new(cfg: VirtualLmsConfig, source: Box<dyn RangeSource>, shared: Arc<Shared>) -> Self {
        let rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let eeprom = cfg.initial_config;
        let faults = cfg.faults;
        let line = HostLine::new(cfg.line);
        Self {
            cfg,
            source,
            shared,
            rng,
            pty: None,
            decoder: StreamDecoder::new(Direction::FromHost),
            baud: Baud::B9600,
            op_mode: mode::ON_REQUEST,
            installation: false,
            streaming: false,
            geometry: ScanGeometry::DEFAULT,
            eeprom,
            epoch_ns: 0,
            next_stream_k: 0,
            restart_until_ns: None,
            power_cycles: 0,
            queue: VecDeque::new(),
            active: None,
            scan_jobs: VecDeque::new(),
            last_rx_ns: 0,
            echoes: vec![Echo::OutOfRange; MAX_SCAN_VALUES],
            faults,
            stalled: false,
            line,
        }
    }

    /// Opens a new pty, links it and powers the device on.
    fn power_up(&mut self) -> io::Result<()> {
        let (master, slave) = TTYPort::pair().map_err(io::Error::other)?;
        // The device must never block on a host that does not read.
        nix::fcntl::fcntl(master.as_raw_fd(), nix::fcntl::FcntlArg::F_SETFL(nix::fcntl::OFlag::O_NONBLOCK))
            .map_err(io::Error::from)?;
        // A process the owner spawns (a test starting the scanner process)
        // must not inherit the pty, or unplugging would not hang up its port.
        for fd in [master.as_raw_fd(), slave.as_raw_fd()] {
            nix::fcntl::fcntl(fd, nix::fcntl::FcntlArg::F_SETFD(nix::fcntl::FdFlag::FD_CLOEXEC))
                .map_err(io::Error::from)?;
        }
        let slave_path = slave.name().ok_or_else(|| io::Error::other("pty slave without a name"))?;
        let link = &self.cfg.link_path;
        if std::fs::symlink_metadata(link).is_ok_and(|m| m.file_type().is_symlink()) {
            std::fs::remove_file(link)?;
        }
        std::os::unix::fs::symlink(&slave_path, link)?;
        tracing::info!(link = %link.display(), pty = %slave_path, "virtual LMS291 present");
        self.pty = Some(Pty { master, slave });
        self.reset_to_power_on();
        lock(&self.shared.stats).power_ons += 1;
        if self.cfg.power_on_telegram {
            let ts = self.cfg.type_string;
            let t = self.encode_reply(&Reply::PowerOn { type_string: &ts, status: HEALTHY_STATUS });
            self.push_tx(t, 0, After::Nothing);
        }
        Ok(())
    }

    fn power_down(&mut self) {
        if self.pty.take().is_some() {
            let _ = std::fs::remove_file(&self.cfg.link_path);
            self.power_cycles += 1;
            tracing::info!(link = %self.cfg.link_path.display(), "virtual LMS291 unplugged");
        }
        self.queue.clear();
        self.active = None;
        self.scan_jobs.clear();
        self.line.clear();
        self.decoder.reset();
        self.publish_snapshot();
    }

    fn reset_to_power_on(&mut self) {
        self.baud = Baud::B9600;
        self.op_mode = mode::ON_REQUEST;
        self.installation = false;
        self.streaming = false;
        self.geometry = ScanGeometry::DEFAULT;
        self.epoch_ns = monotonic_ns();
        self.next_stream_k = 0;
        self.restart_until_ns = None;
        self.queue.clear();
        self.active = None;
        self.scan_jobs.clear();
        self.decoder.reset();
        self.publish_snapshot();
    }

    fn publish_snapshot(&self) {
        *lock(&self.shared.snapshot) = DeviceSnapshot {
            present: self.pty.is_some(),
            baud: self.baud,
            operating_mode: self.op_mode,
            streaming: self.streaming,
            geometry: self.geometry,
            unit: ValueUnit::from_config_code(self.eeprom[config_offset::UNIT]),
            config: self.eeprom,
        };
    }

    fn run(mut self) {
        let mut rx = [0u8; 512];
        while !self.shared.stop.load(Ordering::Relaxed) {
            let (want_present, faults, stall_until) = {
                let c = lock(&self.shared.control);
                (c.want_present, c.faults, c.stall_until_ns)
            };
            self.faults = faults;
            if !want_present {
                self.power_down();
                std::thread::sleep(Duration::from_millis(2));
                continue;
            }
            if self.pty.is_none() {
                if let Err(e) = self.power_up() {
                    tracing::warn!(error = %e, "virtual LMS291 cannot reappear");
                    std::thread::sleep(Duration::from_millis(50));
                }
                continue;
            }
            let now = monotonic_ns();
            let stalled = now < stall_until;
            if stalled && !self.stalled {
                // A hung scanner: whatever it was about to say is lost.
                self.queue.clear();
                self.active = None;
                self.scan_jobs.clear();
            }
            if !stalled && self.stalled && self.streaming {
                // Back from a hang: the mirror kept turning; stream from now on.
                self.next_stream_k = self.next_scan_completing_after(now);
            }
            self.stalled = stalled;
            if !stalled {
                self.time_work(now);
            }
            self.flush_line(now);
            let due = self.next_due_ns(now);
            let idle_cap = monotonic_ns() + 5_000_000;
            let wait_ns = due.saturating_sub(monotonic_ns()).min(5_000_000);
            let Some(pty) = self.pty.as_mut() else { continue };
            let _ = pty.master.set_timeout(Duration::from_nanos(wait_ns));
            let read = pty.master.read(&mut rx);
            if due < idle_cap {
                // Work was due at `due`: how late this thread got to it.
                let late = monotonic_ns().saturating_sub(due);
                if late > DEVICE_LATE_NS {
                    let mut st = lock(&self.shared.stats);
                    st.late_wakeups += 1;
                    st.max_wake_late_us = st.max_wake_late_us.max(late / 1000);
                }
            }
            match read {
                Ok(0) => {}
                Ok(n) => {
                    let t = monotonic_ns();
                    self.last_rx_ns = t;
                    if !self.stalled && self.restart_until_ns.is_none() {
                        self.receive(&mut rx[..n], t);
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::TimedOut || e.kind() == io::ErrorKind::WouldBlock => {}
                Err(e) => {
                    tracing::warn!(error = %e, "virtual LMS291 read failed");
                    std::thread::sleep(Duration::from_millis(1));
                }
            }
        }
        self.power_down();
    }

    /// The host's tty speed, if it can be read.
    fn host_speed(&self) -> Option<u32> {
        self.pty.as_ref().and_then(|p| p.slave.baud_rate().ok())
    }

    fn line_mismatch(&self) -> bool {
        self.cfg.enforce_line_speed && self.host_speed().is_some_and(|s| s != self.baud.bits_per_second())
    }

    fn receive(&mut self, bytes: &mut [u8], now: u64) {
        if self.line_mismatch() {
            // A UART at the wrong rate reads framing errors and wrong bytes.
            for b in bytes.iter_mut() {
                *b = self.rng.random();
            }
            lock(&self.shared.stats).mismatched_bytes += bytes.len() as u64;
        }
        let mut input: &[u8] = bytes;
        let mut frame = [0u8; MAX_TELEGRAM_BYTES];
        loop {
            let (len, cause) = match self.decoder.decode(&mut input) {
                None => break,
                Some(DecoderEvent::Telegram(t)) => {
                    let b = t.bytes();
                    frame[..b.len()].copy_from_slice(b);
                    (b.len(), None)
                }
                Some(DecoderEvent::Rejected(c)) => (0, Some(c)),
                Some(DecoderEvent::Ack | DecoderEvent::Nak) => continue,
            };
            match cause {
                // A request whose CRC is wrong gets a lone NAK and nothing else (§2).
                Some(RejectCause::BadCrc) => {
                    lock(&self.shared.stats).naks_sent += 1;
                    self.push_tx(
                        vec![tilt3d_scanner::codec::NAK],
                        now + u64::from(self.cfg.ack_delay_us) * 1000,
                        After::Nothing,
                    );
                }
                Some(_) => {}
                None => self.handle_request(&frame[..len], now),
            }
        }
    }

    fn encode_reply(&self, r: &Reply<'_>) -> Vec<u8> {
        let mut out = vec![0u8; MAX_TELEGRAM_BYTES];
        // Every reply the device builds fits: they are all fixed-size and small.
        let n = r.encode(self.cfg.lms_address, &mut out).unwrap_or(0);
        out.truncate(n);
        out
    }

    fn handle_request(&mut self, bytes: &[u8], now: u64) {
        let Ok(t) = tilt3d_scanner::codec::parse_telegram(bytes) else { return };
        if t.address() != self.cfg.lms_address {
            // Another LMS on the bus is addressed: stay quiet.
            return;
        }
        lock(&self.shared.stats).requests += 1;
        lock(&self.shared.requests).push(bytes.to_vec());
        let ack_at = now + u64::from(self.cfg.ack_delay_us) * 1000;
        self.push_tx(vec![tilt3d_scanner::codec::ACK], ack_at, After::Nothing);
        let mode_delay = ack_at + u64::from(self.cfg.mode_switch_delay_ms) * 1_000_000;
        let st = HEALTHY_STATUS;
        let req = match Request::decode(&t) {
            Ok(r) => r,
            Err(e) => {
                tracing::debug!(error = %e, "virtual LMS291: malformed request");
                return self.incorrect_command(ack_at);
            }
        };
        match req {
            Request::Status => {
                let data = self.status_data();
                let r = self.encode_reply(&Reply::Status(StatusTelegram::new(&data, st)));
                self.push_tx(r, ack_at, After::Nothing);
            }
            Request::Errors => {
                let r = self.encode_reply(&Reply::Errors { entries: &[], status: st });
                self.push_tx(r, ack_at, After::Nothing);
            }
            Request::Type => {
                let ts = self.cfg.type_string;
                let r = self.encode_reply(&Reply::Type { type_string: &ts, status: st });
                self.push_tx(r, ack_at, After::Nothing);
            }
            Request::ReadConfig => {
                let c = self.eeprom;
                let r = self.encode_reply(&Reply::Config { block: ConfigView(&c), status: st });
                self.push_tx(r, ack_at, After::Nothing);
            }
            Request::WriteConfig(block) => {
                let accepted = self.installation && block.len() == CONFIG_BLOCK_BYTES && config_is_valid(block);
                if accepted {
                    self.eeprom.copy_from_slice(block);
                }
                let c = self.eeprom;
                let r = self.encode_reply(&Reply::ConfigWritten { accepted, block: ConfigView(&c), status: st });
                let at = ack_at + u64::from(self.cfg.config_write_delay_ms) * 1_000_000;
                self.push_tx(r, at, After::Nothing);
            }
            Request::SetVariant(v) => {
                let accepted = match v.geometry() {
                    Some(g) => {
                        self.geometry = g;
                        // STB: "the Sick stops sending data if the variant is reset midstream".
                        if self.streaming {
                            self.streaming = false;
                            self.op_mode = mode::ON_REQUEST;
                        }
                        self.scan_jobs.retain(|j| !j.streamed);
                        true
                    }
                    None => false,
                };
                let now_v = self.geometry.variant();
                let r = self.encode_reply(&Reply::Variant { accepted, variant: now_v, status: st });
                self.push_tx(r, ack_at, After::Nothing);
            }
            Request::RequestScan => {
                if self.installation {
                    return self.incorrect_command(ack_at);
                }
                // The scan that completes next after the request (§3.2, §4.4).
                let k = self.next_scan_completing_after(now);
                let due = scan_timing(self.geometry, self.epoch_ns, k).last_beam_stamp_ns
                    + u64::from(self.cfg.response_latency_us) * 1000;
                self.scan_jobs.push_back(ScanJob { k, due_ns: due, streamed: false });
            }
            Request::SwitchMode(m) => self.switch_mode(m, ack_at, mode_delay),
            Request::Reset => {
                let r = self.encode_reply(&Reply::ResetConfirmed { status: st });
                self.push_tx(r, ack_at, After::BeginRestart);
            }
            Request::RequestValues { .. } | Request::Other { .. } => self.incorrect_command(ack_at),
        }
        self.publish_snapshot();
    }

    fn incorrect_command(&mut self, at: u64) {
        lock(&self.shared.stats).incorrect_commands += 1;
        let r = self.encode_reply(&Reply::IncorrectCommand { status: HEALTHY_STATUS });
        self.push_tx(r, at, After::Nothing);
    }

    fn switch_mode(&mut self, m: ModeSwitch<'_>, ack_at: u64, mode_at: u64) {
        let a0 = |d: &Self, result| d.encode_reply(&Reply::ModeSwitched { result, status: HEALTHY_STATUS });
        match m {
            ModeSwitch::Baud(b) => {
                // A0 at the old rate; the new one from the next byte on (§3.1).
                let r = a0(self, ModeSwitchResult::Accepted);
                self.push_tx(r, ack_at, After::SetBaud(b));
            }
            ModeSwitch::Installation(pw) => {
                let ok = pw == DEFAULT_PASSWORD;
                if ok {
                    self.installation = true;
                    self.streaming = false;
                    self.op_mode = mode::INSTALLATION;
                }
                let r = a0(self, if ok { ModeSwitchResult::Accepted } else { ModeSwitchResult::WrongPassword });
                self.push_tx(r, mode_at, After::Nothing);
            }
            ModeSwitch::OnRequest | ModeSwitch::StreamAll | ModeSwitch::Diagnostic => {
                self.installation = false;
                let was_streaming = self.streaming;
                self.streaming = matches!(m, ModeSwitch::StreamAll);
                if self.streaming && !was_streaming {
                    // Clients' logs and tests time their runs from here.
                    tracing::info!("virtual LMS291 streams every scan (continuous mode, 20 24)");
                }
                self.op_mode = match m {
                    ModeSwitch::StreamAll => mode::STREAM_ALL,
                    ModeSwitch::Diagnostic => mode::DIAGNOSTIC,
                    _ => mode::ON_REQUEST,
                };
                self.scan_jobs.retain(|j| !j.streamed);
                if self.streaming {
                    self.next_stream_k = self.next_scan_completing_after(mode_at);
                }
                let r = a0(self, ModeSwitchResult::Accepted);
                self.push_tx(r, mode_at, After::Nothing);
            }
            ModeSwitch::Other { .. } => self.incorrect_command(ack_at),
        }
    }

    fn next_scan_completing_after(&self, t: u64) -> u64 {
        let period = u64::from(self.geometry.interlace()) * LMS_REVOLUTION_NS;
        let span = scan_span_ns(self.geometry);
        let first_possible = self.epoch_ns + span;
        if t <= first_possible { 0 } else { (t - first_possible).div_ceil(period) }
    }

    /// B1 data p[1..=152] (§3.3).
    fn status_data(&self) -> [u8; STATUS_DATA_BYTES] {
        let mut d = [0u8; STATUS_DATA_BYTES];
        let mut put = |p: usize, bytes: &[u8]| d[p - 1..p - 1 + bytes.len()].copy_from_slice(bytes);
        put(1, &SOFTWARE_VERSION);
        put(8, &[self.op_mode]);
        put(9, &[0]);
        let revs = ((monotonic_ns() - self.epoch_ns) / LMS_REVOLUTION_NS) as u16;
        put(67, &revs.to_le_bytes());
        put(102, &[self.eeprom[config_offset::MEASURING_MODE]]);
        put(107, &self.geometry.field_of_view_deg().to_le_bytes());
        put(109, &self.geometry.resolution_cdeg().to_le_bytes());
        put(111, &[self.eeprom[10]]);
        put(116, &self.baud.status_code().to_le_bytes());
        put(119, &[0]);
        put(120, &[self.cfg.lms_address]);
        put(122, &[self.eeprom[config_offset::UNIT]]);
        put(124, &BOOT_VERSION);
        d
    }

    fn push_tx(&mut self, bytes: Vec<u8>, not_before_ns: u64, after: After) {
        self.queue.push_back(TxItem { bytes, not_before_ns, after, record: None });
    }

    /// Telegram-level faults (garbage before it, CRC corruption); returns flags.
    fn telegram_faults(&mut self, bytes: &mut Vec<u8>, is_scan: bool) -> (bool, bool) {
        let f = self.faults;
        let crc_rate = if is_scan { f.scan_crc_corrupt_rate } else { f.reply_crc_corrupt_rate };
        let mut crc_bad = false;
        if bytes.len() > 1 && crc_rate > 0.0 && self.rng.random_bool(crc_rate.clamp(0.0, 1.0)) {
            let last = bytes.len() - 1;
            bytes[last] ^= 0x5A;
            crc_bad = true;
            lock(&self.shared.stats).crc_corruptions += 1;
        }
        let mut garbage = false;
        if f.garbage_rate > 0.0 && self.rng.random_bool(f.garbage_rate.clamp(0.0, 1.0)) {
            let n = self.rng.random_range(1..=16);
            let g: Vec<u8> = (0..n).map(|_| self.rng.random()).collect();
            bytes.splice(0..0, g);
            garbage = true;
            lock(&self.shared.stats).garbage_bursts += 1;
        }
        (crc_bad, garbage)
    }

    fn time_work(&mut self, now: u64) {
        // End of a reset restart: power-on state, 90 at 9600 (§3.7).
        if let Some(until) = self.restart_until_ns {
            if now < until {
                return;
            }
            self.reset_to_power_on();
            self.power_cycles += 1;
            lock(&self.shared.stats).power_ons += 1;
            let ts = self.cfg.type_string;
            let t = self.encode_reply(&Reply::PowerOn { type_string: &ts, status: HEALTHY_STATUS });
            self.push_tx(t, now, After::Nothing);
        }
        // Streaming: each complete scan goes out if the line is free.
        if self.streaming {
            loop {
                let due = scan_timing(self.geometry, self.epoch_ns, self.next_stream_k).last_beam_stamp_ns
                    + u64::from(self.cfg.response_latency_us) * 1000;
                if due > now {
                    break;
                }
                let k = self.next_stream_k;
                self.next_stream_k += 1;
                let period = u64::from(self.geometry.interlace()) * LMS_REVOLUTION_NS;
                let line_busy = due + period < now
                    || self.active.is_some()
                    || !self.queue.is_empty()
                    || self.scan_jobs.iter().any(|j| j.due_ns <= now);
                if line_busy {
                    lock(&self.shared.stats).scans_skipped += 1;
                } else {
                    self.scan_jobs.push_back(ScanJob { k, due_ns: due, streamed: true });
                }
            }
        }
        // Scans whose last beam has been measured: measure, encode, queue.
        while self.scan_jobs.front().is_some_and(|j| j.due_ns <= now) {
            let job = self.scan_jobs.pop_front().expect("front checked");
            self.queue_scan(job);
        }
        self.pump_tx(now);
    }

    fn queue_scan(&mut self, job: ScanJob) {
        let timing = scan_timing(self.geometry, self.epoch_ns, job.k);
        let n = timing.value_count;
        self.source.measure(&timing, &mut self.echoes[..n]);
        let enc = ScanEncoding {
            lms_address: self.cfg.lms_address,
            unit: ValueUnit::from_config_code(self.eeprom[config_offset::UNIT] & 1),
            measuring_mode: MeasuringMode(self.eeprom[config_offset::MEASURING_MODE]),
            realtime_index: ConfigView(&self.eeprom).realtime_indices().then_some(job.k as u8),
            status: HEALTHY_STATUS,
        };
        let mut out = vec![0u8; MAX_TELEGRAM_BYTES];
        let len = match encode_measured_scan(&self.echoes[..n], &enc, &mut out) {
            Ok(len) => len,
            Err(e) => {
                tracing::error!(error = %e, "virtual LMS291 cannot encode a scan");
                return;
            }
        };
        out.truncate(len);
        let values: Vec<u16> = out[7..7 + 2 * n].chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]])).collect();
        let (crc_corrupted, garbage_before) = self.telegram_faults(&mut out, true);
        lock(&self.shared.stats).scans_sent += 1;
        let record = if self.cfg.record_scans {
            let mut sent = lock(&self.shared.sent);
            sent.push(SentScan {
                scan_index: job.k,
                power_cycle: self.power_cycles,
                first_beam_stamp_ns: timing.first_beam_stamp_ns,
                last_beam_stamp_ns: timing.last_beam_stamp_ns,
                tx_start_ns: 0,
                tx_end_ns: 0,
                values,
                unit: enc.unit,
                streamed: job.streamed,
                crc_corrupted,
                byte_faults: 0,
                garbage_before,
            });
            Some(sent.len() - 1)
        } else {
            None
        };
        self.queue.push_back(TxItem { bytes: out, not_before_ns: job.due_ns, after: After::Nothing, record });
    }

    /// Writes every byte whose transmission has completed by `now`.
    fn pump_tx(&mut self, now: u64) {
        loop {
            if self.active.is_none() {
                match self.queue.front() {
                    Some(item) if item.not_before_ns <= now => {}
                    _ => return,
                }
                let mut item = self.queue.pop_front().expect("front checked");
                if item.record.is_none() && item.bytes.len() > 1 {
                    // Reply telegrams (not lone ACK/NAK) get telegram faults here;
                    // scans got theirs when they were encoded.
                    self.telegram_faults(&mut item.bytes, false);
                }
                let byte_ns = transfer_time_ns(1, self.baud.bits_per_second());
                if let Some(i) = item.record {
                    lock(&self.shared.sent)[i].tx_start_ns = now;
                }
                self.active = Some(Active { item, offset: 0, start_ns: now, byte_ns, faults: 0 });
            }
            let Some(a) = self.active.as_mut() else { return };
            let done = (((now - a.start_ns) / a.byte_ns.max(1)) as usize).min(a.item.bytes.len());
            if done > a.offset {
                let from = a.offset;
                a.offset = done;
                self.write_bytes(from, done, now);
            }
            let Some(a) = self.active.as_ref() else { return };
            if a.offset < a.item.bytes.len() {
                return;
            }
            let a = self.active.take().expect("checked");
            if let Some(i) = a.item.record {
                let mut sent = lock(&self.shared.sent);
                sent[i].tx_end_ns = now;
                sent[i].byte_faults = a.faults;
            }
            match a.item.after {
                After::Nothing => {}
                After::SetBaud(b) => {
                    self.baud = b;
                    tracing::debug!(baud = b.bits_per_second(), "virtual LMS291 switched rate");
                    self.publish_snapshot();
                }
                After::BeginRestart => {
                    self.restart_until_ns = Some(now + u64::from(self.cfg.reset_restart_ms) * 1_000_000);
                    self.queue.clear();
                    self.scan_jobs.clear();
                    self.streaming = false;
                    return;
                }
            }
        }
    }

    /// Puts bytes `from..to` of the active item on the wire, with byte faults.
    fn write_bytes(&mut self, from: usize, to: usize, now: u64) {
        let mismatch = self.line_mismatch();
        let f = self.faults;
        let mut chunk = [0u8; 256];
        let mut pos = from;
        while pos < to {
            let mut n = 0;
            let mut dropped = 0u64;
            let mut corrupted = 0u64;
            {
                let Some(a) = self.active.as_mut() else { return };
                while pos < to && n < chunk.len() {
                    let mut b = a.item.bytes[pos];
                    pos += 1;
                    if f.drop_byte_rate > 0.0 && self.rng.random_bool(f.drop_byte_rate.clamp(0.0, 1.0)) {
                        dropped += 1;
                        continue;
                    }
                    if f.corrupt_byte_rate > 0.0 && self.rng.random_bool(f.corrupt_byte_rate.clamp(0.0, 1.0)) {
                        b ^= 1 << self.rng.random_range(0..8);
                        corrupted += 1;
                    }
                    if mismatch {
                        b = self.rng.random();
                    }
                    chunk[n] = b;
                    n += 1;
                }
                a.faults += (dropped + corrupted) as u32;
            }
            // On the wire whoever listens: the line model decides what the
            // host's buffer keeps (host_line.rs).
            let unread = self.host_unread();
            self.line.clock_in(&chunk[..n], now, unread);
            let mut s = lock(&self.shared.stats);
            s.bytes_sent += n as u64;
            s.bytes_dropped += dropped;
            s.bytes_corrupted += corrupted;
        }
    }

    /// What the host has not read from the pty yet.
    fn host_unread(&self) -> usize {
        self.pty.as_ref().and_then(|p| p.slave.bytes_to_read().ok()).map_or(0, |n| n as usize)
    }

    /// Hands the pty what the line has delivered, and mirrors the line's counters.
    fn flush_line(&mut self, now: u64) {
        let unread = self.host_unread();
        let Some(p) = self.pty.as_mut() else { return };
        let _ = p.master.set_timeout(Duration::ZERO);
        if let Err(e) = self.line.flush(now, &mut p.master, unread) {
            tracing::warn!(error = %e, "virtual LMS291 cannot write to its pty");
        }
        let l = self.line.stats();
        let mut s = lock(&self.shared.stats);
        s.bytes_overrun = l.overrun;
        s.overrun_events = l.overrun_events;
        s.pty_refusals = l.pty_refusals;
        s.max_host_backlog = l.max_backlog;
    }

    fn next_due_ns(&self, now: u64) -> u64 {
        let mut due = now + 5_000_000;
        if let Some(t) = self.line.next_due_ns(now) {
            due = due.min(t);
        }
        if let Some(a) = &self.active {
            // At most ~1 ms of line time per write, at least one byte.
            let per_ms = (1_000_000 / a.byte_ns.max(1)).max(1) as usize;
            let next = (a.offset + per_ms).min(a.item.bytes.len());
            due = due.min(a.start_ns + next as u64 * a.byte_ns);
        } else if let Some(i) = self.queue.front() {
            due = due.min(i.not_before_ns);
        }
        if let Some(j) = self.scan_jobs.front() {
            due = due.min(j.due_ns);
        }
        if self.streaming {
            let t = scan_timing(self.geometry, self.epoch_ns, self.next_stream_k).last_beam_stamp_ns
                + u64::from(self.cfg.response_latency_us) * 1000;
            due = due.min(t);
        }
        if let Some(u) = self.restart_until_ns {
            due = due.min(u);
        }
        due.max(now)
    }
}

/// A 0x77 block the device accepts (§3.6): availability ≤ 7 (STB), a known
/// measuring mode, unit cm or mm.
fn config_is_valid(block: &[u8]) -> bool {
    let c = ConfigView(block);
    c.availability() <= 7 && c.measuring_mode().is_known() && matches!(c.unit(), ValueUnit::Cm | ValueUnit::Mm)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tilt3d_scanner::codec::parse_telegram;

    #[test]
    fn echo_values_follow_section_4_2() {
        let m = MeasuringMode::DEFAULT;
        assert_eq!(echo_value(Echo::Range(12_344.0), ValueUnit::Cm, m), 1234);
        assert_eq!(echo_value(Echo::Range(1234.4), ValueUnit::Mm, m), 1234);
        assert_eq!(echo_value(Echo::Range(8182.0), ValueUnit::Mm, m), 8182);
        assert_eq!(echo_value(Echo::Range(8183.0), ValueUnit::Mm, m), 0x1FF7);
        assert_eq!(echo_value(Echo::OutOfRange, ValueUnit::Cm, m), 0x1FF7);
        assert_eq!(echo_value(Echo::LowSignal, ValueUnit::Cm, m), 0x1FFB);
        assert_eq!(echo_value(Echo::Dazzle, ValueUnit::Cm, m), 0x1FFE);
        assert_eq!(echo_value(Echo::Range(f64::NAN), ValueUnit::Cm, m), 0x1FFF);
        assert_eq!(echo_value(Echo::Range(20_000.0), ValueUnit::Mm, MeasuringMode(0x05)), 20_000);
    }

    #[test]
    fn measured_scan_is_a_361_value_b0_of_732_bytes() {
        let echoes: Vec<Echo> = (0..361).map(|j| Echo::Range(TestPattern::range_mm(0, j))).collect();
        let mut out = [0u8; MAX_TELEGRAM_BYTES];
        let n = encode_measured_scan(&echoes, &ScanEncoding::default(), &mut out).unwrap();
        assert_eq!(n, 732);
        // FUS's LMS291 header: 02 80 D6 02 B0 69 01 (§4.1).
        assert_eq!(&out[..7], &[0x02, 0x80, 0xD6, 0x02, 0xB0, 0x69, 0x01]);
        assert!(parse_telegram(&out[..n]).is_ok());
    }

    #[test]
    fn scans_follow_the_75_hz_mirror() {
        let t0 = scan_timing(ScanGeometry::DEFAULT, 1_000, 0);
        let t1 = scan_timing(ScanGeometry::DEFAULT, 1_000, 1);
        assert_eq!(t1.first_beam_stamp_ns - t0.first_beam_stamp_ns, 2 * LMS_REVOLUTION_NS);
        assert_eq!(t0.value_count, 361);
        assert_eq!(t0.start_angle_deg, -90.0);
    }

    #[test]
    fn mrpt_config_block_is_accepted_and_bad_ones_are_not() {
        let mut mrpt = [0u8; 34];
        mrpt[33] = 0x10;
        assert!(config_is_valid(&mrpt));
        let mut bad = FACTORY_CONFIG;
        bad[config_offset::UNIT] = 2;
        assert!(!config_is_valid(&bad));
        bad = FACTORY_CONFIG;
        bad[config_offset::AVAILABILITY] = 8;
        assert!(!config_is_valid(&bad));
    }
}
