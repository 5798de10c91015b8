//! Scanner geometry on the robot (docs/system.md §4, Eq. 2).

use serde::{Deserialize, Serialize};

use crate::validate::{Validate, Violations};

/// Frames: O_r on the wheel-contact plane; pan axis O_1 at `d0_m` above it;
/// the scanner centre O₂ at `d1_m` along z₁ and `d2_m` along x₁ from O_1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MountConfig {
    /// Pan-axis height above the wheel-contact plane, metres (not given in
    /// the original design: measure it on the robot).
    pub d0_m: f64,
    /// Scanner centre above the pan axis frame, metres (original: 2.5 cm).
    pub d1_m: f64,
    /// Scanner centre forward of the pan axis, metres (original: 7.5 cm).
    pub d2_m: f64,
}

impl Default for MountConfig {
    fn default() -> Self {
        Self { d0_m: 0.60, d1_m: 0.025, d2_m: 0.075 }
    }
}

impl Validate for MountConfig {
    fn validate(&self, v: &mut Violations) {
        v.range("d0_m", self.d0_m, 0.0, 5.0);
        v.range("d1_m", self.d1_m, -1.0, 1.0);
        v.range("d2_m", self.d2_m, -1.0, 1.0);
    }
}
