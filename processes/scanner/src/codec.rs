//! The LMS 2xx telegram layer (docs/lms2xx-protocol.md §1–§4), without I/O.
//!
//! - [`crc16`]: the SICK CRC-16 (§1.2).
//! - [`Request`]: every host→LMS telegram the driver sends, encoded by
//!   [`Request::encode`] / [`Request::frame`] and decoded by
//!   [`Request::decode`] (the virtual LMS291 parses what hosts send).
//! - [`parse_telegram`]: framing + CRC check of one complete telegram.
//! - [`Reply`]: every LMS→host telegram, decoded by [`Reply::decode`] and
//!   encoded by [`Reply::encode`] (the virtual device and tests).
//!
//! Nothing here allocates; all decoded views borrow the telegram bytes.

use tilt3d_shared_types::RangeUnit;

/// Start of every telegram.
pub const STX: u8 = 0x02;
/// Lone byte the LMS sends before the reply to a request with a good CRC (§2).
pub const ACK: u8 = 0x06;
/// Lone byte the LMS sends instead of any reply when a request's CRC is wrong (§2).
pub const NAK: u8 = 0x15;
/// Address of an LMS as delivered (§1.1).
pub const DEFAULT_LMS_ADDRESS: u8 = 0x00;
/// Replies carry `0x80 | LMS address` (§1.1).
pub const REPLY_ADDRESS_BIT: u8 = 0x80;
/// Largest LEN accepted; anything larger is a false STX (§1.1).
pub const MAX_LEN: usize = 812;
/// STX + ADR + LEN(2) + CRC(2) around the LEN-counted bytes.
pub const FRAME_OVERHEAD: usize = 6;
/// Largest whole telegram the decoder buffers.
pub const MAX_TELEGRAM_BYTES: usize = MAX_LEN + FRAME_OVERHEAD;
/// Status byte of a healthy device (bit 4 set, §1.4).
pub const HEALTHY_STATUS: u8 = 0x10;
/// Default installation-mode password (§3.1).
pub const DEFAULT_PASSWORD: [u8; 8] = *b"SICK_LMS";
/// Size of the configuration block of F4/F7/0x77 on current firmware (§3.6).
pub const CONFIG_BLOCK_BYTES: usize = 34;
/// Data bytes after B1 in a status reply (§3.3).
pub const STATUS_DATA_BYTES: usize = 152;
/// Largest value count of a B0 reply (401 on LMS 2xx; STB allows 721, the
/// frame limit of 812 bytes allows 401).
pub const MAX_SCAN_VALUES: usize = 401;
/// Largest request the driver sends: 0x77 with the 34-byte block (41 bytes).
pub const MAX_REQUEST_BYTES: usize = 48;

/// Command (host→LMS) codes.
pub mod command {
    pub const RESET: u8 = 0x10;
    pub const SWITCH_MODE: u8 = 0x20;
    pub const REQUEST_VALUES: u8 = 0x30;
    pub const STATUS: u8 = 0x31;
    pub const ERRORS: u8 = 0x32;
    pub const TYPE: u8 = 0x3A;
    pub const VARIANT: u8 = 0x3B;
    pub const READ_CONFIG: u8 = 0x74;
    pub const WRITE_CONFIG: u8 = 0x77;
}

/// Reply (LMS→host) codes: request | 0x80, plus the exceptions of §1.3.
pub mod response {
    pub const POWER_ON: u8 = 0x90;
    pub const RESET_CONFIRMED: u8 = 0x91;
    pub const INCORRECT_COMMAND: u8 = 0x92;
    pub const MODE_SWITCHED: u8 = 0xA0;
    pub const SCAN: u8 = 0xB0;
    pub const STATUS: u8 = 0xB1;
    pub const ERRORS: u8 = 0xB2;
    pub const TYPE: u8 = 0xBA;
    pub const VARIANT: u8 = 0xBB;
    pub const CONFIG: u8 = 0xF4;
    pub const CONFIG_WRITTEN: u8 = 0xF7;
}

/// Operating-mode bytes of command 0x20 (§3.1).
pub mod mode {
    pub const INSTALLATION: u8 = 0x00;
    pub const DIAGNOSTIC: u8 = 0x10;
    pub const STREAM_ALL: u8 = 0x24;
    pub const ON_REQUEST: u8 = 0x25;
}

/// Sub-mode of 0x30 asking for all values of one scan (§3.2).
pub const SCAN_ALL_VALUES: u8 = 0x01;

/// The SICK CRC-16 (docs/lms2xx-protocol.md §1.2): generator 0x8005, init 0,
/// one shift per byte, the previous byte XORed into the high half. It covers
/// every byte from STX up to the byte before the CRC; it is sent low byte first.
pub fn crc16(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0;
    let mut prev: u8 = 0;
    for &b in bytes {
        let window = (u16::from(prev) << 8) | u16::from(b);
        prev = b;
        crc = if crc & 0x8000 != 0 { (crc << 1) ^ 0x8005 } else { crc << 1 };
        crc ^= window;
    }
    crc
}

/// Serial rates of the LMS 2xx (§1.1, §3.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Baud {
    B9600,
    B19200,
    B38400,
    /// RS-422 only.
    B500000,
}

impl Baud {
    /// Every rate, power-on default first (the order a probe tries them in).
    pub const ALL: [Baud; 4] = [Baud::B9600, Baud::B19200, Baud::B38400, Baud::B500000];

    pub const fn bits_per_second(self) -> u32 {
        match self {
            Baud::B9600 => 9600,
            Baud::B19200 => 19_200,
            Baud::B38400 => 38_400,
            Baud::B500000 => 500_000,
        }
    }

