//! The LMS291 error model (docs/system.md §1, §6) on top of the exact ray cast,
//! and the ground truth of every beam (docs/interfaces.md `truth_*.npy`).
//!
//! Per beam, at the beam's own time (interlace model, `ScanPacket::beam_stamp_ns`):
//! 1. the scanner pose from the frame chain (Eq. 2, 6–7) with the true base
//!    pose and true table angles of that instant;
//! 2. the spot: an angular footprint of [`SPOT_WIDTH_DEG`] (the measured
//!    mixed-pixel band, 0.19°) in the scan plane around the beam, jittered by
//!    `beam_jitter_deg`; rays at its centre and edges, and where they meet
//!    different surfaces the edge between is found by bisection, so each
//!    surface's share of the spot is exact to 0.001°. The reported range is
//!    the share-weighted mean of the echoing parts (a mixed pixel lies
//!    between foreground and background by the share of the spot on each);
//! 3. no echo when less than half the spot returns an echo: a part echoes if
//!    its surface is within the scanner's range, the incidence is not flatter
//!    than [`GRAZING_LIMIT_DEG`], and within the reach its reflectivity
//!    allows ([`reach_m`]: ~30 m at 10 %);
//! 4. Gaussian range noise with σ_static of the range table;
//! 5. pulse noise: at `pulse_noise_rate` the value is replaced by a uniform
//!    random range in [[`PULSE_MIN_CM`], [`PULSE_MAX_CM`]].
//!
//! Every beam draws the same four random numbers from its streams whatever
//! happens to it, so one beam's outcome never shifts another's noise.

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use tilt3d_config::MountConfig;
use tilt3d_shared_types::MAX_BEAMS;
use tilt3d_sim_devices::{BaseTruth, Echo, RangeSource, ScanTiming, TurntableTruth};

use crate::frames::{beam_direction_scanner, scanner_to_world};
use crate::motion::scenario_time_s;
use crate::rng::{Purpose, stream};
use crate::scenario::ScannerSpec;
use crate::world::{Hit, SurfaceId, VerticalCylinder, World};

/// Width of the laser spot in the scan plane, degrees: the band in which
/// mixed pixels occur at each edge (docs/system.md §1).
pub const SPOT_WIDTH_DEG: f64 = 0.19;
/// Incidence flatter than this (from the surface normal) returns no echo.
pub const GRAZING_LIMIT_DEG: f64 = 88.0;
/// Reach at 10 % reflectivity, metres (docs/system.md §1: ~30 m).
pub const REACH_AT_10_PERCENT_M: f64 = 30.0;
/// Pulse-noise values are uniform in this interval, cm: ambient-light spikes
/// land anywhere between the scanner and the mapped area's far edge.
pub const PULSE_MIN_CM: f64 = 10.0;
pub const PULSE_MAX_CM: f64 = 1000.0;
/// Bisection steps locating an edge inside half the spot (0.095° / 2⁷ < 0.001°).
const EDGE_BISECTIONS: usize = 7;

/// σ_static of the range table (docs/system.md §1): the mapper's, so the truth
/// labels and the DAF read the same table.
pub use tilt3d_mapper::daf::sigma_static_cm;

/// How far a surface of effective reflectivity `reflectivity` (0..1, already
/// times cos incidence) still echoes: the return falls with ρ/r², so the reach
/// grows with √ρ, anchored at ~30 m for 10 % (docs/system.md §1).
pub fn reach_m(reflectivity: f64) -> f64 {
    REACH_AT_10_PERCENT_M * (reflectivity.max(0.0) / 0.10).sqrt()
}

/// Ground-truth label of a beam (docs/interfaces.md `truth_label.npy`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum TruthLabel {
    Clean = 0,
    Mixed = 1,
    Pulse = 2,
    NoEcho = 3,
}

/// The two surfaces a spot straddled: nearest and farthest echoing range, cm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthEdge {
    pub foreground_cm: f64,
    pub background_cm: f64,
}

