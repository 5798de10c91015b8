//! The LMS291 driver's settings (docs/system.md §1, docs/lms2xx-protocol.md).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::validate::{Validate, Violations};

/// How scans are acquired.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AcquisitionMode {
    /// The host asks for each scan (`30 01`) on its 40 ms cycle (docs/system.md §1).
    Query,
    /// The scanner streams every scan (`20 24`, 37.5 Hz at 0.5°).
    Continuous,
}

/// Units the scanner is switched to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ScannerUnit {
    Cm,
    Mm,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScannerConfig {
    /// Serial device (or the virtual LMS291's symlink).
    pub device: PathBuf,
    /// Operating baud rate after the switch from 9600: 9600, 19200, 38400,
    /// or 500000 (RS-422 only; the 25 Hz cycle needs it).
    pub baud: u32,
    /// 0.25, 0.5 or 1.0 degrees (0.25 only with the 100° field).
    pub resolution_deg: f64,
    /// 100 or 180 degrees.
    pub field_of_view_deg: u32,
    pub unit: ScannerUnit,
    pub mode: AcquisitionMode,
    /// Host query cycle, ms (docs/system.md §1: 40 ms).
    pub cycle_ms: u32,
    /// Time for the lone ACK byte after a request, ms (protocol §2: 60 ms + margin).
    pub ack_timeout_ms: u32,
    /// Default time for a reply telegram, ms (1 s; mode switches use 3 s).
    pub reply_timeout_ms: u32,
    /// Tries per request before the device counts as gone.
    pub retries: u32,
    /// Backoff between reconnection attempts, ms: doubles from min to max.
    pub reconnect_min_ms: u32,
    pub reconnect_max_ms: u32,
    /// Fixed delay inside the scanner between the last beam and the first
    /// byte on the wire, µs (timestamp model).
    pub response_latency_us: u32,
    /// Silence inside a telegram after which it counts as cut short, ms
    /// (sicktoolbox: 35 ms; docs/lms2xx-protocol.md §2). 20 byte times at the
    /// line rate are added.
    pub inter_byte_timeout_ms: u32,
    /// Set the port's low-latency mode (`ASYNC_LOW_LATENCY`, as `setserial
    /// low_latency`): a USB adapter then forwards bytes within ~1 ms instead
    /// of its 16 ms latency timer. A port without the setting (a pty) gets
    /// one warning.
    pub low_latency: bool,
}

impl Default for ScannerConfig {
    fn default() -> Self {
        Self {
            device: PathBuf::from("/dev/ttyUSB0"),
            baud: 500_000,
            resolution_deg: 0.5,
            field_of_view_deg: 180,
            unit: ScannerUnit::Cm,
            mode: AcquisitionMode::Query,
            cycle_ms: 40,
            ack_timeout_ms: 100,
            reply_timeout_ms: 1000,
            retries: 3,
            reconnect_min_ms: 50,
            reconnect_max_ms: 2000,
            response_latency_us: 0,
            inter_byte_timeout_ms: 35,
            low_latency: false,
        }
    }
}

impl Validate for ScannerConfig {
    fn validate(&self, v: &mut Violations) {
        v.one_of("baud", self.baud, &crate::limits::LMS_BAUDS);
        if ![0.25, 0.5, 1.0].contains(&self.resolution_deg) {
            v.push("resolution_deg", format!("{} is not one of 0.25, 0.5, 1.0", self.resolution_deg));
        }
        v.one_of("field_of_view_deg", self.field_of_view_deg, &[100, 180]);
        if self.resolution_deg == 0.25 && self.field_of_view_deg != 100 {
            v.push("resolution_deg", "0.25 is only available with field_of_view_deg = 100");
        }
        v.range("cycle_ms", f64::from(self.cycle_ms), 10.0, 1000.0);
        v.range("ack_timeout_ms", f64::from(self.ack_timeout_ms), 10.0, 5000.0);
        v.range("reply_timeout_ms", f64::from(self.reply_timeout_ms), 50.0, 30_000.0);
        v.range("retries", f64::from(self.retries), 1.0, 10.0);
        v.range("reconnect_min_ms", f64::from(self.reconnect_min_ms), 1.0, 60_000.0);
        v.range("inter_byte_timeout_ms", f64::from(self.inter_byte_timeout_ms), 5.0, 5000.0);
        if self.reconnect_max_ms < self.reconnect_min_ms {
            v.push("reconnect_max_ms", "must be ≥ reconnect_min_ms");
        }
        if self.device.as_os_str().is_empty() {
            v.push("device", "must name a serial device");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn violations(c: &ScannerConfig) -> String {
        let mut v = Violations::default();
        v.section("scanner", |v| c.validate(v));
        v.into_result("t").map(|_| String::new()).unwrap_or_else(|e| e.to_string())
    }

    #[test]
    fn defaults_follow_the_protocol() {
        let c = ScannerConfig::default();
        assert_eq!((c.baud, c.field_of_view_deg, c.resolution_deg, c.cycle_ms), (500_000, 180, 0.5, 40));
        assert_eq!(c.inter_byte_timeout_ms, 35);
        assert_eq!(violations(&c), "");
    }

    #[test]
    fn bad_values_name_their_key() {
        let c = ScannerConfig { inter_byte_timeout_ms: 1, resolution_deg: 0.25, ..ScannerConfig::default() };
        let e = violations(&c);
        assert!(e.contains("scanner.inter_byte_timeout_ms"), "{e}");
        assert!(e.contains("scanner.resolution_deg"), "{e}");
    }
}
