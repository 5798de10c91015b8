//! The pan/tilt turntable (docs/system.md §2) and its motion programs.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::validate::{Validate, Violations};

/// Hardware limits of the table (docs/system.md §2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TurntableLimits {
    pub pan_min_deg: f64,
    pub pan_max_deg: f64,
    pub pitch_min_deg: f64,
    pub pitch_max_deg: f64,
    pub pan_max_speed_dps: f64,
    pub pitch_max_speed_dps: f64,
    /// Acceleration used for every speed change, deg/s² (finite: steppers stall otherwise).
    pub accel_dps2: f64,
    /// Table motion per motor pulse: 1.8°/step, 10× microstepping, gear 180.
    pub deg_per_pulse: f64,
    /// Gear play between motor and table, degrees (docs/system.md §2: the 0.01°
    /// repeatability is backlash). The controller's angle bookkeeping models it.
    pub backlash_deg: f64,
}

impl Default for TurntableLimits {
    fn default() -> Self {
        Self {
            pan_min_deg: -150.0,
            pan_max_deg: 150.0,
            pitch_min_deg: -50.0,
            pitch_max_deg: 15.0,
            pan_max_speed_dps: 16.0,
            pitch_max_speed_dps: 8.0,
            accel_dps2: 80.0,
            deg_per_pulse: 0.001,
            backlash_deg: 0.01,
        }
    }
}

impl TurntableLimits {
    pub fn pan_in_range(&self, deg: f64) -> bool {
        deg.is_finite() && deg >= self.pan_min_deg && deg <= self.pan_max_deg
    }
    pub fn pitch_in_range(&self, deg: f64) -> bool {
        deg.is_finite() && deg >= self.pitch_min_deg && deg <= self.pitch_max_deg
    }
}

/// One segment of a motion program (docs/interfaces.md `[[turntable]]`). Programs
/// run their segments in order and then repeat the last one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum TurntableSegment {
    /// Hold (pan, pitch).
    Hold { pan_deg: f64, pitch_deg: f64, duration_s: f64 },
    /// Pitch back and forth between the limits at a fixed pan.
    Nod {
        pan_deg: f64,
        pitch_min_deg: f64,
        pitch_max_deg: f64,
        duration_s: f64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        speed_dps: Option<f64>,
    },
    /// Pan back and forth between the limits at a fixed pitch.
    Sweep {
        pitch_deg: f64,
        pan_min_deg: f64,
        pan_max_deg: f64,
        duration_s: f64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        speed_dps: Option<f64>,
    },
}

impl TurntableSegment {
    pub fn duration_s(&self) -> f64 {
        match *self {
            Self::Hold { duration_s, .. } | Self::Nod { duration_s, .. } | Self::Sweep { duration_s, .. } => duration_s,
        }
    }

    /// The segment's speed after clamping to the hardware maximum of its
    /// axis (docs/interfaces.md: speeds default to and are clamped to the maxima).
    pub fn clamped_speed_dps(&self, limits: &TurntableLimits) -> f64 {
        match *self {
            Self::Hold { .. } => 0.0,
            Self::Nod { speed_dps, .. } => {
                speed_dps.unwrap_or(limits.pitch_max_speed_dps).min(limits.pitch_max_speed_dps)
            }
            Self::Sweep { speed_dps, .. } => {
                speed_dps.unwrap_or(limits.pan_max_speed_dps).min(limits.pan_max_speed_dps)
            }
        }
    }