    pub fn from_bits_per_second(bps: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|b| b.bits_per_second() == bps)
    }

    /// The mode byte of `20 4x` (§3.1).
    pub const fn mode_code(self) -> u8 {
        match self {
            Baud::B38400 => 0x40,
            Baud::B19200 => 0x41,
            Baud::B9600 => 0x42,
            Baud::B500000 => 0x48,
        }
    }

    pub fn from_mode_code(code: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|b| b.mode_code() == code)
    }

    /// The word at B1 p[116..117] (§3.3).
    pub const fn status_code(self) -> u16 {
        match self {
            Baud::B9600 => 0x8067,
            Baud::B19200 => 0x8033,
            Baud::B38400 => 0x8019,
            Baud::B500000 => 0x8001,
        }
    }

    /// Accepts the GBX word or, like RL, just its low byte.
    pub fn from_status_code(code: u16) -> Option<Self> {
        Self::ALL.into_iter().find(|b| b.status_code() & 0xFF == code & 0xFF)
    }
}

/// Scan angle and resolution as sent in 0x3B and reported in BB / B1.
/// Raw wire values; [`ScanGeometry`] is the validated form.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Variant {
    pub angle_deg: u16,
    pub resolution_cdeg: u16,
}

/// A valid LMS 2xx variant (§3.5): 180° or 100°, 1°/0.5°/0.25° (0.25° only at 100°).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ScanGeometry {
    field_of_view_deg: u16,
    resolution_cdeg: u16,
}

impl ScanGeometry {
    /// The system's variant (docs/system.md §1): 180° at 0.5°, 361 beams.
    pub const DEFAULT: ScanGeometry = ScanGeometry { field_of_view_deg: 180, resolution_cdeg: 50 };

    pub fn new(field_of_view_deg: u16, resolution_cdeg: u16) -> Option<Self> {
        let ok =
            matches!((field_of_view_deg, resolution_cdeg), (180, 100) | (180, 50) | (100, 100) | (100, 50) | (100, 25));
        ok.then_some(Self { field_of_view_deg, resolution_cdeg })
    }

    /// From the config's `resolution_deg` (0.25/0.5/1.0) and `field_of_view_deg`.
    pub fn from_degrees(field_of_view_deg: u32, resolution_deg: f64) -> Option<Self> {
        let res = (resolution_deg * 100.0).round();
        if !(1.0..=100.0).contains(&res) || (res - resolution_deg * 100.0).abs() > 1e-6 {
            return None;
        }
        Self::new(u16::try_from(field_of_view_deg).ok()?, res as u16)
    }

    /// The variant whose complete scan has `n` values, if any (they are unique).
    pub fn from_value_count(n: usize) -> Option<Self> {
        [(180, 100), (180, 50), (100, 100), (100, 50), (100, 25)]
            .into_iter()
            .map(|(f, r)| Self { field_of_view_deg: f, resolution_cdeg: r })
            .find(|g| g.value_count() == n)
    }

    pub const fn field_of_view_deg(self) -> u16 {
        self.field_of_view_deg
    }

    pub const fn resolution_cdeg(self) -> u16 {
        self.resolution_cdeg
    }

    /// Values of a complete scan: fov/res + 1 (181, 361, 101, 201, 401).
    pub const fn value_count(self) -> usize {
        (self.field_of_view_deg as usize * 100) / self.resolution_cdeg as usize + 1
    }

    /// Mirror revolutions per complete scan (§4.4): 1° → 1, 0.5° → 2, 0.25° → 4.
    pub const fn interlace(self) -> u8 {
        (100 / self.resolution_cdeg) as u8
    }

    /// λ of beam 0 in 1/100° (docs/system.md §1: −90° for 180°; the 100° field
    /// covers 40°..140° of the 180° frame, §3.5, so −50°).
    pub const fn start_angle_cdeg(self) -> i16 {
        -(self.field_of_view_deg as i16) * 50
    }

    pub const fn variant(self) -> Variant {
        Variant { angle_deg: self.field_of_view_deg, resolution_cdeg: self.resolution_cdeg }
    }
}

impl Variant {
    pub fn geometry(self) -> Option<ScanGeometry> {
        ScanGeometry::new(self.angle_deg, self.resolution_cdeg)
    }
}

/// The measuring mode (config c[5], status p[102]): how many bits of each
/// value are distance and what the rest mean (§3.6 table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct MeasuringMode(pub u8);

impl MeasuringMode {
    /// Power-on default: 8 m / 80 m, 13 distance bits, bit 15 dazzle.
    pub const DEFAULT: MeasuringMode = MeasuringMode(0x00);

    /// Whether the LMS 2xx defines this code.
    pub fn is_known(self) -> bool {
        matches!(self.0, 0x00..=0x06 | 0x0F | 0x3F)
    }

    /// Number of low bits that carry the distance.
    pub fn distance_bits(self) -> u32 {
        match self.0 {
            0x00..=0x02 => 13,
            0x03 | 0x04 => 14,
            0x05 | 0x06 => 15,
            _ => 16,
        }
    }

    pub fn distance_mask(self) -> u16 {
        ((1u32 << self.distance_bits()) - 1) as u16
    }

    /// The bit that flags a dazzled beam, where the mode has one (mode 0x00, bit 15).
    pub fn dazzle_bit(self) -> Option<u16> {
        (self.0 == 0x00).then_some(0x8000)
    }

    /// Whether values in the distance field at or above `mask − 8` are the
    /// special codes of §4.2 (all distance modes; not reflectivity 0x3F, not
    /// the raw 16-bit 0x0F).
    pub fn has_special_codes(self) -> bool {
        self.distance_bits() < 16
    }
}

/// Unit of the values (count-word bits 14–15 and config c[6]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ValueUnit {
    Cm,
    Mm,
    /// Bits 14–15 = 10 or 11: no source defines them.
    Unknown(u8),
}

impl ValueUnit {
    pub fn range_unit(self) -> Option<RangeUnit> {
        match self {
            ValueUnit::Cm => Some(RangeUnit::Centimetre),
            ValueUnit::Mm => Some(RangeUnit::Millimetre),
            ValueUnit::Unknown(_) => None,
        }
    }

    /// Config c[6] / status p[122] byte.
    pub fn config_code(self) -> u8 {
        match self {
            ValueUnit::Cm => 0,
            ValueUnit::Mm => 1,
            ValueUnit::Unknown(c) => c,
        }
    }

    pub fn from_config_code(code: u8) -> Self {
        match code {
            0 => ValueUnit::Cm,
            1 => ValueUnit::Mm,
            c => ValueUnit::Unknown(c),
        }
    }

