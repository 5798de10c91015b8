//! Mapping-core parameters (docs/system.md §5, §7–§9) and the mapper process.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::validate::{Validate, Violations};

/// Which σ(ρ) of the range table (docs/system.md §1) the DAF threshold uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SigmaPolicy {
    /// σ_static while robot and table stand still, σ_system otherwise.
    Auto,
    /// Always σ_static.
    Static,
    /// Always σ_system.
    System,
}

/// Dynamic adaptive filter (Eq. 9–11).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DafConfig {
    /// |v_target|: fastest expected moving object, cm/s (pedestrians < 100).
    pub v_target_cmps: f64,
    pub sigma: SigmaPolicy,
    /// Below these the robot / table count as still (for `sigma = "auto"`).
    pub still_speed_cmps: f64,
    pub still_rate_dps: f64,
    /// Whether v_target enters δ while the whole scene is still (experiment 1:
    /// "fixed target", δ = 1 cm). With `false`, a still robot and table use
    /// δ = σ_static alone.
    pub v_target_when_still: bool,
}

impl Default for DafConfig {
    fn default() -> Self {
        Self {
            v_target_cmps: 100.0,
            sigma: SigmaPolicy::Auto,
            still_speed_cmps: 0.5,
            still_rate_dps: 0.05,
            v_target_when_still: false,
        }
    }
}

impl Validate for DafConfig {
    fn validate(&self, v: &mut Violations) {
        v.range("v_target_cmps", self.v_target_cmps, 0.0, 1000.0);
        v.range("still_speed_cmps", self.still_speed_cmps, 0.0, 100.0);
        v.range("still_rate_dps", self.still_rate_dps, 0.0, 10.0);
    }
}

/// Which beam filter the mapper runs (both keep the one-scan delay).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FilterKind {
    /// The paper's dynamic adaptive filter, Eq. 9–11 exactly (`[daf]`).
    Daf,
    /// The edge-aware filter (`[filter.edge_aware]`; tilt3d-mapper's
    /// `edge_filter` module): mixed pixels between two surfaces, pulse noise
    /// on none, isolated returns.
    EdgeAware,
}

/// The beam filter: `kind` and the edge-aware filter's parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    pub kind: FilterKind,
    pub edge_aware: EdgeFilterConfig,
}

impl Default for FilterConfig {
    fn default() -> Self {
        Self { kind: FilterKind::Daf, edge_aware: EdgeFilterConfig::default() }
    }
}

impl Validate for FilterConfig {
    fn validate(&self, v: &mut Violations) {
        v.section("edge_aware", |v| self.edge_aware.validate(v));
    }
}

/// Parameters of the edge-aware filter (σ is σ_static of the range table).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EdgeFilterConfig {
    /// Ranged beams on each side that the line fits use.
    pub fit_beams: usize,
    /// An edge: the two adjacent beams differ by more than this many σ.
    pub jump_sigmas: f64,
    /// A range off a fit by more than this many σ (with the slope term) is not on its surface.
    pub allowance_sigmas: f64,
    /// Pulse noise: off both fits by more than `pulse_factor` allowances …
    pub pulse_factor: f64,
    /// … plus this margin, cm.
    pub pulse_margin_cm: f64,
    /// The scanner's scan-to-scan beam direction jitter (1 σ), degrees.
    pub beam_jitter_deg: f64,
    /// While robot and table stand still, a return no cross neighbour
    /// confirms within this is rejected, cm.
    pub still_delta_cm: f64,
    /// Off both fits by more than this many allowances, and confirmed by no
    /// cross neighbour (Eq. 10) within Eq. 11's δ: rejected as isolated.
    /// 0 turns the test off (the default). It trades clean beams for fewer
    /// noisy far-floor cells (README, "Beyond the DAF").
    pub outlier_factor: f64,
}

impl Default for EdgeFilterConfig {
    fn default() -> Self {
        Self {
            fit_beams: 8,
            jump_sigmas: 6.0,
            allowance_sigmas: 2.0,
            pulse_factor: 4.0,
            pulse_margin_cm: 3.0,
            beam_jitter_deg: 0.1,
            still_delta_cm: 3.0,
            outlier_factor: 0.0,
        }
    }
}