/// The labelling rule of docs/interfaces.md, exactly:
/// - no range reported → 3 (no echo);
/// - an injected pulse → 2 only when it lies more than 3 σ_static from the
///   true range (else it is indistinguishable from a clean beam: 0);
/// - a spot that straddled a depth edge → 1 only when the reported range lies
///   more than 3 σ_static from both the foreground and the background range;
/// - otherwise 0.
pub fn truth_label(reported_cm: Option<f64>, truth_cm: f64, edge: Option<DepthEdge>, pulse: bool) -> TruthLabel {
    let Some(r) = reported_cm else {
        return TruthLabel::NoEcho;
    };
    let far = |surface_cm: f64| !surface_cm.is_finite() || (r - surface_cm).abs() > 3.0 * sigma_static_cm(surface_cm);
    if pulse {
        return if far(truth_cm) { TruthLabel::Pulse } else { TruthLabel::Clean };
    }
    match edge {
        Some(e) if far(e.foreground_cm) && far(e.background_cm) => TruthLabel::Mixed,
        _ => TruthLabel::Clean,
    }
}

/// Ground truth of one scan.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanTruth {
    pub value_count: usize,
    /// Noiseless range of the beam's centre ray to the first surface, cm (inf = nothing).
    pub range_cm: [f32; MAX_BEAMS],
    /// [`TruthLabel`] as u8.
    pub label: [u8; MAX_BEAMS],
}

impl Default for ScanTruth {
    fn default() -> Self {
        Self { value_count: 0, range_cm: [f32::INFINITY; MAX_BEAMS], label: [TruthLabel::NoEcho as u8; MAX_BEAMS] }
    }
}

impl ScanTruth {
    pub fn ranges(&self) -> &[f32] {
        &self.range_cm[..self.value_count]
    }
    pub fn labels(&self) -> &[u8] {
        &self.label[..self.value_count]
    }
}

/// What one beam's spot returned before noise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpotReturn {
    /// Share-weighted range of the echoing parts, cm, or the no-echo outcome.
    pub echo: Result<f64, Echo>,
    /// Set when the echoing parts belong to two or more surfaces.
    pub edge: Option<DepthEdge>,
    /// The centre ray's first surface.
    pub centre: Option<Hit>,
}

/// The simulated LMS291 looking at a [`World`]: implements [`RangeSource`]
/// and keeps the ground truth of the last scan it measured.
pub struct SimScanner {
    world: Arc<World>,
    base: Arc<dyn BaseTruth>,
    table: Arc<dyn TurntableTruth>,
    mount: MountConfig,
    spec: ScannerSpec,
    epoch_ns: u64,
    jitter_rng: ChaCha8Rng,
    noise_rng: ChaCha8Rng,
    pulse_rng: ChaCha8Rng,
    truth: ScanTruth,
    /// The pedestrians at the current beam's time (reused: no allocation per beam).
    bodies: Vec<VerticalCylinder>,
}

impl SimScanner {
    pub fn new(
        world: Arc<World>,
        base: Arc<dyn BaseTruth>,
        table: Arc<dyn TurntableTruth>,
        mount: MountConfig,
        spec: ScannerSpec,
        seed: u64,
        epoch_ns: u64,
    ) -> Self {
        let bodies = Vec::with_capacity(world.pedestrians().len());
        Self {
            world,
            base,
            table,
            mount,
            spec,
            epoch_ns,
            jitter_rng: stream(seed, Purpose::BeamJitter),
            noise_rng: stream(seed, Purpose::RangeNoise),
            pulse_rng: stream(seed, Purpose::PulseNoise),
            truth: ScanTruth::default(),
            bodies,
        }
    }

