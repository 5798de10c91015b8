//! Dynamic adaptive filter, DAF (docs/system.md §7, Eq. 9–11).
//!
//! For range ρ_{i,j} (scan i, beam j) the four cross neighbours of Eq. 10 are
//! ρ_{i−1,j}, ρ_{i+1,j}, ρ_{i,j−1}, ρ_{i,j+1}; Eq. 9 takes
//! Δρ_min = min |ρ_neighbour − ρ_{i,j}| and the beam is rejected when
//! Δρ_min > δ(ρ, v) = σ(ρ) + (|v_target| + |v_robot|)/25 (Eq. 11, cm, cm/s).
//!
//! Which neighbours exist (documented behaviour, tested in this module):
//! - values ≥ 8192 (no echo, decision 1) are never accepted and are no
//!   neighbour: there is no range to compare with;
//! - scan edges: beam 0 has no j−1, the last beam no j+1;
//! - the first scan of a run, and the first scan after a sequence gap, has no
//!   i−1; the last scan before a gap, and the one flushed at the end, no i+1.
//!   Scans are neighbours only when their `seq` is consecutive and their beam
//!   layout (count, start angle, resolution) is identical, so a gap never
//!   makes the filter compare non-neighbours;
//! - Δρ_min is the minimum over the neighbours that exist. A return with no
//!   neighbour at all cannot be confirmed by anything and is rejected: an
//!   isolated return among no-echo beams is what pulse noise (docs/system.md §6.2)
//!   looks like.
//!
//! Trade-off (measured in `tests/daf_tradeoff.rs`, table in
//! `examples/daf_tradeoff.rs`): with Gaussian noise σ, clean ranges on a
//! smooth surface fail at δ = σ / 2σ / 3σ about 10 % / 1.2 % / 0.07 % of the
//! time, while a mixed pixel halfway between two surfaces ≥ 20 cm apart and
//! pulse noise fail at every δ below a quarter of the depth jump. The defaults
//! follow from that curve: with the scene still the noise is σ_static and
//! δ = σ_static (1 cm) accepts losing ~10 % of clean returns (a static scene
//! is re-observed every scan, so this costs density, not coverage) to remove
//! ~98 % of mixed pixels (experiment 1); anything moving uses σ_system = 3σ,
//! where clean losses are < 0.1 %, plus the speed term of Eq. 11.

use tilt3d_config::{DafConfig, SigmaPolicy};

/// σ_static of the range table (docs/system.md §1), cm, for range `d_cm`.
pub fn sigma_static_cm(d_cm: f64) -> f64 {
    if d_cm <= 500.0 {
        1.0
    } else if d_cm <= 1000.0 {
        1.2
    } else if d_cm <= 2000.0 {
        1.35
    } else if d_cm <= 4000.0 {
        1.7
    } else {
        1.8
    }
}

/// σ_system = 3·σ_static (docs/system.md §1), cm.
pub fn sigma_system_cm(d_cm: f64) -> f64 {
    3.0 * sigma_static_cm(d_cm)
}

/// Eq. 11: δ = σ + (|v_target| + |v_robot|) / 25, cm (speeds in cm/s).
pub fn delta_cm(sigma_cm: f64, v_target_cmps: f64, v_robot_cmps: f64) -> f64 {
    sigma_cm + (v_target_cmps.abs() + v_robot_cmps.abs()) / 25.0
}

/// How the robot and table move at a beam's time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// |v_robot|, cm/s.
    pub robot_speed_cmps: f64,
    pub robot_yaw_rate_dps: f64,
    pub pan_rate_dps: f64,
    pub pitch_rate_dps: f64,
}

impl Motion {
    pub const STILL: Motion =
        Motion { robot_speed_cmps: 0.0, robot_yaw_rate_dps: 0.0, pan_rate_dps: 0.0, pitch_rate_dps: 0.0 };
}

/// Eq. 11 with the σ policy of [`DafConfig`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DafThreshold {
    cfg: DafConfig,
}

impl DafThreshold {
    pub fn new(cfg: &DafConfig) -> Self {
        Self { cfg: *cfg }
    }

