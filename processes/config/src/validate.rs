//! Validation with errors that name the dotted key.

use std::fmt;
use std::path::PathBuf;

/// A configuration that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config file {path}: {message}")]
    Read { path: PathBuf, message: String },
    /// Syntax, unknown key, wrong type or missing key; the message from
    /// `toml` names the key, the line and the column.
    #[error("invalid config {origin}: {message}")]
    Parse { origin: String, message: String },
    #[error("invalid config {origin}:\n{violations}")]
    Invalid { origin: String, violations: String },
}

/// Collects every out-of-range value with its dotted key.
#[derive(Debug, Default)]
pub struct Violations {
    prefix: Vec<String>,
    found: Vec<String>,
}

impl Violations {
    /// Runs `f` with `name` pushed onto the key path.
    pub fn section(&mut self, name: &str, f: impl FnOnce(&mut Self)) {
        self.prefix.push(name.to_string());
        f(self);
        self.prefix.pop();
    }

    /// The dotted path of `key` under the current section.
    pub fn key(&self, key: &str) -> String {
        let mut s = self.prefix.join(".");
        if !s.is_empty() && !key.is_empty() && !key.starts_with('[') {
            s.push('.');
        }
        s.push_str(key);
        s
    }

    /// Records that `key` is wrong, with the reason.
    pub fn push(&mut self, key: &str, reason: impl fmt::Display) {
        let k = self.key(key);
        self.found.push(format!("  {k}: {reason}"));
    }

    /// `key` must be a finite number in `[lo, hi]`.
    pub fn range(&mut self, key: &str, value: f64, lo: f64, hi: f64) {
        if !value.is_finite() || value < lo || value > hi {
            self.push(key, format!("{} is outside [{}, {}]", Num(value), Num(lo), Num(hi)));
        }
    }

    /// `key` must be finite and > 0.
    pub fn positive(&mut self, key: &str, value: f64) {
        if !value.is_finite() || value <= 0.0 {
            self.push(key, format!("{} must be a finite number > 0", Num(value)));
        }
    }

    /// `key` must be one of `allowed`.
    pub fn one_of<T: PartialEq + fmt::Display>(&mut self, key: &str, value: T, allowed: &[T]) {
        if !allowed.contains(&value) {
            let list: Vec<String> = allowed.iter().map(ToString::to_string).collect();
            self.push(key, format!("{value} is not one of {}", list.join(", ")));
        }
    }

    pub fn is_empty(&self) -> bool {
        self.found.is_empty()
    }

    pub fn into_result(self, origin: &str) -> Result<(), ConfigError> {
        if self.found.is_empty() {
            Ok(())
        } else {
            Err(ConfigError::Invalid { origin: origin.to_string(), violations: self.found.join("\n") })
        }
    }
}

/// A configuration section that checks its own values.
pub trait Validate {
    fn validate(&self, v: &mut Violations);
}

/// A number as a person reads it in an error: `1e300`, not 301 digits;
/// `0.5` and `40` as they are.
#[derive(Debug, Clone, Copy)]
pub struct Num(pub f64);

impl fmt::Display for Num {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let a = self.0.abs();
        if self.0.is_finite() && a != 0.0 && !(1e-4..1e7).contains(&a) {
            write!(f, "{:e}", self.0)
        } else {
            write!(f, "{}", self.0)
        }
    }
}

#[cfg(test)]
mod num_tests {
    use super::Num;

    #[test]
    fn extreme_numbers_print_short() {
        assert_eq!(Num(1e300).to_string(), "1e300");
        assert_eq!(Num(-2.5e-12).to_string(), "-2.5e-12");
        assert_eq!(Num(0.5).to_string(), "0.5");
        assert_eq!(Num(40.0).to_string(), "40");
        assert_eq!(Num(f64::NAN).to_string(), "NaN");
    }
}