    /// Count-word bits 14–15.
    pub fn count_word_bits(self) -> u16 {
        match self {
            ValueUnit::Cm => 0,
            ValueUnit::Mm => 0x4000,
            ValueUnit::Unknown(c) => (u16::from(c) & 3) << 14,
        }
    }
}

/// Why bytes could not be framed as a telegram.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("telegram does not start with STX 0x02 (got 0x{0:02X})")]
    NoStx(u8),
    #[error("telegram of {0} bytes is shorter than the 7-byte minimum")]
    TooShort(usize),
    #[error("LEN {0} is outside 1..={MAX_LEN}")]
    LengthOutOfRange(usize),
    #[error("LEN {declared} needs {} bytes, got {actual}", declared + FRAME_OVERHEAD)]
    LengthMismatch { declared: usize, actual: usize },
    #[error("CRC mismatch: computed 0x{computed:04X}, telegram carries 0x{stored:04X}")]
    BadCrc { computed: u16, stored: u16 },
}

/// Why a telegram cannot be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    #[error("output buffer of {available} bytes is too small, {needed} needed")]
    BufferTooSmall { needed: usize, available: usize },
    #[error("LEN {0} exceeds the protocol's {MAX_LEN}")]
    TooLong(usize),
    #[error("{0}")]
    Invalid(&'static str),
}

/// A complete telegram whose framing and CRC were checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Telegram<'a> {
    bytes: &'a [u8],
}

/// Frames and checks one complete telegram: STX, LEN in range and equal to
/// the slice, CRC over STX..before-CRC (§1.1, §1.2).
pub fn parse_telegram(bytes: &[u8]) -> Result<Telegram<'_>, FrameError> {
    if bytes.len() < FRAME_OVERHEAD + 1 {
        return Err(FrameError::TooShort(bytes.len()));
    }
    if bytes[0] != STX {
        return Err(FrameError::NoStx(bytes[0]));
    }
    let declared = usize::from(u16::from_le_bytes([bytes[2], bytes[3]]));
    if declared == 0 || declared > MAX_LEN {
        return Err(FrameError::LengthOutOfRange(declared));
    }
    if declared + FRAME_OVERHEAD != bytes.len() {
        return Err(FrameError::LengthMismatch { declared, actual: bytes.len() });
    }
    let body_end = bytes.len() - 2;
    let stored = u16::from_le_bytes([bytes[body_end], bytes[body_end + 1]]);
    let computed = crc16(&bytes[..body_end]);
    if stored != computed {
        return Err(FrameError::BadCrc { computed, stored });
    }
    Ok(Telegram { bytes })
}

impl<'a> Telegram<'a> {
    /// Wraps bytes that the caller has already checked (the stream decoder).
    pub(crate) fn from_checked(bytes: &'a [u8]) -> Self {
        Self { bytes }
    }

    /// The whole telegram, STX to CRC.
    pub fn bytes(&self) -> &'a [u8] {
        self.bytes
    }

    pub fn address(&self) -> u8 {
        self.bytes[1]
    }

    /// Whether the address byte marks an LMS→host telegram.
    pub fn is_reply(&self) -> bool {
        self.address() & REPLY_ADDRESS_BIT != 0
    }

    /// CMD (request) or response code.
    pub fn command(&self) -> u8 {
        self.bytes[4]
    }

    /// Bytes after CMD up to the CRC: request data, or reply data + status.
    pub fn body(&self) -> &'a [u8] {
        &self.bytes[5..self.bytes.len() - 2]
    }

    pub fn crc(&self) -> u16 {
        let n = self.bytes.len();
        u16::from_le_bytes([self.bytes[n - 2], self.bytes[n - 1]])
    }
}

/// Writes `STX addr LEN command data CRC` into `out`; returns the length.
/// For replies `data` ends with the status byte.
pub fn encode_telegram(address: u8, command: u8, data: &[u8], out: &mut [u8]) -> Result<usize, EncodeError> {
    let len = 1 + data.len();
    if len > MAX_LEN {
        return Err(EncodeError::TooLong(len));
    }
    let total = len + FRAME_OVERHEAD;
    if out.len() < total {
        return Err(EncodeError::BufferTooSmall { needed: total, available: out.len() });
    }
    out[0] = STX;
    out[1] = address;
    out[2..4].copy_from_slice(&(len as u16).to_le_bytes());
    out[4] = command;
    out[5..5 + data.len()].copy_from_slice(data);
    let crc = crc16(&out[..total - 2]);
    out[total - 2..total].copy_from_slice(&crc.to_le_bytes());
    Ok(total)
}

// ---------------------------------------------------------------- requests

/// The operating modes of command 0x20 (§3.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModeSwitch<'a> {
    /// 0x00 + 8-byte password: needed before 0x77.
    Installation([u8; 8]),
    /// 0x10.
    Diagnostic,
    /// 0x24: stream every complete scan as B0.
    StreamAll,
    /// 0x25: values only on request (power-on default; stops streaming).
    OnRequest,
    /// 0x40/0x41/0x42/0x48: serial rate; A0 comes at the old rate.
    Baud(Baud),
    /// Any other mode byte with its parameters (0x20–0x2E, 0x50 …).
    Other { mode: u8, params: &'a [u8] },
}

/// Every host→LMS telegram (§3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request<'a> {
    /// 0x10: reset; replies 91 then, after the restart, 90 at 9600.
    Reset,
    SwitchMode(ModeSwitch<'a>),
    /// `30 01`: all values of one scan; reply B0.
    RequestScan,
    /// 0x30 with another sub-mode (unverified, §3.2).
    RequestValues {
        submode: u8,
        params: &'a [u8],
    },
    /// 0x31; reply B1.
    Status,
    /// 0x32; reply B2.
    Errors,
    /// 0x3A; reply BA.
    Type,
    /// 0x3B; reply BB.
    SetVariant(Variant),
    /// 0x74; reply F4.
    ReadConfig,
    /// 0x77 + configuration block (34 bytes); reply F7. Installation mode only.
    WriteConfig(&'a [u8]),
    /// Anything else, for the emulator's "incorrect command" path.
    Other {
        command: u8,
        data: &'a [u8],
    },
}

/// An encoded request held inline (no allocation).
#[derive(Clone, Copy)]
pub struct RequestFrame {
    bytes: [u8; MAX_REQUEST_BYTES],
    len: u8,
}

impl RequestFrame {
    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }
}