    /// Robot and table both still (the `still_*` thresholds of `[daf]`).
    pub fn is_still(&self, m: &Motion) -> bool {
        self.robot_still(m) && self.table_still(m)
    }

    fn robot_still(&self, m: &Motion) -> bool {
        m.robot_speed_cmps.abs() < self.cfg.still_speed_cmps && m.robot_yaw_rate_dps.abs() < self.cfg.still_rate_dps
    }

    fn table_still(&self, m: &Motion) -> bool {
        m.pan_rate_dps.abs() < self.cfg.still_rate_dps && m.pitch_rate_dps.abs() < self.cfg.still_rate_dps
    }

    /// δ(ρ, v) in cm for a range of `range_cm` under `motion`.
    pub fn delta_cm(&self, range_cm: f64, motion: &Motion) -> f64 {
        let still = self.robot_still(motion) && self.table_still(motion);
        let sigma = match self.cfg.sigma {
            SigmaPolicy::Static => sigma_static_cm(range_cm),
            SigmaPolicy::System => sigma_system_cm(range_cm),
            SigmaPolicy::Auto if still => sigma_static_cm(range_cm),
            SigmaPolicy::Auto => sigma_system_cm(range_cm),
        };
        // A fully still scene with a fixed target has no v_target term
        // (docs/system.md §7 worked value δ = 1 cm) unless configured otherwise.
        let v_target = if still && !self.cfg.v_target_when_still { 0.0 } else { self.cfg.v_target_cmps };
        delta_cm(sigma, v_target, motion.robot_speed_cmps)
    }
}

/// Eq. 9–10 for one beam: Δρ_min over the neighbours that exist (NaN =
/// absent), or `None` when there is none.
pub fn min_neighbour_difference_cm(centre_cm: f32, neighbours: [f32; 4]) -> Option<f32> {
    let mut best = f32::INFINITY;
    for n in neighbours {
        // NaN compares false: absent neighbours drop out.
        let d = (n - centre_cm).abs();
        if d < best {
            best = d;
        }
    }
    best.is_finite().then_some(best)
}

/// The DAF verdict of one beam.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DafVerdict {
    Accept,
    /// No range (≥ 8192 code): decision 1.
    NoEcho,
    /// Δρ_min > δ, or no neighbour to confirm it: decision 2.
    Reject,
}

/// Judges beam `j` of scan `cur` against its cross neighbours; `prev`/`next`
/// are `None` when scan i∓1 is not a neighbour (first scan, gap, flush).
/// Ranges in cm, NaN for no echo.
pub fn judge_beam(prev: Option<&[f32]>, cur: &[f32], next: Option<&[f32]>, j: usize, delta_cm: f64) -> DafVerdict {
    let c = cur[j];
    if c.is_nan() {
        return DafVerdict::NoEcho;
    }
    let left = if j > 0 { cur[j - 1] } else { f32::NAN };
    let right = cur.get(j + 1).copied().unwrap_or(f32::NAN);
    let up = prev.and_then(|p| p.get(j).copied()).unwrap_or(f32::NAN);
    let down = next.and_then(|n| n.get(j).copied()).unwrap_or(f32::NAN);
    match min_neighbour_difference_cm(c, [up, down, left, right]) {
        Some(d) if f64::from(d) <= delta_cm => DafVerdict::Accept,
        _ => DafVerdict::Reject,
    }
}