    /// Ground truth of the scan measured last.
    pub fn last_truth(&self) -> &ScanTruth {
        &self.truth
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    /// The scanner frame in the world at `stamp_ns` (true pose and angles).
    pub fn scanner_pose_at(&self, stamp_ns: u64) -> Isometry3<f64> {
        let base = self.base.sample_at(stamp_ns);
        let (pan, pitch) = self.table.angles_deg_at(stamp_ns);
        scanner_to_world(&self.mount, &base, pan, pitch)
    }

    /// Whether a hit along `dir` returns an echo, and its range in metres.
    fn echo_of(&self, hit: Option<&Hit>, dir: &Vector3<f64>) -> Result<f64, Echo> {
        let Some(h) = hit else {
            return Err(Echo::OutOfRange);
        };
        if h.range_m > self.spec.max_range_m {
            return Err(Echo::OutOfRange);
        }
        let cos_inc = h.cos_incidence(dir);
        if cos_inc < GRAZING_LIMIT_DEG.to_radians().cos() || h.range_m > reach_m(h.reflectivity * cos_inc) {
            return Err(Echo::LowSignal);
        }
        Ok(h.range_m)
    }

    /// The spot of the beam at polar angle `lambda_deg` from `pose` at
    /// scenario time `t_s` (steps 2–3 of the module doc).
    pub fn spot(&mut self, pose: &Isometry3<f64>, lambda_deg: f64, t_s: f64) -> SpotReturn {
        let mut bodies = std::mem::take(&mut self.bodies);
        self.world.pedestrian_bodies(t_s, &mut bodies);
        let r = self.spot_among(pose, lambda_deg, &bodies);
        self.bodies = bodies;
        r
    }

    fn spot_among(&self, pose: &Isometry3<f64>, lambda_deg: f64, bodies: &[VerticalCylinder]) -> SpotReturn {
        let origin: Point3<f64> = pose * Point3::origin();
        let cast = |l: f64| {
            let dir = pose * beam_direction_scanner(l);
            (self.world.cast_with_bodies(&origin, &dir, bodies), dir)
        };
        let surface = |h: &Option<Hit>| h.map(|h| h.surface);
        let (centre, dir_c) = cast(lambda_deg);
        let centre_only = |centre: Option<Hit>| SpotReturn {
            echo: self.echo_of(centre.as_ref(), &dir_c).map(|r| r * 100.0),
            edge: None,
            centre,
        };
        if !self.spec.mixed_pixels {
            return centre_only(centre);
        }
        let half = 0.5 * SPOT_WIDTH_DEG;
        let (left, dir_l) = cast(lambda_deg - half);
        let (right, dir_r) = cast(lambda_deg + half);
        let (s_l, s_c, s_r) = (surface(&left), surface(&centre), surface(&right));
        if s_l == s_c && s_c == s_r {
            return centre_only(centre);
        }
        // Angle where the surface changes between a (surface sa) and b.
        let edge_between = |mut a: f64, mut b: f64, sa: Option<SurfaceId>| {
            for _ in 0..EDGE_BISECTIONS {
                let m = 0.5 * (a + b);
                if surface(&cast(m).0) == sa {
                    a = m;
                } else {
                    b = m;
                }
            }
            0.5 * (a + b)
        };
        let w_l = if s_l != s_c { edge_between(lambda_deg - half, lambda_deg, s_l) - (lambda_deg - half) } else { 0.0 };
        let w_r = if s_r != s_c { (lambda_deg + half) - edge_between(lambda_deg + half, lambda_deg, s_r) } else { 0.0 };
        let w_c = SPOT_WIDTH_DEG - w_l - w_r;
        let parts = [
            (w_l, self.echo_of(left.as_ref(), &dir_l), s_l),
            (w_c, self.echo_of(centre.as_ref(), &dir_c), s_c),
            (w_r, self.echo_of(right.as_ref(), &dir_r), s_r),
        ];
        let (mut weight, mut sum, mut near, mut far) = (0.0, 0.0, f64::INFINITY, 0.0f64);
        let mut surfaces: [Option<SurfaceId>; 3] = [None; 3];
        let mut distinct = 0;
        let mut why_not = Echo::OutOfRange;
        for (w, echo, s) in parts {
            if w <= 0.0 {
                continue;
            }
            match echo {
                Ok(r) => {
                    weight += w;
                    sum += w * r;
                    near = near.min(r);
                    far = far.max(r);
                    if !surfaces[..distinct].contains(&s) {
                        surfaces[distinct] = s;
                        distinct += 1;
                    }
                }
                Err(e) => {
                    if e == Echo::LowSignal {
                        why_not = e;
                    }
                }
            }
        }
        if weight < 0.5 * SPOT_WIDTH_DEG {
            return SpotReturn { echo: Err(why_not), edge: None, centre };
        }
        let edge = (distinct >= 2).then_some(DepthEdge { foreground_cm: near * 100.0, background_cm: far * 100.0 });
        SpotReturn { echo: Ok(sum / weight * 100.0), edge, centre }
    }
}

impl RangeSource for SimScanner {
    fn measure(&mut self, timing: &ScanTiming, out: &mut [Echo]) {
        let packet = timing.as_packet();
        let n = timing.value_count.min(out.len()).min(MAX_BEAMS);
        self.truth.value_count = n;
        for (j, slot) in out.iter_mut().enumerate().take(n) {
            // Four draws per beam whatever happens (see the module doc).
            let jitter: f64 = self.jitter_rng.sample(StandardNormal);
            let gauss: f64 = self.noise_rng.sample(StandardNormal);
            let pulse_draw: f64 = self.pulse_rng.random();
            let pulse_value: f64 = self.pulse_rng.random();

            let stamp = packet.beam_stamp_ns(j);
            let t_s = scenario_time_s(stamp, self.epoch_ns);
            let pose = self.scanner_pose_at(stamp);
            let lambda = timing.start_angle_deg + j as f64 * timing.resolution_deg + jitter * self.spec.beam_jitter_deg;
            let spot = self.spot(&pose, lambda, t_s);

            let mut reported: Result<f64, Echo> =
                spot.echo.map(|r| if self.spec.noise { (r + gauss * sigma_static_cm(r)).max(1.0) } else { r });
            let pulse = pulse_draw < self.spec.pulse_noise_rate;
            if pulse {
                reported = Ok(PULSE_MIN_CM + pulse_value * (PULSE_MAX_CM - PULSE_MIN_CM));
            }
            if let Ok(r) = reported
                && r > self.spec.max_range_m * 100.0
            {
                reported = Err(Echo::OutOfRange);
            }
            let truth_cm = spot.centre.map_or(f64::INFINITY, |h| h.range_m * 100.0);
            self.truth.range_cm[j] = truth_cm as f32;
            self.truth.label[j] = truth_label(reported.ok(), truth_cm, spot.edge, pulse) as u8;
            *slot = match reported {
                Ok(r_cm) => Echo::Range(r_cm * 10.0),
                Err(e) => e,
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::{BaseMotion, IdealTurntable};
    use crate::scenario::Scenario;

    fn scanner(extra: &str) -> (SimScanner, Scenario) {
        let s = Scenario::from_toml_str(&format!("name = \"t\"\nduration_s = 10.0\nseed = 3\n{extra}"), "t").unwrap();
        let world = Arc::new(World::from_scenario(&s));
        let base = Arc::new(BaseMotion::from_scenario(&s, 0));
        let table = Arc::new(IdealTurntable::from_scenario(&s, 0));
        (SimScanner::new(world, base, table, s.mount, s.scanner, s.seed, 0), s)
    }

    fn timing(s: &Scenario, first_ns: u64) -> ScanTiming {
        let rev = tilt3d_shared_types::LMS_REVOLUTION_NS;
        let mut t = ScanTiming {
            first_beam_stamp_ns: first_ns,
            last_beam_stamp_ns: first_ns,
            start_angle_deg: -f64::from(s.scanner.field_of_view_deg()) / 2.0,
            resolution_deg: s.scanner.resolution_deg,
            field_of_view_deg: s.scanner.field_of_view_deg(),
            interlace: s.scanner.interlace(),
            value_count: s.scanner.value_count(),
        };
        let phase = t.as_packet().last_beam_phase();
        t.last_beam_stamp_ns = first_ns + (phase * rev as f64) as u64;
        t
    }

    #[test]
    fn sigma_table_bands() {
        assert_eq!(sigma_static_cm(100.0), 1.0);
        assert_eq!(sigma_static_cm(500.0), 1.0);
        assert_eq!(sigma_static_cm(500.1), 1.2);
        assert_eq!(sigma_static_cm(1500.0), 1.35);
        assert_eq!(sigma_static_cm(3000.0), 1.7);
        assert_eq!(sigma_static_cm(6000.0), 1.8);
    }

    #[test]
    fn reach_is_30_m_at_10_percent() {
        assert!((reach_m(0.10) - 30.0).abs() < 1e-12);
        assert!(reach_m(0.9) > 80.0);
        assert!(reach_m(0.01) < 10.0);
    }

    #[test]
    fn label_rule_follows_interfaces_md() {
        let edge = Some(DepthEdge { foreground_cm: 150.0, background_cm: 230.0 });
        // Halfway between: mixed.
        assert_eq!(truth_label(Some(190.0), 150.0, edge, false), TruthLabel::Mixed);
        // Within 3 σ (3 cm) of the foreground or the background: clean.
        assert_eq!(truth_label(Some(152.9), 150.0, edge, false), TruthLabel::Clean);
        assert_eq!(truth_label(Some(153.1), 150.0, edge, false), TruthLabel::Mixed);
        assert_eq!(truth_label(Some(227.5), 230.0, edge, false), TruthLabel::Clean);
        // No edge: never mixed, whatever the value.
        assert_eq!(truth_label(Some(190.0), 150.0, None, false), TruthLabel::Clean);
        // Pulse noise only counts when it is far from the truth.
        assert_eq!(truth_label(Some(402.0), 400.0, None, true), TruthLabel::Clean);
        assert_eq!(truth_label(Some(404.0), 400.0, None, true), TruthLabel::Pulse);
        assert_eq!(truth_label(Some(50.0), f64::INFINITY, None, true), TruthLabel::Pulse);
        // σ grows with range: at 15 m, 3 σ = 4.05 cm.
        assert_eq!(truth_label(Some(1504.0), 1500.0, None, true), TruthLabel::Clean);
        assert_eq!(truth_label(None, 150.0, edge, true), TruthLabel::NoEcho);
    }

    #[test]
    fn noiseless_scan_of_the_floor_matches_geometry() {
        let (mut sc, s) = scanner(
            "[scanner]\nnoise = false\npulse_noise_rate = 0.0\nbeam_jitter_deg = 0.0\n\
             [[turntable]]\nkind = \"hold\"\npan_deg = 0.0\npitch_deg = -45.0\nduration_s = 10.0\n",
        );
        let t = timing(&s, 0);
        let mut out = vec![Echo::OutOfRange; t.value_count];
        sc.measure(&t, &mut out);
        // Beam 180 (λ = 0): the worked value of frames.rs, 0.6·√2 − 0.05 m = 79.8528 cm.
        match out[180] {
            Echo::Range(mm) => assert!((mm - 798.528).abs() < 0.001, "{mm}"),
            e => panic!("{e:?}"),
        }
        assert!((sc.last_truth().range_cm[180] - 79.8528).abs() < 1e-3);
        assert_eq!(sc.last_truth().label[180], 0);
        // λ = ±90° is level: the floor is not reached (or, by rounding of
        // cos 90°, astronomically far): no echo.
        assert_eq!(out[0], Echo::OutOfRange);
        assert!(sc.last_truth().range_cm[360] >= 1e9, "{}", sc.last_truth().range_cm[360]);
        assert_eq!(sc.last_truth().label[360], TruthLabel::NoEcho as u8);
        // λ = 60°: ρ = z₀ / (cos 60° sin 45°).
        let z0 = 0.6 - 0.05 * std::f64::consts::FRAC_1_SQRT_2;
        let want_mm = 1000.0 * z0 / (0.5 * std::f64::consts::FRAC_1_SQRT_2);
        match out[300] {
            Echo::Range(mm) => assert!((mm - want_mm).abs() < 0.01, "{mm} vs {want_mm}"),
            e => panic!("{e:?}"),
        }
    }

    #[test]
    fn grazing_floor_beams_return_no_echo() {
        let (mut sc, s) = scanner("[scanner]\nnoise = false\npulse_noise_rate = 0.0\nbeam_jitter_deg = 0.0\n");
        let t = timing(&s, 0);
        let mut out = vec![Echo::OutOfRange; t.value_count];
        sc.measure(&t, &mut out);
        // λ = 89°: the floor lies 46 m away at 89.0° incidence.
        assert_eq!(out[358], Echo::LowSignal);
        assert_eq!(sc.last_truth().label[358], TruthLabel::NoEcho as u8);
        assert!(sc.last_truth().range_cm[358].is_finite());
    }

    #[test]
    fn low_reflectivity_drops_the_echo_at_range() {
        // A level beam at a 10 % wall: echo at 20 m, none at 40 m.
        for (x, want_echo) in [(20.0, true), (40.0, false)] {
            let (mut sc, _) = scanner(&format!(
                "[scanner]\nnoise = false\npulse_noise_rate = 0.0\n\
                 [[turntable]]\nkind = \"hold\"\npan_deg = 0.0\npitch_deg = 0.0\nduration_s = 10.0\n\
                 [[wall]]\nfrom = [{x}, -5.0]\nto = [{x}, 5.0]\nheight_m = 2.0\nthickness_m = 0.1\nreflectivity = 0.1\n"
            ));
            let r = sc.spot(&sc.scanner_pose_at(0), 0.0, 0.0);
            assert_eq!(r.echo.is_ok(), want_echo, "{x} m: {r:?}");
        }
    }

    #[test]
    fn spot_on_an_edge_mixes_by_share() {
        // A level scanner at O₂ = (0.075, 0, 0.625); target face 1.5 m ahead
        // (x = 1.575), edge at y = 0.2; wall 2.3 m ahead (x = 2.375).
        let (mut sc, _) = scanner(
            "[scanner]\nnoise = false\npulse_noise_rate = 0.0\n\
             [[turntable]]\nkind = \"hold\"\npan_deg = 0.0\npitch_deg = 0.0\nduration_s = 10.0\n\
             [[box]]\ncenter = [1.6, 0.0]\nsize = [0.05, 0.40, 1.20]\n\
             [[wall]]\nfrom = [2.4, -2.0]\nto = [2.4, 2.0]\nheight_m = 1.5\nthickness_m = 0.05\n",
        );
        let pose = sc.scanner_pose_at(0);
        let edge_deg = (0.2f64 / 1.5).atan().to_degrees();
        // Spot centred on the edge: half on each surface.
        let r = sc.spot(&pose, edge_deg, 0.0);
        let e = r.edge.expect("straddles");
        assert!((e.foreground_cm - 150.0 / edge_deg.to_radians().cos()).abs() < 0.1, "{e:?}");
        let mid = 0.5 * (e.foreground_cm + e.background_cm);
        assert!((r.echo.unwrap() - mid).abs() < 0.5, "{r:?} vs {mid}");
        // Spot centre 0.0475° past the edge: a quarter of the spot on the target.
        let r = sc.spot(&pose, edge_deg + 0.0475, 0.0);
        let e = r.edge.expect("straddles");
        let quarter = 0.25 * e.foreground_cm + 0.75 * e.background_cm;
        assert!((r.echo.unwrap() - quarter).abs() < 0.5, "{r:?} vs {quarter}");
        // Outside the band: pure surfaces.
        let r = sc.spot(&pose, edge_deg - 0.1, 0.0);
        assert!(r.edge.is_none() && (r.echo.unwrap() - 150.0 / (edge_deg - 0.1).to_radians().cos()).abs() < 0.01);
        let r = sc.spot(&pose, edge_deg + 0.1, 0.0);
        assert!(r.edge.is_none() && r.echo.unwrap() > 230.0);
    }

    #[test]
    fn same_seed_same_scan_different_seed_different_noise() {
        let (a, ta) = run_seeded(3);
        let (b, tb) = run_seeded(3);
        let (c, _) = run_seeded(4);
        assert_eq!(a, b);
        assert_eq!(ta, tb);
        assert_ne!(a, c);
    }

    #[test]
    fn each_beam_is_cast_from_the_pose_of_its_own_time() {
        // Table sweeping at 16 °/s, robot driving at 1 m/s towards a wall:
        // over the 20 ms between beam 0 and beam 359 the table turns 0.32°
        // and the robot moves 2 cm, so the pose at the scan's start would
        // give visibly different ranges.
        let (mut sc, s) = scanner(
            "[robot]\nspeed_mps = 1.0\npath = [[20.0, 0.0]]\n\
             [scanner]\nnoise = false\npulse_noise_rate = 0.0\nbeam_jitter_deg = 0.0\nmixed_pixels = false\n\
             [[turntable]]\nkind = \"sweep\"\npitch_deg = 0.0\npan_min_deg = -90.0\npan_max_deg = 90.0\nduration_s = 10.0\n\
             [[wall]]\nfrom = [6.0, -20.0]\nto = [6.0, 20.0]\nheight_m = 2.0\nthickness_m = 0.1\n",
        );
        let t = timing(&s, 2_000_000_000);
        let mut out = vec![Echo::OutOfRange; t.value_count];
        sc.measure(&t, &mut out);
        let packet = t.as_packet();
        let mut checked = 0;
        // At t = 2 s the pan is −58°: beams with λ > −12° see the wall.
        for j in [180usize, 201, 240, 281, 320, 359] {
            let stamp = packet.beam_stamp_ns(j);
            assert!(stamp > t.first_beam_stamp_ns);
            let lambda = -90.0 + 0.5 * j as f64;
            let own = sc.spot(&sc.scanner_pose_at(stamp), lambda, 2.0).centre.unwrap().range_m * 100.0;
            let at_start =
                sc.spot(&sc.scanner_pose_at(t.first_beam_stamp_ns), lambda, 2.0).centre.unwrap().range_m * 100.0;
            let truth = f64::from(sc.last_truth().range_cm[j]);
            assert!((truth - own).abs() < 1e-3, "beam {j}: truth {truth} vs own-time cast {own}");
            if (own - at_start).abs() > 0.05 {
                checked += 1;
            }
        }
        // The check means something: most beams would differ at the scan's start pose.
        assert!(checked >= 3, "{checked}");
    }

    fn run_seeded(seed: u64) -> (Vec<Echo>, ScanTruth) {
        let s = Scenario::from_toml_str(&format!("name = \"t\"\nduration_s = 10.0\nseed = {seed}\n"), "t").unwrap();
        let world = Arc::new(World::from_scenario(&s));
        let base = Arc::new(BaseMotion::from_scenario(&s, 0));
        let table = Arc::new(IdealTurntable::from_scenario(&s, 0));
        let mut sc = SimScanner::new(world, base, table, s.mount, s.scanner, s.seed, 0);
        let t = timing(&s, 0);
        let mut out = vec![Echo::OutOfRange; t.value_count];
        sc.measure(&t, &mut out);
        (out, sc.last_truth().clone())
    }
}