    /// Checks the segment's angles against the limits (angles outside are an
    /// error; speeds are clamped, so only non-positive speeds are errors).
    pub fn check(&self, limits: &TurntableLimits, v: &mut Violations) {
        let pan = |v: &mut Violations, k: &str, x: f64| {
            if !limits.pan_in_range(x) {
                v.push(k, format!("{x}° is outside the pan limits [{}, {}]", limits.pan_min_deg, limits.pan_max_deg));
            }
        };
        let pitch = |v: &mut Violations, k: &str, x: f64| {
            if !limits.pitch_in_range(x) {
                v.push(
                    k,
                    format!("{x}° is outside the pitch limits [{}, {}]", limits.pitch_min_deg, limits.pitch_max_deg),
                );
            }
        };
        match *self {
            Self::Hold { pan_deg, pitch_deg, .. } => {
                pan(v, "pan_deg", pan_deg);
                pitch(v, "pitch_deg", pitch_deg);
            }
            Self::Nod { pan_deg, pitch_min_deg, pitch_max_deg, speed_dps, .. } => {
                pan(v, "pan_deg", pan_deg);
                pitch(v, "pitch_min_deg", pitch_min_deg);
                pitch(v, "pitch_max_deg", pitch_max_deg);
                if pitch_min_deg > pitch_max_deg {
                    v.push("pitch_min_deg", "must be ≤ pitch_max_deg");
                }
                if let Some(s) = speed_dps {
                    v.positive("speed_dps", s);
                }
            }
            Self::Sweep { pitch_deg, pan_min_deg, pan_max_deg, speed_dps, .. } => {
                pitch(v, "pitch_deg", pitch_deg);
                pan(v, "pan_min_deg", pan_min_deg);
                pan(v, "pan_max_deg", pan_max_deg);
                if pan_min_deg > pan_max_deg {
                    v.push("pan_min_deg", "must be ≤ pan_max_deg");
                }
                if let Some(s) = speed_dps {
                    v.positive("speed_dps", s);
                }
            }
        }
        v.positive("duration_s", self.duration_s());
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TurntableConfig {
    /// Serial device of the motion controller.
    pub device: PathBuf,
    /// Baud rate of the motion controller link.
    pub baud: u32,
    /// Controller tick and `TurntableState` publication rate, Hz (≥ 200).
    pub state_rate_hz: f64,
    /// How long to wait for one acknowledgement, ms.
    pub ack_timeout_ms: u64,
    /// Silence after which the controller counts as lost (DEVICE_LOST), ms.
    pub lost_after_ms: u64,
    /// How often a lost controller's port is opened again, ms.
    pub reconnect_ms: u64,
    pub limits: TurntableLimits,
    /// The program run at start (scanner pitched to −45°, looking ahead).
    pub program: Vec<TurntableSegment>,
}

impl Default for TurntableConfig {
    fn default() -> Self {
        Self {
            device: PathBuf::from("/dev/ttyUSB1"),
            baud: 230_400,
            state_rate_hz: 200.0,
            ack_timeout_ms: 20,
            lost_after_ms: 200,
            reconnect_ms: 500,
            limits: TurntableLimits::default(),
            program: vec![TurntableSegment::Hold { pan_deg: 0.0, pitch_deg: -45.0, duration_s: 1.0 }],
        }
    }
}

impl Validate for TurntableConfig {
    fn validate(&self, v: &mut Violations) {
        v.range("state_rate_hz", self.state_rate_hz, 200.0, 2000.0);
        v.one_of("baud", self.baud, &crate::limits::STANDARD_BAUDS);
        v.range("ack_timeout_ms", self.ack_timeout_ms as f64, 1.0, 1000.0);
        v.range("lost_after_ms", self.lost_after_ms as f64, self.ack_timeout_ms as f64, 60_000.0);
        v.range("reconnect_ms", self.reconnect_ms as f64, 10.0, 60_000.0);
        let l = &self.limits;
        v.section("limits", |v| {
            v.range("pan_min_deg", l.pan_min_deg, -150.0, 150.0);
            v.range("pan_max_deg", l.pan_max_deg, -150.0, 150.0);
            v.range("pitch_min_deg", l.pitch_min_deg, -50.0, 15.0);
            v.range("pitch_max_deg", l.pitch_max_deg, -50.0, 15.0);
            v.range("pan_max_speed_dps", l.pan_max_speed_dps, 0.001, 16.0);
            v.range("pitch_max_speed_dps", l.pitch_max_speed_dps, 0.001, 8.0);
            v.range("accel_dps2", l.accel_dps2, 0.01, 10_000.0);
            // From a geared microstep (1e-5°) to a direct-drive full step (1.8°).
            v.range("deg_per_pulse", l.deg_per_pulse, 1e-5, 2.0);
            v.range("backlash_deg", l.backlash_deg, 0.0, 1.0);
            if l.pan_min_deg >= l.pan_max_deg {
                v.push("pan_min_deg", "must be < pan_max_deg");
            }
            if l.pitch_min_deg >= l.pitch_max_deg {
                v.push("pitch_min_deg", "must be < pitch_max_deg");
            }
        });
        if self.program.is_empty() {
            v.push("program", "needs at least one segment");
        }
        for (i, seg) in self.program.iter().enumerate() {
            v.section(&format!("program[{i}]"), |v| seg.check(l, v));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn violations(c: &TurntableConfig) -> String {
        let mut v = Violations::default();
        c.validate(&mut v);
        v.into_result("t").err().map(|e| e.to_string()).unwrap_or_default()
    }

    #[test]
    fn defaults_are_system_md() {
        let c = TurntableConfig::default();
        assert_eq!(violations(&c), "");
        assert_eq!(c.limits.deg_per_pulse, 0.001);
        assert_eq!(c.limits.backlash_deg, 0.01);
        assert_eq!((c.limits.pan_min_deg, c.limits.pan_max_deg), (-150.0, 150.0));
        assert_eq!((c.limits.pitch_min_deg, c.limits.pitch_max_deg), (-50.0, 15.0));
    }

    #[test]
    fn bad_values_name_their_keys() {
        let mut c = TurntableConfig { baud: 12_345, ..Default::default() };
        c.limits.backlash_deg = -0.1;
        c.limits.pan_min_deg = 20.0;
        c.limits.pan_max_deg = 10.0;
        c.program = vec![TurntableSegment::Nod {
            pan_deg: 0.0,
            pitch_min_deg: -60.0,
            pitch_max_deg: 10.0,
            duration_s: 1.0,
            speed_dps: Some(0.0),
        }];
        let e = violations(&c);
        for key in
            ["baud", "limits.backlash_deg", "limits.pan_min_deg", "program[0].pitch_min_deg", "program[0].speed_dps"]
        {
            assert!(e.contains(key), "{key} missing from {e}");
        }
    }

    #[test]
    fn segments_parse_from_scenario_toml() {
        #[derive(Deserialize)]
        struct Doc {
            turntable: Vec<TurntableSegment>,
        }
        let doc: Doc = toml::from_str(
            "[[turntable]]\nkind = \"nod\"\npan_deg = 0.0\npitch_min_deg = -50.0\npitch_max_deg = 10.0\nduration_s = 40.0\n\
             [[turntable]]\nkind = \"sweep\"\npitch_deg = -30.0\npan_min_deg = -90.0\npan_max_deg = 90.0\nduration_s = 30.0\nspeed_dps = 20.0\n",
        )
        .unwrap();
        let l = TurntableLimits::default();
        assert_eq!(doc.turntable[0].clamped_speed_dps(&l), 8.0);
        assert_eq!(doc.turntable[1].clamped_speed_dps(&l), 16.0);
        let bad: Result<Doc, _> = toml::from_str(
            "[[turntable]]\nkind = \"hold\"\npan_deg = 0.0\npitch_deg = 0.0\nduration_s = 1.0\npich = 2\n",
        );
        assert!(bad.err().unwrap().to_string().contains("pich"));
    }
}