impl Validate for EdgeFilterConfig {
    fn validate(&self, v: &mut Violations) {
        v.range("fit_beams", self.fit_beams as f64, 3.0, 32.0);
        v.range("jump_sigmas", self.jump_sigmas, 0.5, 100.0);
        v.range("allowance_sigmas", self.allowance_sigmas, 0.5, 20.0);
        v.range("pulse_factor", self.pulse_factor, 1.0, 100.0);
        v.range("pulse_margin_cm", self.pulse_margin_cm, 0.0, 100.0);
        v.range("beam_jitter_deg", self.beam_jitter_deg, 0.0, 5.0);
        v.range("still_delta_cm", self.still_delta_cm, 0.1, 100.0);
        let k = self.outlier_factor;
        if !(k == 0.0 || (1.0..=100.0).contains(&k)) {
            v.push("outlier_factor", format!("{k} must be 0 (off) or within [1, 100]"));
        }
    }
}

/// The elevation grid (Eq. 8).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GridConfig {
    /// Cell side, metres (3 cm).
    pub cell_m: f64,
    /// Height quantum, metres (2 cm).
    pub height_step_m: f64,
    /// Side of a storage chunk in cells (sparse storage, allocated on demand).
    pub chunk_cells: u32,
    /// Points farther than this from the scanner build no cell, metres.
    pub max_range_m: f64,
    /// Points below / above these heights (world z) are outside the map, metres.
    pub min_height_m: f64,
    pub max_height_m: f64,
    /// A cell's height is a running mean of consistent observations; an
    /// observation farther than this above the estimate replaces it (an
    /// object arrived), metres. One farther below it only replaces it on
    /// free-space evidence (the `free_space_*` keys): a low point alone may
    /// be a wall's base. Default = the flatness threshold, so a change that
    /// would itself be an obstacle-grade step is taken at once.
    pub replace_threshold_m: f64,
    /// Cap of the running mean's observation count (older observations decay
    /// with weight 1/cap per new one).
    pub max_averaged_observations: u32,
    /// Free-space evidence (docs/system.md §5, §9): a lower observation only
    /// replaces a cell's height once a beam's ray has passed through the
    /// cell's column below that height. The last `free_space_margin_m` of a
    /// ray (along it) proves nothing: range noise (3 σ_static = 3 cm,
    /// docs/system.md §1) can put the end point behind the surface it hit, metres.
    pub free_space_margin_m: f64,
    /// How many cells before that margin each ray checks (one per cell of
    /// horizontal travel); 0 disables free-space evidence, so no height is
    /// ever lowered. Bounds the per-scan cost: beams × this many lookups.
    pub free_space_cells: u32,
    /// A ray passing this far below a cell's height proves the height stale,
    /// metres (the Eq. 4–5 height error budget, |Δz| ≤ 2.2 cm).
    pub free_space_tolerance_m: f64,
}

impl Default for GridConfig {
    fn default() -> Self {
        Self {
            cell_m: 0.03,
            height_step_m: 0.02,
            chunk_cells: 64,
            max_range_m: 8.0,
            min_height_m: -2.0,
            max_height_m: 3.0,
            replace_threshold_m: 0.04,
            max_averaged_observations: 8,
            free_space_margin_m: 0.04,
            free_space_cells: 3,
            free_space_tolerance_m: 0.02,
        }
    }
}