impl core::fmt::Debug for RequestFrame {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        for (i, b) in self.as_bytes().iter().enumerate() {
            if i > 0 {
                f.write_str(" ")?;
            }
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

impl<'a> Request<'a> {
    /// The command code.
    pub fn command(&self) -> u8 {
        match self {
            Request::Reset => command::RESET,
            Request::SwitchMode(_) => command::SWITCH_MODE,
            Request::RequestScan | Request::RequestValues { .. } => command::REQUEST_VALUES,
            Request::Status => command::STATUS,
            Request::Errors => command::ERRORS,
            Request::Type => command::TYPE,
            Request::SetVariant(_) => command::VARIANT,
            Request::ReadConfig => command::READ_CONFIG,
            Request::WriteConfig(_) => command::WRITE_CONFIG,
            Request::Other { command, .. } => *command,
        }
    }

    /// The response code the LMS answers this request with (§1.3); for a
    /// reset that is the 91 confirmation.
    pub fn expected_response(&self) -> u8 {
        match self {
            Request::Reset => response::RESET_CONFIRMED,
            r => r.command() | 0x80,
        }
    }

    /// Writes the data bytes after CMD into `out`; returns their count.
    fn write_data(&self, out: &mut [u8]) -> Result<usize, EncodeError> {
        let mut w = Writer { out, n: 0 };
        match *self {
            Request::Reset | Request::Status | Request::Errors | Request::Type | Request::ReadConfig => {}
            Request::SwitchMode(m) => match m {
                ModeSwitch::Installation(pw) => {
                    w.put(&[mode::INSTALLATION])?;
                    w.put(&pw)?;
                }
                ModeSwitch::Diagnostic => w.put(&[mode::DIAGNOSTIC])?,
                ModeSwitch::StreamAll => w.put(&[mode::STREAM_ALL])?,
                ModeSwitch::OnRequest => w.put(&[mode::ON_REQUEST])?,
                ModeSwitch::Baud(b) => w.put(&[b.mode_code()])?,
                ModeSwitch::Other { mode, params } => {
                    w.put(&[mode])?;
                    w.put(params)?;
                }
            },
            Request::RequestScan => w.put(&[SCAN_ALL_VALUES])?,
            Request::RequestValues { submode, params } => {
                w.put(&[submode])?;
                w.put(params)?;
            }
            Request::SetVariant(v) => {
                w.put(&v.angle_deg.to_le_bytes())?;
                w.put(&v.resolution_cdeg.to_le_bytes())?;
            }
            Request::WriteConfig(block) => w.put(block)?,
            Request::Other { data, .. } => w.put(data)?,
        }
        Ok(w.n)
    }

    /// Encodes the request to the LMS at `lms_address` into `out`.
    pub fn encode(&self, lms_address: u8, out: &mut [u8]) -> Result<usize, EncodeError> {
        let mut data = [0u8; MAX_LEN];
        let n = self.write_data(&mut data)?;
        encode_telegram(lms_address & !REPLY_ADDRESS_BIT, self.command(), &data[..n], out)
    }

    /// The encoded request as an inline frame (up to 48 bytes).
    pub fn frame(&self, lms_address: u8) -> Result<RequestFrame, EncodeError> {
        let mut f = RequestFrame { bytes: [0; MAX_REQUEST_BYTES], len: 0 };
        let n = self.encode(lms_address, &mut f.bytes)?;
        f.len = n as u8;
        Ok(f)
    }

    /// Interprets a host→LMS telegram. Unknown commands become
    /// [`Request::Other`]; known commands with a wrong data length are an error
    /// (the emulator answers them with 92).
    pub fn decode(t: &Telegram<'a>) -> Result<Self, RequestError> {
        if t.is_reply() {
            return Err(RequestError::NotARequest(t.address()));
        }
        let d = t.body();
        let cmd = t.command();
        let want = |n: usize| {
            if d.len() == n {
                Ok(())
            } else {
                Err(RequestError::DataLength { command: cmd, expected: n, actual: d.len() })
            }
        };
        Ok(match cmd {
            command::RESET => want(0).map(|_| Request::Reset)?,
            command::STATUS => want(0).map(|_| Request::Status)?,
            command::ERRORS => want(0).map(|_| Request::Errors)?,
            command::TYPE => want(0).map(|_| Request::Type)?,
            command::READ_CONFIG => want(0).map(|_| Request::ReadConfig)?,
            command::WRITE_CONFIG => Request::WriteConfig(d),
            command::VARIANT => {
                want(4)?;
                Request::SetVariant(Variant {
                    angle_deg: u16::from_le_bytes([d[0], d[1]]),
                    resolution_cdeg: u16::from_le_bytes([d[2], d[3]]),
                })
            }
            command::REQUEST_VALUES => match d {
                [SCAN_ALL_VALUES] => Request::RequestScan,
                [] => return Err(RequestError::DataLength { command: cmd, expected: 1, actual: 0 }),
                [sub, params @ ..] => Request::RequestValues { submode: *sub, params },
            },
            command::SWITCH_MODE => {
                let Some((&m, params)) = d.split_first() else {
                    return Err(RequestError::DataLength { command: cmd, expected: 1, actual: 0 });
                };
                let plain = |s: ModeSwitch<'a>| {
                    if params.is_empty() {
                        Ok(s)
                    } else {
                        Err(RequestError::DataLength { command: cmd, expected: 1, actual: d.len() })
                    }
                };
                Request::SwitchMode(match m {
                    mode::INSTALLATION => {
                        let pw: [u8; 8] = params.try_into().map_err(|_| RequestError::DataLength {
                            command: cmd,
                            expected: 9,
                            actual: d.len(),
                        })?;
                        ModeSwitch::Installation(pw)
                    }
                    mode::DIAGNOSTIC => plain(ModeSwitch::Diagnostic)?,
                    mode::STREAM_ALL => plain(ModeSwitch::StreamAll)?,
                    mode::ON_REQUEST => plain(ModeSwitch::OnRequest)?,
                    m => match Baud::from_mode_code(m) {
                        Some(b) => plain(ModeSwitch::Baud(b))?,
                        None => ModeSwitch::Other { mode: m, params },
                    },
                })
            }
            _ => Request::Other { command: cmd, data: d },
        })
    }
}

/// Why a host→LMS telegram is not a valid request.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum RequestError {
    #[error("address 0x{0:02X} marks an LMS→host telegram, not a request")]
    NotARequest(u8),
    #[error("command 0x{command:02X} needs {expected} data bytes, got {actual}")]
    DataLength { command: u8, expected: usize, actual: usize },
}

