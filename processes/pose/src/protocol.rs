//! Serial protocol of the robot base: wheel odometry, fibre-optic gyro and
//! tilt sensor, streamed by the base at 100 Hz (docs/system.md §4: pose from dead
//! reckoning).
//!
//! Framing is `tilt3d_turntable::serial_line`: `$<body>*<CRC-16 hex>\n`,
//! printable ASCII, resynchronising at every `$`. Default link 115 200 baud
//! 8N1 ([`DEFAULT_BAUD`]; a sample is ≤ 80 bytes, 8 kB/s at 100 Hz).
//!
//! The stream is one-way: the host never writes.
//!
//! # Base → host
//!
//! `B,<seq>,<device_time_us>,<distance_dmm>,<heading_mdeg>,<yaw_rate_mdps>,<pitch_mdeg>,<roll_mdeg>,<status_hex>`
//!
//! | field | unit | meaning |
//! |-------|------|---------|
//! | `seq` | – | `u32`, +1 per sample, wraps; a gap is a lost sample |
//! | `device_time_us` | µs | the base's clock (since its power-up) at which every value below was sampled |
//! | `distance_dmm` | 0.1 mm | signed cumulative distance of the locomotion centre along the body's x axis (mean of the wheels; backwards negative), 0 at power-up |
//! | `heading_mdeg` | 0.001° | gyro heading, counter-clockwise, wrapped to [−180°, 180°); its zero is wherever the gyro started |
//! | `yaw_rate_mdps` | 0.001°/s | gyro rate, counter-clockwise positive |
//! | `pitch_mdeg` | 0.001° | tilt sensor pitch α, nose up positive |
//! | `roll_mdeg` | 0.001° | tilt sensor roll φ against the horizontal plane (Eq. 7 turns it into φ′) |
//! | `status_hex` | – | [`base_status`] bits |

use tilt3d_shared_types::wrap_deg;
use tilt3d_turntable::serial_line::{FieldError, Fields, FrameBuf};

/// Default baud rate of the base link.
pub const DEFAULT_BAUD: u32 = 115_200;

/// Bits of [`BaseSample::status`].
pub mod base_status {
    /// A wheel encoder reported an error: `distance_dmm` is not to be trusted.
    pub const ODOMETRY_FAULT: u32 = 1 << 0;
    /// The gyro reported an error: heading and rate are not to be trusted.
    pub const GYRO_FAULT: u32 = 1 << 1;
    /// The tilt sensor reported an error: pitch and roll are not to be trusted.
    pub const TILT_FAULT: u32 = 1 << 2;
}

/// One sample of the base's sensors, in natural units.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BaseSample {
    pub seq: u32,
    pub device_time_us: u64,
    pub distance_m: f64,
    pub heading_deg: f64,
    pub yaw_rate_dps: f64,
    pub pitch_deg: f64,
    pub roll_deg: f64,
    pub status: u32,
}