impl Validate for GridConfig {
    fn validate(&self, v: &mut Violations) {
        v.range("cell_m", self.cell_m, crate::limits::CELL_M.0, crate::limits::CELL_M.1);
        v.range("height_step_m", self.height_step_m, crate::limits::HEIGHT_STEP_M.0, crate::limits::HEIGHT_STEP_M.1);
        v.range("chunk_cells", f64::from(self.chunk_cells), 8.0, 1024.0);
        if !self.chunk_cells.is_power_of_two() {
            // Chunk coordinates are floor(m / side) by arithmetic shift.
            v.push("chunk_cells", format!("{} must be a power of two", self.chunk_cells));
        }
        v.range("max_range_m", self.max_range_m, 0.1, 80.0);
        v.range("min_height_m", self.min_height_m, -100.0, 0.0);
        v.range("max_height_m", self.max_height_m, 0.0, 100.0);
        v.range("replace_threshold_m", self.replace_threshold_m, 0.001, 10.0);
        v.range("max_averaged_observations", f64::from(self.max_averaged_observations), 1.0, 255.0);
        v.range("free_space_margin_m", self.free_space_margin_m, 0.0, 1.0);
        v.range("free_space_cells", f64::from(self.free_space_cells), 0.0, 16.0);
        v.range("free_space_tolerance_m", self.free_space_tolerance_m, 0.0, 1.0);
    }
}

/// What the map assumes in cells nothing was seen in (docs/system.md §6.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BlindAreaPolicy {
    /// The original: blind areas are height 0 (the wheel-contact plane).
    Zero,
    /// Fill from the known neighbours (Eq. 12 hole filling) only; otherwise unknown.
    Interpolate,
}

/// Median + Gaussian smoothing and hole filling (Eq. 12).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SmoothingConfig {
    /// R: the (2R+1)² neighbourhood (original R = 2).
    pub radius_cells: u32,
    /// k in e^(−k(i²+j²)); smaller = smoother.
    pub k: f64,
    /// Median window radius applied before the Gaussian (0 = off).
    pub median_radius_cells: u32,
    /// Minimum known cells in the neighbourhood to fill a hole.
    pub min_known_for_fill: u32,
    pub blind_area: BlindAreaPolicy,
    /// Height changes below this are not propagated, metres: a cell height
    /// that moved by less than ε since it last fed its median windows, or a
    /// median that moved by less than ε since it last fed the Gaussian sums,
    /// is left as it was. Every smoothed height stays within 2ε of the exact
    /// Eq. 12 value, and re-observing unchanged ground costs almost nothing.
    /// 0 = exact.
    pub propagate_epsilon_m: f64,
    /// Edge keeping: an observed cell's smoothed height stays within this of
    /// its own observed height, metres (0 = off: Eq. 12 as the paper has it).
    /// The median and the Gaussian (Eq. 12) otherwise hand a floor cell at
    /// the foot of a wall or a table a share of its neighbour's height — a
    /// height it was never seen at; holes are still filled as before.
    pub keep_observed_m: f64,
}

impl Default for SmoothingConfig {
    /// k = 3: the gradient (Eq. 13) is taken on the smoothed heights, and a
    /// straight step of height h between fully known cells comes out of the
    /// Gaussian as h / (1 + 2e^(−k) + 2e^(−4k)) between the two cells next to
    /// it: 0.91 h at k = 3 (a 5 cm step stays a 4.55 cm gradient, above the
    /// 4 cm threshold; 3 cm becomes 2.7 cm), but only 0.79 h at k = 2 and
    /// 0.40 h at k = 0.5, which would hide every 5 cm obstacle (docs/system.md §9).
    /// Noise is the median's job; the Gaussian's main job here is hole filling.
    fn default() -> Self {
        Self {
            radius_cells: 2,
            k: 3.0,
            median_radius_cells: 1,
            min_known_for_fill: 2,
            blind_area: BlindAreaPolicy::Interpolate,
            propagate_epsilon_m: 0.001,
            keep_observed_m: 0.0,
        }
    }
}

impl Validate for SmoothingConfig {
    fn validate(&self, v: &mut Violations) {
        v.range("radius_cells", f64::from(self.radius_cells), 0.0, 8.0);
        v.positive("k", self.k);
        v.range("median_radius_cells", f64::from(self.median_radius_cells), 0.0, 4.0);
        v.range("min_known_for_fill", f64::from(self.min_known_for_fill), 1.0, 81.0);
        v.range("propagate_epsilon_m", self.propagate_epsilon_m, 0.0, 0.005);
        v.range("keep_observed_m", self.keep_observed_m, 0.0, 1.0);
    }
}