struct Writer<'o> {
    out: &'o mut [u8],
    n: usize,
}

impl Writer<'_> {
    fn put(&mut self, b: &[u8]) -> Result<(), EncodeError> {
        let end = self.n + b.len();
        if end > self.out.len() {
            return Err(EncodeError::BufferTooSmall { needed: end, available: self.out.len() });
        }
        self.out[self.n..end].copy_from_slice(b);
        self.n = end;
        Ok(())
    }
}

// ----------------------------------------------------------------- replies

/// Result byte of A0 (§3.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModeSwitchResult {
    Accepted,
    WrongPassword,
    DeviceFault,
    Unknown(u8),
}

impl ModeSwitchResult {
    pub fn from_code(c: u8) -> Self {
        match c {
            0 => Self::Accepted,
            1 => Self::WrongPassword,
            2 => Self::DeviceFault,
            c => Self::Unknown(c),
        }
    }

    pub fn code(self) -> u8 {
        match self {
            Self::Accepted => 0,
            Self::WrongPassword => 1,
            Self::DeviceFault => 2,
            Self::Unknown(c) => c,
        }
    }
}

/// Health judged from the status byte (§1.4): bits 0–2, 6, 7; bit 4 ignored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StatusByte(pub u8);

impl StatusByte {
    /// 0 ok, 1 info, 2 warning, 3 error, 4 fatal.
    pub fn severity(self) -> u8 {
        self.0 & 0x07
    }
    pub fn restart(self) -> bool {
        self.0 & 0x20 != 0
    }
    pub fn implausible(self) -> bool {
        self.0 & 0x40 != 0
    }
    pub fn pollution(self) -> bool {
        self.0 & 0x80 != 0
    }
    /// No error/fatal severity and no implausible-values flag.
    pub fn is_healthy(self) -> bool {
        self.severity() < 3 && !self.implausible()
    }
}

/// A B0 measured-value reply (§4): count word, n values, optional
/// real-time index, status.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScanTelegram<'a> {
    count_word: u16,
    values: &'a [u8],
    realtime_index: Option<u8>,
    status: u8,
}

impl<'a> ScanTelegram<'a> {
    pub fn count_word(&self) -> u16 {
        self.count_word
    }
    /// Bits 0–9.
    pub fn value_count(&self) -> usize {
        usize::from(self.count_word & 0x03FF)
    }
    /// Bits 11–12: raster offset 0/0.25/0.5/0.75°.
    pub fn partial_index(&self) -> u8 {
        ((self.count_word >> 11) & 0x3) as u8
    }
    /// Bit 13: one revolution of an interlaced set (mode 0x2A).
    pub fn is_partial(&self) -> bool {
        self.count_word & 0x2000 != 0
    }
    /// Bits 14–15.
    pub fn unit(&self) -> ValueUnit {
        match self.count_word >> 14 {
            0 => ValueUnit::Cm,
            1 => ValueUnit::Mm,
            c => ValueUnit::Unknown(c as u8),
        }
    }
    /// The raw 16-bit value `j` (distance + flag bits). Panics if `j` is out of range.
    pub fn raw_value(&self, j: usize) -> u16 {
        u16::from_le_bytes([self.values[2 * j], self.values[2 * j + 1]])
    }
    /// All raw values in beam order.
    pub fn raw_values(&self) -> impl ExactSizeIterator<Item = u16> + 'a {
        self.values.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]]))
    }
    /// The value bytes as on the wire (2 per value, little-endian).
    pub fn value_bytes(&self) -> &'a [u8] {
        self.values
    }
    /// Present when the config enables real-time indices (c[4] & 0x02).
    pub fn realtime_index(&self) -> Option<u8> {
        self.realtime_index
    }
    pub fn status(&self) -> u8 {
        self.status
    }
}

/// A B1 status reply (§3.3): accessors at STB/RL's offsets `p[i]` (p[0] = B1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StatusTelegram<'a> {
    data: &'a [u8],
    status: u8,
}

impl<'a> StatusTelegram<'a> {
    fn p(&self, i: usize) -> u8 {
        self.data[i - 1]
    }
    fn word(&self, i: usize) -> u16 {
        u16::from_le_bytes([self.p(i), self.p(i + 1)])
    }
    /// The 152 data bytes (p[1..=152]).
    pub fn data(&self) -> &'a [u8] {
        self.data
    }
    /// p[1..7], ASCII (e.g. `V02.10 `).
    pub fn software_version(&self) -> &'a [u8] {
        &self.data[0..7]
    }
    /// p[8]: 0x25 on request, 0x24 streaming, 0x00 installation.
    pub fn operating_mode(&self) -> u8 {
        self.p(8)
    }
    /// p[9]: 0 = OK.
    pub fn device_status(&self) -> u8 {
        self.p(9)
    }
    /// p[67..68].
    pub fn motor_revolutions(&self) -> u16 {
        self.word(67)
    }
    /// p[102].
    pub fn measuring_mode(&self) -> MeasuringMode {
        MeasuringMode(self.p(102))
    }
    /// p[107..110].
    pub fn variant(&self) -> Variant {
        Variant { angle_deg: self.word(107), resolution_cdeg: self.word(109) }
    }
    /// p[116..117].
    pub fn baud_code(&self) -> u16 {
        self.word(116)
    }
    pub fn baud(&self) -> Option<Baud> {
        Baud::from_status_code(self.baud_code())
    }
    /// p[119]: 1 = the rate survives a power cycle.
    pub fn permanent_baud(&self) -> bool {
        self.p(119) != 0
    }
    /// p[120].
    pub fn lms_address(&self) -> u8 {
        self.p(120)
    }
    /// p[122].
    pub fn unit(&self) -> ValueUnit {
        ValueUnit::from_config_code(self.p(122))
    }
    /// p[124..130], ASCII.
    pub fn boot_version(&self) -> &'a [u8] {
        &self.data[123..130]
    }
    pub fn status(&self) -> u8 {
        self.status
    }
}