/// A sample that cannot be encoded or a body that is not a sample.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SampleError {
    #[error(transparent)]
    Field(#[from] FieldError),
    #[error("{0} is not finite")]
    NonFinite(&'static str),
    #[error("{0} is outside its wire range")]
    OutOfRange(&'static str),
}

fn quantise(name: &'static str, v: f64, per_unit: f64, limit: f64) -> Result<i64, SampleError> {
    if !v.is_finite() {
        return Err(SampleError::NonFinite(name));
    }
    let q = (v * per_unit).round();
    if q.abs() > limit {
        return Err(SampleError::OutOfRange(name));
    }
    Ok(q as i64)
}

impl BaseSample {
    /// The sample as a frame (values rounded to the wire units).
    pub fn encode(&self) -> Result<FrameBuf, SampleError> {
        let dist = quantise("distance_m", self.distance_m, 1e4, 1e15)?;
        let heading = quantise("heading_deg", wrap_deg(self.heading_deg), 1e3, 180_000.0)?.min(179_999);
        let rate = quantise("yaw_rate_dps", self.yaw_rate_dps, 1e3, 1e9)?;
        let pitch = quantise("pitch_deg", self.pitch_deg, 1e3, 180_000.0)?;
        let roll = quantise("roll_deg", self.roll_deg, 1e3, 180_000.0)?;
        Ok(FrameBuf::from_body(format_args!(
            "B,{},{},{dist},{heading},{rate},{pitch},{roll},{:X}",
            self.seq, self.device_time_us, self.status
        ))
        .expect("sample bodies fit a frame: every field is bounded above"))
    }

    /// Parses a frame body.
    pub fn parse(body: &[u8]) -> Result<Self, SampleError> {
        let (tag, mut f) = Fields::new(body);
        if tag != "B" {
            return Err(FieldError::UnknownTag(tag.to_string()).into());
        }
        let seq = f.int("seq")?;
        let device_time_us = f.int("device_time_us")?;
        let dist: i64 = f.int("distance_dmm")?;
        let heading: i32 = f.int("heading_mdeg")?;
        let rate: i64 = f.int("yaw_rate_mdps")?;
        let pitch: i32 = f.int("pitch_mdeg")?;
        let roll: i32 = f.int("roll_mdeg")?;
        let status = f.hex("status")?;
        f.end()?;
        if !(-180_000..180_000).contains(&heading) {
            return Err(SampleError::OutOfRange("heading_mdeg"));
        }
        for (name, v) in [("pitch_mdeg", pitch), ("roll_mdeg", roll)] {
            if !(-180_000..=180_000).contains(&v) {
                return Err(SampleError::OutOfRange(name));
            }
        }
        Ok(Self {
            seq,
            device_time_us,
            distance_m: dist as f64 * 1e-4,
            heading_deg: f64::from(heading) * 1e-3,
            yaw_rate_dps: rate as f64 * 1e-3,
            pitch_deg: f64::from(pitch) * 1e-3,
            roll_deg: f64::from(roll) * 1e-3,
            status,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use tilt3d_turntable::serial_line::{Decoded, LineDecoder};

    fn frames(bytes: &[u8]) -> Vec<BaseSample> {
        let mut d = LineDecoder::new();
        let mut v = Vec::new();
        for &b in bytes {
            if let Some(Decoded::Frame(body)) = d.push(b) {
                v.push(BaseSample::parse(body).unwrap());
            }
        }
        v
    }

    fn sample() -> impl Strategy<Value = BaseSample> {
        (
            any::<u32>(),
            0u64..1 << 50,
            -1e5f64..1e5,
            -180.0f64..180.0,
            -500.0f64..500.0,
            -90.0f64..90.0,
            -90.0f64..90.0,
            0u32..8,
        )
            .prop_map(|(seq, t, d, h, r, p, ro, st)| BaseSample {
                seq,
                device_time_us: t,
                distance_m: d,
                heading_deg: h,
                yaw_rate_dps: r,
                pitch_deg: p,
                roll_deg: ro,
                status: st,
            })
    }

    #[test]
    fn wire_text_is_in_the_documented_units() {
        let s = BaseSample {
            seq: 3,
            device_time_us: 10_000,
            distance_m: 1.23456,
            heading_deg: 190.0,
            yaw_rate_dps: -2.5,
            pitch_deg: 1.5,
            roll_deg: -0.25,
            status: base_status::TILT_FAULT,
        };
        let f = s.encode().unwrap();
        assert!(f.as_bytes().starts_with(b"$B,3,10000,12346,-170000,-2500,1500,-250,4*"), "{f:?}");
    }

    #[test]
    fn nan_is_refused_by_the_encoder() {
        let s = BaseSample { pitch_deg: f64::NAN, ..Default::default() };
        assert_eq!(s.encode().unwrap_err(), SampleError::NonFinite("pitch_deg"));
    }

    #[test]
    fn out_of_range_fields_are_refused_by_the_parser() {
        assert_eq!(BaseSample::parse(b"B,1,1,0,180000,0,0,0,0"), Err(SampleError::OutOfRange("heading_mdeg")));
        assert_eq!(BaseSample::parse(b"B,1,1,0,0,0,0,200000,0"), Err(SampleError::OutOfRange("roll_mdeg")));
        assert!(matches!(BaseSample::parse(b"B,1,1,0,0,0,0,0"), Err(SampleError::Field(FieldError::Missing { .. }))));
    }

    proptest! {
        #[test]
        fn samples_round_trip_within_quantisation_through_garbage(
            samples in proptest::collection::vec(sample(), 1..6),
            junk in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..40), 6),
        ) {
            let mut stream = Vec::new();
            for (s, j) in samples.iter().zip(&junk) {
                stream.extend_from_slice(j);
                stream.extend_from_slice(s.encode().unwrap().as_bytes());
            }
            let got = frames(&stream);
            prop_assert_eq!(got.len(), samples.len());
            for (g, s) in got.iter().zip(&samples) {
                prop_assert_eq!(g.seq, s.seq);
                prop_assert_eq!(g.device_time_us, s.device_time_us);
                prop_assert_eq!(g.status, s.status);
                prop_assert!((g.distance_m - s.distance_m).abs() <= 0.5e-4 + 1e-9);
                prop_assert!(wrap_deg(g.heading_deg - s.heading_deg).abs() <= 1e-3);
                prop_assert!((g.yaw_rate_dps - s.yaw_rate_dps).abs() <= 0.5e-3 + 1e-9);
                prop_assert!((g.pitch_deg - s.pitch_deg).abs() <= 0.5e-3 + 1e-9);
                prop_assert!((g.roll_deg - s.roll_deg).abs() <= 0.5e-3 + 1e-9);
            }
        }
    }
}