/// Flatness and obstacle memory (Eq. 13–14), the front strip and local map.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FlatnessConfig {
    /// Gradient above which a cell is an obstacle, cm, judged on unquantised
    /// cell heights (docs/system.md §9: a 5 cm step is an obstacle, 3 cm is not).
    pub threshold_cm: f64,
    /// Eq. 13's reach, cells: 1 = the paper's 8 neighbours; 2 = also the
    /// cell two away in each of the 8 directions when the cell between lies
    /// between the two, the smaller part at least a quarter of the larger (a
    /// step spread over two cells). A step whose edge falls inside a cell,
    /// or whose edge row was never observed (its beams were mixed pixels, and
    /// Eq. 12 fills the hole half-way), splits into two half steps between
    /// neighbours: at 1 a 5 cm step then reads as two 2.5 cm ones and is
    /// missed (docs/system.md §9). A lone raised cell (a spike) is no split
    /// step, so it marks no more cells than at 1.
    pub gradient_span_cells: u32,
    /// Added to the obstacle memory per observation with g > threshold (Eq. 14).
    pub obstacle_increment: i32,
    /// Cap of the obstacle memory.
    pub obstacle_cap: i32,
    /// Forgetting period, s: every period, −1 on each obstacle cell nearby.
    pub forget_period_s: f64,
    /// Side of the forgetting square around the robot, cells (300 = 9 m).
    pub forget_area_cells: u32,
    /// Front strip: across the heading (100 = 3 m) and along it (10 = 0.3 m).
    pub strip_width_cells: u32,
    pub strip_depth_cells: u32,
    /// Distance from the robot origin to the strip's near edge, metres.
    pub strip_offset_m: f64,
    /// Unknown cells above this share make the strip "unknown".
    pub strip_max_unknown_fraction: f64,
}

impl Default for FlatnessConfig {
    fn default() -> Self {
        Self {
            threshold_cm: 4.0,
            gradient_span_cells: 2,
            obstacle_increment: 2,
            obstacle_cap: 9,
            forget_period_s: 10.0,
            forget_area_cells: 300,
            strip_width_cells: 100,
            strip_depth_cells: 10,
            strip_offset_m: 0.3,
            strip_max_unknown_fraction: 0.5,
        }
    }
}

impl Validate for FlatnessConfig {
    fn validate(&self, v: &mut Violations) {
        v.range("threshold_cm", self.threshold_cm, 0.5, 100.0);
        v.range("gradient_span_cells", f64::from(self.gradient_span_cells), 1.0, 2.0);
        v.range("obstacle_increment", f64::from(self.obstacle_increment), 1.0, 9.0);
        v.range("obstacle_cap", f64::from(self.obstacle_cap), 1.0, 9.0);
        v.range("forget_period_s", self.forget_period_s, 0.1, 3600.0);
        v.range("forget_area_cells", f64::from(self.forget_area_cells), 10.0, 10_000.0);
        v.range("strip_width_cells", f64::from(self.strip_width_cells), 1.0, 1000.0);
        v.range("strip_depth_cells", f64::from(self.strip_depth_cells), 1.0, 1000.0);
        v.range("strip_offset_m", self.strip_offset_m, 0.0, 20.0);
        v.range("strip_max_unknown_fraction", self.strip_max_unknown_fraction, 0.0, 1.0);
    }
}

/// The mapper process: checkpoints and exports.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapperConfig {
    /// Checkpoint file (written atomically), relative to the config file.
    pub checkpoint_path: PathBuf,
    /// Checkpoint period, s.
    pub checkpoint_period_s: f64,
    /// Map export directory written at exit and on request (replaced whole:
    /// a reader never sees old and new files mixed).
    pub export_dir: PathBuf,
    /// What to do with a checkpoint that cannot be loaded (truncated,
    /// corrupt, or written with another grid): `set-aside` renames it to
    /// `<path>.rejected-<unix s>` with a warning and starts empty; `refuse`
    /// stops the mapper with an error naming it. It is never overwritten.
    pub on_incompatible_checkpoint: CheckpointPolicy,
    /// Turntable/pose samples older than this before a beam are stale, ms.
    pub max_state_age_ms: f64,
    /// Per-cycle processing budget, ms; over it the mapper degrades (skips
    /// far-cell smoothing, never the front strip).
    pub cycle_budget_ms: f64,
    /// In degraded mode, touched cells farther than this from the robot get
    /// their heights but their smoothing/gradient is deferred to a backlog
    /// worked off when the load drops, metres. Must cover the front strip.
    pub degraded_near_radius_m: f64,
}

