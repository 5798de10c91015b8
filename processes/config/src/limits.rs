//! The one set of physical bounds every value read from a file or a flag is
//! checked against: finite, within the robot's world, within the hardware.
//! Config sections use them through [`crate::Violations`]; dataset parsers,
//! export readers and command-line flags through [`check_in`] and
//! [`parse_in`], so every refusal names the input and prints numbers short
//! ([`crate::validate::Num`]).

use crate::validate::Num;

/// How far from the map origin anything may be, m. The grid indexes cells
/// up to 2³⁰ from the origin; at its finest cell (0.005 m) that is 5 368 km,
/// so 1 000 km keeps every accepted position mappable.
pub const WORLD_LIMIT_M: f64 = 1.0e6;
/// Grid cell sizes the mapper accepts, m (`grid.cell_m`).
pub const CELL_M: (f64, f64) = (0.005, 1.0);
/// Height quantisation steps the mapper accepts, m (`grid.height_step_m`).
pub const HEIGHT_STEP_M: (f64, f64) = (0.001, 0.5);
/// Line rates a serial port here can be set to (termios standard rates).
pub const STANDARD_BAUDS: [u32; 9] = [9_600, 19_200, 38_400, 57_600, 115_200, 230_400, 460_800, 500_000, 921_600];
/// The rates an LMS2xx can be switched to (lms2xx-protocol, command 0x20).
pub const LMS_BAUDS: [u32; 4] = [9_600, 19_200, 38_400, 500_000];
/// A stream's rate limit over the bridge (Zenoh keys and ROS 2 topics), Hz;
/// 0 = not forwarded. Above the fastest stream (200 Hz turntable states).
pub const RATE_HZ: (f64, f64) = (0.0, 1000.0);
/// A turntable or scanner angle, degrees: beyond a full turn it is a unit error.
pub const ANGLE_DEG: (f64, f64) = (-360.0, 360.0);

/// A value outside its physical range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{what} = {} is outside [{}, {}]", Num(*.value), Num(*.lo), Num(*.hi))]
pub struct OutOfRange {
    pub what: String,
    pub value: f64,
    pub lo: f64,
    pub hi: f64,
}

/// `value` if it is finite and within `[lo, hi]`; otherwise an error naming `what`.
pub fn check_in(what: impl Into<String>, value: f64, lo: f64, hi: f64) -> Result<f64, OutOfRange> {
    if value.is_finite() && (lo..=hi).contains(&value) {
        Ok(value)
    } else {
        Err(OutOfRange { what: what.into(), value, lo, hi })
    }
}

/// A world position (x, y in m) within [`WORLD_LIMIT_M`].
pub fn check_world_xy(what: &str, x_m: f64, y_m: f64) -> Result<(), OutOfRange> {
    check_in(format!("{what} x"), x_m, -WORLD_LIMIT_M, WORLD_LIMIT_M)?;
    check_in(format!("{what} y"), y_m, -WORLD_LIMIT_M, WORLD_LIMIT_M)?;
    Ok(())
}

/// A command-line number within `[lo, hi]` (for clap's `value_parser`):
/// `--flag -1` is read as a number, not as an unknown flag.
pub fn parse_in(text: &str, lo: f64, hi: f64) -> Result<f64, String> {
    let v: f64 = text.trim().parse().map_err(|_| format!("{text:?} is not a number"))?;
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{} is outside [{}, {}]", Num(v), Num(lo), Num(hi)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_refuse_non_finite_and_far_values_naming_them() {
        assert_eq!(check_in("tilt", 12.5, -90.0, 90.0), Ok(12.5));
        let e = check_in("line 3 tilt", 1e300, -90.0, 90.0).unwrap_err().to_string();
        assert_eq!(e, "line 3 tilt = 1e300 is outside [-90, 90]");
        assert!(check_in("x", f64::NAN, -1.0, 1.0).is_err());
        assert!(check_world_xy("start", 6e7, 0.0).unwrap_err().to_string().contains("start x = 6e7"));
        assert!(check_world_xy("start", 100.0, -5.0).is_ok());
        assert_eq!(parse_in("-1", -5.0, 5.0), Ok(-1.0));
        assert!(parse_in("1e300", -5.0, 5.0).unwrap_err().contains("1e300"));
        assert!(parse_in("abc", 0.0, 1.0).is_err());
    }
}