/// The configuration block (§3.6), as in F4 / F7 / 0x77. Older firmware
/// sends 32 bytes (RL), so the length comes from the telegram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConfigView<'a>(pub &'a [u8]);

impl<'a> ConfigView<'a> {
    pub fn bytes(&self) -> &'a [u8] {
        self.0
    }
    /// c[4]: 0x01 high availability, 0x02 real-time indices, 0x04 dazzle-no-effect.
    pub fn availability(&self) -> u8 {
        self.0[4]
    }
    pub fn realtime_indices(&self) -> bool {
        self.availability() & 0x02 != 0
    }
    /// c[5].
    pub fn measuring_mode(&self) -> MeasuringMode {
        MeasuringMode(self.0[5])
    }
    /// c[6].
    pub fn unit(&self) -> ValueUnit {
        ValueUnit::from_config_code(self.0[6])
    }
    /// The block as the fixed 34-byte array 0x77 sends, if it has that size.
    pub fn to_block(&self) -> Option<[u8; CONFIG_BLOCK_BYTES]> {
        self.0.try_into().ok()
    }
}

/// Byte offsets inside the configuration block.
pub mod config_offset {
    pub const AVAILABILITY: usize = 4;
    pub const MEASURING_MODE: usize = 5;
    pub const UNIT: usize = 6;
}