/// Converts a raw range word to cm, NaN for the no-echo codes (≥ 8192, in
/// either unit: the codes are the same 13-bit words, docs/system.md §1).
pub fn range_word_to_cm(word: u16, millimetres: bool) -> f32 {
    if word >= tilt3d_shared_types::NO_ECHO_MIN {
        f32::NAN
    } else if millimetres {
        f32::from(word) / 10.0
    } else {
        f32::from(word)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq11_worked_values() {
        // Moving: ρ = 400 cm, v_target = 100, v_robot = 25 cm/s → δ = 3 + 125/25 = 8 cm.
        let t = DafThreshold::new(&DafConfig::default());
        let moving = Motion { robot_speed_cmps: 25.0, ..Motion::STILL };
        assert_eq!(t.delta_cm(400.0, &moving), 8.0);
        // Still robot, fixed target: δ = 1 cm.
        assert_eq!(t.delta_cm(400.0, &Motion::STILL), 1.0);
        // Rotating table, still robot, fixed target (v_target = 0): δ = 3 cm.
        let fixed = DafThreshold::new(&DafConfig { v_target_cmps: 0.0, ..DafConfig::default() });
        let rotating = Motion { pan_rate_dps: 16.0, ..Motion::STILL };
        assert_eq!(fixed.delta_cm(400.0, &rotating), 3.0);
        // The bare formula.
        assert_eq!(delta_cm(3.0, 100.0, -25.0), 8.0);
    }

    #[test]
    fn sigma_table_bands() {
        assert_eq!(sigma_static_cm(500.0), 1.0);
        assert_eq!(sigma_static_cm(500.1), 1.2);
        assert_eq!(sigma_static_cm(1500.0), 1.35);
        assert_eq!(sigma_static_cm(3000.0), 1.7);
        assert_eq!(sigma_static_cm(8000.0), 1.8);
        assert!((sigma_system_cm(3000.0) - 5.1).abs() < 1e-12);
        let s = DafThreshold::new(&DafConfig { sigma: SigmaPolicy::System, ..DafConfig::default() });
        assert_eq!(s.delta_cm(100.0, &Motion::STILL), 3.0);
        let st = DafThreshold::new(&DafConfig { sigma: SigmaPolicy::Static, ..DafConfig::default() });
        assert_eq!(st.delta_cm(100.0, &Motion { robot_speed_cmps: 50.0, ..Motion::STILL }), 1.0 + 150.0 / 25.0);
        let when_still = DafThreshold::new(&DafConfig { v_target_when_still: true, ..DafConfig::default() });
        assert_eq!(when_still.delta_cm(100.0, &Motion::STILL), 5.0);
    }

    #[test]
    fn no_echo_is_never_accepted_nor_a_neighbour() {
        assert!(range_word_to_cm(8192, false).is_nan());
        assert!(range_word_to_cm(u16::MAX, true).is_nan());
        assert_eq!(range_word_to_cm(8191, false), 8191.0);
        let cur = [100.0, f32::NAN, 100.0];
        assert_eq!(judge_beam(None, &cur, None, 1, 1e9), DafVerdict::NoEcho);
        // Beam 0's only in-scan neighbour is a no-echo: it is compared with nothing
        // but the other scans.
        let prev = [100.5, 100.0, 100.0];
        assert_eq!(judge_beam(Some(&prev), &cur, None, 0, 1.0), DafVerdict::Accept);
        assert_eq!(judge_beam(None, &cur, None, 0, 1.0), DafVerdict::Reject, "no neighbour at all");
    }

    #[test]
    fn edges_use_the_neighbours_that_exist() {
        let cur = [200.0, 200.5, 230.0, 231.0];
        assert_eq!(judge_beam(None, &cur, None, 0, 1.0), DafVerdict::Accept);
        assert_eq!(judge_beam(None, &cur, None, 3, 1.0), DafVerdict::Accept);
        let next = [250.0, 250.0, 250.0, 240.0];
        assert_eq!(judge_beam(None, &[200.0, 220.0, 230.0, 231.0], Some(&next), 0, 1.0), DafVerdict::Reject);
    }

    #[test]
    fn an_isolated_spike_is_rejected_and_its_neighbours_are_not() {
        let prev = [300.0f32; 5];
        let next = [300.5f32; 5];
        let cur = [300.0, 299.5, 150.0, 300.0, 300.5];
        assert_eq!(judge_beam(Some(&prev), &cur, Some(&next), 2, 3.0), DafVerdict::Reject);
        for j in [0, 1, 3, 4] {
            assert_eq!(judge_beam(Some(&prev), &cur, Some(&next), j, 3.0), DafVerdict::Accept, "beam {j}");
        }
    }

    #[test]
    fn boundary_is_inclusive() {
        // Reject only if Δρ_min > δ (Eq. 11): equal is kept.
        assert_eq!(judge_beam(None, &[100.0, 103.0], None, 0, 3.0), DafVerdict::Accept);
        assert_eq!(judge_beam(None, &[100.0, 103.5], None, 0, 3.0), DafVerdict::Reject);
    }
}
