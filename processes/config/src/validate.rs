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
            self.push(key, format!("{value} is outside [{lo}, {hi}]"));
        }
    }

    /// `key` must be finite and > 0.
    pub fn positive(&mut self, key: &str, value: f64) {
        if !value.is_finite() || value <= 0.0 {
            self.push(key, format!("{value} must be a finite number > 0"));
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