/// Every LMS→host telegram (§1.3, §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reply<'a> {
    /// A0.
    ModeSwitched { result: ModeSwitchResult, status: u8 },
    /// B0.
    Scan(ScanTelegram<'a>),
    /// B1.
    Status(StatusTelegram<'a>),
    /// B2: `(type, code)` pairs.
    Errors { entries: &'a [u8], status: u8 },
    /// BA: ASCII type string.
    Type { type_string: &'a [u8], status: u8 },
    /// BB: `accepted` = 01; the variant now in effect.
    Variant { accepted: bool, variant: Variant, status: u8 },
    /// F4.
    Config { block: ConfigView<'a>, status: u8 },
    /// F7: `accepted` = 01; the block now in effect.
    ConfigWritten { accepted: bool, block: ConfigView<'a>, status: u8 },
    /// 90: sent unprompted at power-on and after a reset.
    PowerOn { type_string: &'a [u8], status: u8 },
    /// 91.
    ResetConfirmed { status: u8 },
    /// 92: "incorrect command" (the NACK telegram).
    IncorrectCommand { status: u8 },
    /// Any other response code (B5, B6, B7, BF, C4 …), undecoded.
    Other { command: u8, data: &'a [u8], status: u8 },
}

/// Why a framed LMS→host telegram does not decode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ReplyError {
    #[error("address 0x{0:02X} is a host→LMS address, not a reply")]
    NotAReply(u8),
    #[error("reply 0x{command:02X} has {actual} bytes after CMD, needs {expected}")]
    Length { command: u8, expected: usize, actual: usize },
    #[error("B0 count word says {values} values ({} bytes + status), telegram has {actual} bytes after CMD", 2 + 2 * values)]
    ScanLength { values: usize, actual: usize },
}

impl<'a> Reply<'a> {
    pub fn command(&self) -> u8 {
        match self {
            Reply::ModeSwitched { .. } => response::MODE_SWITCHED,
            Reply::Scan(_) => response::SCAN,
            Reply::Status(_) => response::STATUS,
            Reply::Errors { .. } => response::ERRORS,
            Reply::Type { .. } => response::TYPE,
            Reply::Variant { .. } => response::VARIANT,
            Reply::Config { .. } => response::CONFIG,
            Reply::ConfigWritten { .. } => response::CONFIG_WRITTEN,
            Reply::PowerOn { .. } => response::POWER_ON,
            Reply::ResetConfirmed { .. } => response::RESET_CONFIRMED,
            Reply::IncorrectCommand { .. } => response::INCORRECT_COMMAND,
            Reply::Other { command, .. } => *command,
        }
    }

    /// The status byte (last byte before the CRC).
    pub fn status(&self) -> u8 {
        match *self {
            Reply::Scan(s) => s.status,
            Reply::Status(s) => s.status,
            Reply::ModeSwitched { status, .. }
            | Reply::Errors { status, .. }
            | Reply::Type { status, .. }
            | Reply::Variant { status, .. }
            | Reply::Config { status, .. }
            | Reply::ConfigWritten { status, .. }
            | Reply::PowerOn { status, .. }
            | Reply::ResetConfirmed { status }
            | Reply::IncorrectCommand { status }
            | Reply::Other { status, .. } => status,
        }
    }

    /// Decodes a framed, CRC-checked LMS→host telegram.
    pub fn decode(t: &Telegram<'a>) -> Result<Self, ReplyError> {
        if !t.is_reply() {
            return Err(ReplyError::NotAReply(t.address()));
        }
        let cmd = t.command();
        let body = t.body();
        let need = |n: usize| {
            if body.len() == n {
                Ok(())
            } else {
                Err(ReplyError::Length { command: cmd, expected: n, actual: body.len() })
            }
        };
        let at_least = |n: usize| {
            if body.len() >= n {
                Ok(())
            } else {
                Err(ReplyError::Length { command: cmd, expected: n, actual: body.len() })
            }
        };
        // Every reply has at least the status byte (reply LEN ≥ 2).
        at_least(1)?;
        let (data, status) = body.split_at(body.len() - 1);
        let status = status[0];
        Ok(match cmd {
            response::MODE_SWITCHED => {
                need(2)?;
                Reply::ModeSwitched { result: ModeSwitchResult::from_code(data[0]), status }
            }
            response::SCAN => {
                at_least(3)?;
                let count_word = u16::from_le_bytes([data[0], data[1]]);
                let n = usize::from(count_word & 0x03FF);
                let values_end = 2 + 2 * n;
                let realtime_index = match data.len().checked_sub(values_end) {
                    Some(0) => None,
                    Some(1) => Some(data[values_end]),
                    _ => return Err(ReplyError::ScanLength { values: n, actual: body.len() }),
                };
                Reply::Scan(ScanTelegram { count_word, values: &data[2..values_end], realtime_index, status })
            }
            response::STATUS => {
                need(STATUS_DATA_BYTES + 1)?;
                Reply::Status(StatusTelegram { data, status })
            }
            response::ERRORS => {
                if data.len() % 2 != 0 {
                    return Err(ReplyError::Length { command: cmd, expected: data.len() + 2, actual: body.len() });
                }
                Reply::Errors { entries: data, status }
            }
            response::TYPE => Reply::Type { type_string: data, status },
            response::POWER_ON => Reply::PowerOn { type_string: data, status },
            response::VARIANT => {
                need(6)?;
                Reply::Variant {
                    accepted: data[0] == 1,
                    variant: Variant {
                        angle_deg: u16::from_le_bytes([data[1], data[2]]),
                        resolution_cdeg: u16::from_le_bytes([data[3], data[4]]),
                    },
                    status,
                }
            }
            response::CONFIG => {
                // c[0..=6] must exist for the accessors; the rest varies by firmware.
                at_least(8)?;
                Reply::Config { block: ConfigView(data), status }
            }
            response::CONFIG_WRITTEN => {
                at_least(9)?;
                Reply::ConfigWritten { accepted: data[0] == 1, block: ConfigView(&data[1..]), status }
            }
            response::RESET_CONFIRMED => {
                need(1)?;
                Reply::ResetConfirmed { status }
            }
            // GBX/RL: LEN = 2; tolerate extra bytes some firmware may add.
            response::INCORRECT_COMMAND => Reply::IncorrectCommand { status },
            _ => Reply::Other { command: cmd, data, status },
        })
    }

    /// Encodes the reply from the LMS at `lms_address` (0x80 is added).
    pub fn encode(&self, lms_address: u8, out: &mut [u8]) -> Result<usize, EncodeError> {
        let mut data = [0u8; MAX_LEN];
        let mut w = Writer { out: &mut data, n: 0 };
        match *self {
            Reply::ModeSwitched { result, .. } => w.put(&[result.code()])?,
            Reply::Scan(s) => {
                w.put(&s.count_word.to_le_bytes())?;
                w.put(s.values)?;
                if let Some(i) = s.realtime_index {
                    w.put(&[i])?;
                }
            }
            Reply::Status(s) => w.put(s.data)?,
            Reply::Errors { entries, .. } => w.put(entries)?,
            Reply::Type { type_string, .. } | Reply::PowerOn { type_string, .. } => w.put(type_string)?,
            Reply::Variant { accepted, variant, .. } => {
                w.put(&[u8::from(accepted)])?;
                w.put(&variant.angle_deg.to_le_bytes())?;
                w.put(&variant.resolution_cdeg.to_le_bytes())?;
            }
            Reply::Config { block, .. } => w.put(block.0)?,
            Reply::ConfigWritten { accepted, block, .. } => {
                w.put(&[u8::from(accepted)])?;
                w.put(block.0)?;
            }
            Reply::ResetConfirmed { .. } | Reply::IncorrectCommand { .. } => {}
            Reply::Other { data: d, .. } => w.put(d)?,
        }
        w.put(&[self.status()])?;
        let n = w.n;
        encode_telegram(lms_address | REPLY_ADDRESS_BIT, self.command(), &data[..n], out)
    }
}

impl<'a> StatusTelegram<'a> {
    /// A status view over 152 data bytes (for encoding).
    pub fn new(data: &'a [u8; STATUS_DATA_BYTES], status: u8) -> Self {
        Self { data, status }
    }
}

/// Encodes a B0 reply straight from values (the virtual device and the
/// offline simulator): count word = n | unit bits, values little-endian.
pub fn encode_scan_reply(
    lms_address: u8,
    unit: ValueUnit,
    values: &[u16],
    realtime_index: Option<u8>,
    status: u8,
    out: &mut [u8],
) -> Result<usize, EncodeError> {
    if values.len() > MAX_SCAN_VALUES {
        return Err(EncodeError::Invalid("more than 401 values in a B0 reply"));
    }
    let len = 1 + 2 + 2 * values.len() + usize::from(realtime_index.is_some()) + 1;
    let total = len + FRAME_OVERHEAD;
    if out.len() < total {
        return Err(EncodeError::BufferTooSmall { needed: total, available: out.len() });
    }
    out[0] = STX;
    out[1] = lms_address | REPLY_ADDRESS_BIT;
    out[2..4].copy_from_slice(&(len as u16).to_le_bytes());
    out[4] = response::SCAN;
    let count_word = values.len() as u16 | unit.count_word_bits();
    out[5..7].copy_from_slice(&count_word.to_le_bytes());
    let mut i = 7;
    for v in values {
        out[i..i + 2].copy_from_slice(&v.to_le_bytes());
        i += 2;
    }
    if let Some(rt) = realtime_index {
        out[i] = rt;
        i += 1;
    }
    out[i] = status;
    i += 1;
    let crc = crc16(&out[..i]);
    out[i..i + 2].copy_from_slice(&crc.to_le_bytes());
    Ok(i + 2)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace().map(|h| u8::from_str_radix(h, 16).unwrap()).collect()
    }

    #[test]
    fn crc_of_the_manual_status_request() {
        // docs/lms2xx-protocol.md §1.2 example 1: 02 00 01 00 31 → CRC 0x1215.
        assert_eq!(crc16(&hex("02 00 01 00 31")), 0x1215);
    }

    #[test]
    fn crc_rejects_the_published_wrong_telegrams() {
        // §1.2 negative cases: both must fail.
        for t in ["02 00 0A 00 20 00 53 49 43 4B 5F 4C 4D 53 5F B2", "02 00 02 00 20 48 50 08"] {
            assert!(matches!(parse_telegram(&hex(t)), Err(FrameError::BadCrc { .. })), "{t}");
        }
    }

    #[test]
    fn installation_request_matches_mrpt_bytes() {
        let f = Request::SwitchMode(ModeSwitch::Installation(DEFAULT_PASSWORD)).frame(0).unwrap();
        assert_eq!(f.as_bytes(), hex("02 00 0A 00 20 00 53 49 43 4B 5F 4C 4D 53 BE C5").as_slice());
    }

    #[test]
    fn geometry_table_of_section_3_5() {
        let cases = [(180, 100, 181, 1), (180, 50, 361, 2), (100, 100, 101, 1), (100, 50, 201, 2), (100, 25, 401, 4)];
        for (fov, res, n, il) in cases {
            let g = ScanGeometry::new(fov, res).unwrap();
            assert_eq!((g.value_count(), g.interlace()), (n, il));
            assert_eq!(ScanGeometry::from_value_count(n), Some(g));
        }
        assert_eq!(ScanGeometry::new(180, 25), None);
        assert_eq!(ScanGeometry::from_degrees(180, 0.5), Some(ScanGeometry::DEFAULT));
        assert_eq!(ScanGeometry::DEFAULT.start_angle_cdeg(), -9000);
        assert_eq!(ScanGeometry::new(100, 25).unwrap().start_angle_cdeg(), -5000);
    }

    #[test]
    fn measuring_mode_masks() {
        assert_eq!(MeasuringMode(0x00).distance_mask(), 0x1FFF);
        assert_eq!(MeasuringMode(0x03).distance_mask(), 0x3FFF);
        assert_eq!(MeasuringMode(0x06).distance_mask(), 0x7FFF);
        assert_eq!(MeasuringMode(0x0F).distance_mask(), 0xFFFF);
        assert!(!MeasuringMode(0x3F).has_special_codes());
    }

    #[test]
    fn reply_round_trips_through_encode_and_decode() {
        let block = [7u8; CONFIG_BLOCK_BYTES];
        let status_data = [0x33u8; STATUS_DATA_BYTES];
        let replies = [
            Reply::ModeSwitched { result: ModeSwitchResult::WrongPassword, status: 0x10 },
            Reply::Variant { accepted: true, variant: Variant { angle_deg: 100, resolution_cdeg: 25 }, status: 0x10 },
            Reply::Config { block: ConfigView(&block), status: 0x10 },
            Reply::ConfigWritten { accepted: true, block: ConfigView(&block), status: 0x10 },
            Reply::Status(StatusTelegram::new(&status_data, 0x10)),
            Reply::Type { type_string: b"LMS291;S05", status: 0x10 },
            Reply::PowerOn { type_string: b"LMS291;S05", status: 0x10 },
            Reply::ResetConfirmed { status: 0x10 },
            Reply::IncorrectCommand { status: 0x10 },
            Reply::Errors { entries: &[0x03, 0x29], status: 0x12 },
        ];
        for r in replies {
            let mut out = [0u8; MAX_TELEGRAM_BYTES];
            let n = r.encode(0, &mut out).unwrap();
            let t = parse_telegram(&out[..n]).unwrap();
            assert_eq!(Reply::decode(&t).unwrap(), r);
        }
    }

    #[test]
    fn short_replies_are_errors_not_panics() {
        // 91 and 92 carry only the status byte, so they are not in this list.
        for cmd in [0xA0u8, 0xB0, 0xB1, 0xBB, 0xF4, 0xF7] {
            let mut out = [0u8; 16];
            let n = encode_telegram(0x80, cmd, &[0x10], &mut out).unwrap();
            let t = parse_telegram(&out[..n]).unwrap();
            assert!(Reply::decode(&t).is_err(), "0x{cmd:02X}");
        }
    }

    #[test]
    fn b0_with_wrong_length_is_rejected() {
        // count word says 3 values, only 2 present.
        let mut out = [0u8; 32];
        let n = encode_telegram(0x80, 0xB0, &[3, 0, 1, 0, 2, 0, 0x10], &mut out).unwrap();
        let t = parse_telegram(&out[..n]).unwrap();
        assert_eq!(Reply::decode(&t), Err(ReplyError::ScanLength { values: 3, actual: 7 }));
    }

    #[test]
    fn b0_realtime_index_is_recognised() {
        let mut out = [0u8; 32];
        let n = encode_scan_reply(0, ValueUnit::Cm, &[100, 200], Some(0x42), 0x10, &mut out).unwrap();
        let t = parse_telegram(&out[..n]).unwrap();
        let Reply::Scan(s) = Reply::decode(&t).unwrap() else { panic!() };
        assert_eq!(s.realtime_index(), Some(0x42));
        assert_eq!(s.raw_values().collect::<Vec<_>>(), vec![100, 200]);
    }

    #[test]
    fn request_decode_rejects_wrong_lengths() {
        let mut out = [0u8; 16];
        let n = encode_telegram(0, command::VARIANT, &[0xB4, 0x00, 0x32], &mut out).unwrap();
        let t = parse_telegram(&out[..n]).unwrap();
        assert!(matches!(Request::decode(&t), Err(RequestError::DataLength { command: 0x3B, expected: 4, actual: 3 })));
    }

    #[test]
    fn frame_errors_name_the_problem() {
        assert_eq!(parse_telegram(&[2, 0, 1]), Err(FrameError::TooShort(3)));
        assert_eq!(parse_telegram(&hex("03 00 01 00 31 15 12")), Err(FrameError::NoStx(3)));
        assert_eq!(parse_telegram(&hex("02 00 FF FF 31 15 12")), Err(FrameError::LengthOutOfRange(0xFFFF)));
        assert_eq!(
            parse_telegram(&hex("02 00 02 00 31 15 12")),
            Err(FrameError::LengthMismatch { declared: 2, actual: 7 })
        );
    }
}