/// What the mapper does with a checkpoint it cannot load.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CheckpointPolicy {
    /// Rename it aside (`<path>.rejected-<unix s>`), warn, start empty.
    SetAside,
    /// Stop with an error naming the file.
    Refuse,
}

impl Default for MapperConfig {
    fn default() -> Self {
        Self {
            checkpoint_path: PathBuf::from("tilt3d-map.ckpt"),
            checkpoint_period_s: 5.0,
            export_dir: PathBuf::from("tilt3d-map"),
            on_incompatible_checkpoint: CheckpointPolicy::SetAside,
            max_state_age_ms: 50.0,
            cycle_budget_ms: 20.0,
            degraded_near_radius_m: 2.5,
        }
    }
}

impl Validate for MapperConfig {
    fn validate(&self, v: &mut Violations) {
        v.range("checkpoint_period_s", self.checkpoint_period_s, 0.1, 3600.0);
        if self.checkpoint_path.as_os_str().is_empty() || self.checkpoint_path.file_name().is_none() {
            v.push("checkpoint_path", format!("{:?} must name a file", self.checkpoint_path));
        }
        if self.export_dir.as_os_str().is_empty() || self.export_dir.file_name().is_none() {
            v.push("export_dir", format!("{:?} must name a directory", self.export_dir));
        }
        v.range("max_state_age_ms", self.max_state_age_ms, 1.0, 1000.0);
        v.range("cycle_budget_ms", self.cycle_budget_ms, 1.0, 1000.0);
        v.range("degraded_near_radius_m", self.degraded_near_radius_m, 0.5, 100.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_chunk_side_must_be_a_power_of_two() {
        let mut v = Violations::default();
        GridConfig { chunk_cells: 48, ..GridConfig::default() }.validate(&mut v);
        let err = v.into_result("t").unwrap_err().to_string();
        assert!(err.contains("chunk_cells") && err.contains("power of two"), "{err}");
        let mut v = Violations::default();
        GridConfig::default().validate(&mut v);
        assert!(v.is_empty());
    }

    #[test]
    fn smoothing_default_keeps_a_5cm_step_above_the_4cm_threshold() {
        // Eq. 12 across a straight step between known cells: the two cells
        // next to the step differ by h / (1 + 2e^-k + 2e^-4k).
        let s = SmoothingConfig::default();
        let f = FlatnessConfig::default();
        let k = s.k;
        let keep = 1.0 / (1.0 + 2.0 * (-k).exp() + 2.0 * (-4.0 * k).exp());
        assert!(5.0 * keep > f.threshold_cm, "{}", 5.0 * keep);
        assert!(3.0 * keep < f.threshold_cm, "{}", 3.0 * keep);
    }

    #[test]
    fn new_grid_and_mapper_keys_are_validated() {
        let mut v = Violations::default();
        GridConfig { replace_threshold_m: 0.0, max_averaged_observations: 0, ..GridConfig::default() }.validate(&mut v);
        let err = v.into_result("t").unwrap_err().to_string();
        assert!(err.contains("replace_threshold_m") && err.contains("max_averaged_observations"), "{err}");
        let mut v = Violations::default();
        GridConfig {
            free_space_margin_m: -0.1,
            free_space_cells: 17,
            free_space_tolerance_m: f64::NAN,
            ..GridConfig::default()
        }
        .validate(&mut v);
        let err = v.into_result("t").unwrap_err().to_string();
        for key in ["free_space_margin_m", "free_space_cells", "free_space_tolerance_m"] {
            assert!(err.contains(key), "{key}: {err}");
        }
        let mut v = Violations::default();
        MapperConfig { degraded_near_radius_m: 0.1, ..MapperConfig::default() }.validate(&mut v);
        assert!(!v.is_empty());
    }
}
