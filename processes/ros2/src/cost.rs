//! A navigation costmap from the local map: what nav2 should avoid.
//!
//! Flatness and obstacle memory (docs/system.md §9, Eq. 13–14) decide free
//! against obstacle; a costmap also wants a graded cost of the free cells.
//! After elevation_mapping_cupy's traversability filter, three measures of
//! the footprint around each cell (a square of side 2·`footprint_radius_m`):
//! - **slope**: of the least-squares plane through the known heights;
//! - **roughness**: the RMS of the heights about that plane;
//! - **step**: the largest height difference between two neighbouring cells.
//!
//! Each is divided by its limit, and the largest ratio is the cost in
//! [0, 1]: the robot is held back by whichever limit it is nearest. At 1 the
//! cell is lethal. Heights come in 2 cm steps (Eq. 8), so a flat floor has
//! one-step edges and a quantisation RMS of step/√12; both are taken off
//! before the ratios, or every floor would look rough.
//!
//! Costmap values (nav2's): −1 unknown, 0 free, 1–99 graded, 100 lethal.
//! Obstacle memory ≥ 1 (Eq. 14) is lethal whatever the measures say.
//!
//! The sums of the plane fit come from integral images, so a costmap costs
//! the same for any footprint; the step's footprint maximum is a separable
//! sliding maximum. Buffers are allocated once.

use tilt3d_config::TraversabilityConfig;
use tilt3d_shared_types::{ELEVATION_UNKNOWN, GridTile, TILE_CELLS};

pub const UNKNOWN: i8 = -1;
pub const FREE: i8 = 0;
pub const LETHAL: i8 = 100;

const N: usize = TILE_CELLS;
/// Side of the integral images (one zero row and column in front).
const S: usize = N + 1;
/// Sums per cell: 1, x, y, z, xx, xy, yy, xz, yz, zz.
const SUMS: usize = 10;

/// The footprint measures of one cell, metres and degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measures {
    /// `None` when the footprint's known cells do not span a plane.
    pub slope_deg: Option<f64>,
    pub roughness_m: Option<f64>,
    pub step_m: f64,
}

pub struct Traversability {
    cfg: TraversabilityConfig,
    cell_m: f64,
    height_step_m: f64,
    radius: usize,
    integral: Vec<[f64; SUMS]>,
    local_step: Vec<f64>,
    row_max: Vec<f64>,
    step_max: Vec<f64>,
}

impl Traversability {
    pub fn new(cfg: &TraversabilityConfig, cell_m: f64, height_step_m: f64) -> Self {
        let radius = ((cfg.footprint_radius_m / cell_m).round() as usize).clamp(1, N / 2);
        Self {
            cfg: cfg.clone(),
            cell_m,
            height_step_m,
            radius,
            integral: vec![[0.0; SUMS]; S * S],
            local_step: vec![0.0; N * N],
            row_max: vec![0.0; N * N],
            step_max: vec![0.0; N * N],
        }
    }

    fn height(&self, tile: &GridTile, a: usize, b: usize) -> Option<f64> {
        let s = tile.elevation_steps[a * N + b];
        (s != ELEVATION_UNKNOWN).then(|| f64::from(s) * self.height_step_m)
    }

    /// Integral images of the plane-fit sums and the footprint maxima of the step.
    fn prepare(&mut self, tile: &GridTile) {
        for a in 0..N {
            for b in 0..N {
                let mut v = [0.0; SUMS];
                if let Some(z) = self.height(tile, a, b) {
                    let (x, y) = (a as f64 * self.cell_m, b as f64 * self.cell_m);
                    v = [1.0, x, y, z, x * x, x * y, y * y, x * z, y * z, z * z];
                }
                let (up, left, diag) =
                    (self.integral[a * S + b + 1], self.integral[(a + 1) * S + b], self.integral[a * S + b]);
                let cell = &mut self.integral[(a + 1) * S + b + 1];
                for k in 0..SUMS {
                    cell[k] = v[k] + up[k] + left[k] - diag[k];
                }
            }
        }
        // The step at a cell: its largest difference to a known 4-neighbour.
        self.local_step.fill(0.0);
        for a in 0..N {
            for b in 0..N {
                let Some(z) = self.height(tile, a, b) else { continue };
                for (na, nb) in [(a + 1, b), (a, b + 1)] {
                    if na < N
                        && nb < N
                        && let Some(zn) = self.height(tile, na, nb)
                    {
                        let d = (z - zn).abs();
                        let i = a * N + b;
                        let j = na * N + nb;
                        self.local_step[i] = self.local_step[i].max(d);
                        self.local_step[j] = self.local_step[j].max(d);
                    }
                }
            }
        }
        let r = self.radius;
        for a in 0..N {
            for b in 0..N {
                let (lo, hi) = (b.saturating_sub(r), (b + r).min(N - 1));
                self.row_max[a * N + b] = self.local_step[a * N + lo..=a * N + hi].iter().fold(0.0, |m, &v| m.max(v));
            }
        }
        for a in 0..N {
            let (lo, hi) = (a.saturating_sub(r), (a + r).min(N - 1));
            for b in 0..N {
                self.step_max[a * N + b] = (lo..=hi).map(|k| self.row_max[k * N + b]).fold(0.0, f64::max);
            }
        }
    }

    fn window_sums(&self, a: usize, b: usize) -> [f64; SUMS] {
        let r = self.radius;
        let (a0, a1) = (a.saturating_sub(r), (a + r + 1).min(N));
        let (b0, b1) = (b.saturating_sub(r), (b + r + 1).min(N));
        let (p, q, s, t) = (
            self.integral[a1 * S + b1],
            self.integral[a0 * S + b1],
            self.integral[a1 * S + b0],
            self.integral[a0 * S + b0],
        );
        let mut out = [0.0; SUMS];
        for k in 0..SUMS {
            out[k] = p[k] - q[k] - s[k] + t[k];
        }
        out
    }

    fn measures_prepared(&self, a: usize, b: usize) -> Measures {
        let [n, sx, sy, sz, sxx, sxy, syy, sxz, syz, szz] = self.window_sums(a, b);
        let step_m = self.step_max[a * N + b];
        let m = nalgebra::Matrix3::new(n, sx, sy, sx, sxx, sxy, sy, sxy, syy);
        // Six cells at least, and not all on one line (the determinant in
        // cell units, so the test does not depend on the cell size).
        let scale = self.cell_m.powi(4);
        let plane = (n >= 6.0 && (m.determinant() / scale).abs() > 1e-6)
            .then(|| m.lu().solve(&nalgebra::Vector3::new(sz, sxz, syz)))
            .flatten();
        let Some(c) = plane else { return Measures { slope_deg: None, roughness_m: None, step_m } };
        let (c0, c1, c2) = (c[0], c[1], c[2]);
        let rss = szz - 2.0 * (c0 * sz + c1 * sxz + c2 * syz)
            + c0 * c0 * n
            + 2.0 * c0 * c1 * sx
            + 2.0 * c0 * c2 * sy
            + c1 * c1 * sxx
            + 2.0 * c1 * c2 * sxy
            + c2 * c2 * syy;
        Measures {
            slope_deg: Some(c1.hypot(c2).atan().to_degrees()),
            roughness_m: Some((rss.max(0.0) / n).sqrt()),
            step_m,
        }
    }

    /// The footprint measures of cell `(a, b)` of `tile` (tests, diagnostics).
    pub fn measures(&mut self, tile: &GridTile, a: usize, b: usize) -> Measures {
        self.prepare(tile);
        self.measures_prepared(a, b)
    }

    /// Cost in [0, 1] from the measures; ≥ 1 is lethal.
    pub fn cost(&self, m: &Measures) -> f64 {
        let q = self.height_step_m;
        let c = &self.cfg;
        let step = (m.step_m - q).max(0.0) / (c.max_step_m - q).max(1e-3);
        let slope = m.slope_deg.map_or(0.0, |s| s / c.max_slope_deg);
        let rough = m.roughness_m.map_or(0.0, |r| (r * r - q * q / 12.0).max(0.0).sqrt() / c.max_roughness_m);
        step.max(slope).max(rough)
    }

    /// The costmap value of a cost in [0, 1].
    pub fn grade(&self, cost: f64) -> i8 {
        let free = self.cfg.free_below;
        if cost >= 1.0 {
            LETHAL
        } else if cost < free {
            FREE
        } else {
            1 + ((cost - free) / (1.0 - free) * 98.0).round() as i8
        }
    }

    /// The costmap of `tile`, one value per cell in the tile's order (`a · 100 + b`).
    pub fn costmap(&mut self, tile: &GridTile, out: &mut [i8]) {
        self.prepare(tile);
        for a in 0..N {
            for b in 0..N {
                let i = a * N + b;
                out[i] = if tile.obstacle[i] >= 1 {
                    LETHAL
                } else if tile.obstacle[i] < 0 || tile.elevation_steps[i] == ELEVATION_UNKNOWN {
                    UNKNOWN
                } else {
                    self.grade(self.cost(&self.measures_prepared(a, b)))
                };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bytemuck::Zeroable;

    const CELL: f64 = 0.03;
    const STEP: f64 = 0.02;

    /// A seen, obstacle-free tile with heights `z(x, y)` in metres, quantised
    /// to the map's 2 cm steps as the grid stores them (Eq. 8).
    fn tile(z: impl Fn(f64, f64) -> f64) -> Box<GridTile> {
        let mut t: Box<GridTile> = Box::new(GridTile::zeroed());
        for a in 0..N {
            for b in 0..N {
                t.elevation_steps[a * N + b] = (z(a as f64 * CELL, b as f64 * CELL) / STEP).round() as i16;
                t.obstacle[a * N + b] = 0;
            }
        }
        t
    }

    fn centre_cost(t: &GridTile) -> (f64, i8) {
        let mut tr = Traversability::new(&TraversabilityConfig::default(), CELL, STEP);
        let mut out = vec![0i8; N * N];
        tr.costmap(t, &mut out);
        let m = tr.measures(t, 50, 50);
        (tr.cost(&m), out[50 * N + 50])
    }

    fn ramp(deg: f64) -> Box<GridTile> {
        let k = deg.to_radians().tan();
        tile(move |x, _| 0.3 + k * x)
    }

    #[test]
    fn a_flat_floor_is_free() {
        // A floor at a height that sits on a step boundary (1.01 steps): one-step
        // edges everywhere the noise would put them.
        let t = tile(|x, y| 0.0202 + 0.004 * ((x * 37.0).sin() + (y * 23.0).cos()));
        assert_eq!(centre_cost(&t).1, FREE, "{:?}", centre_cost(&t));
    }

    #[test]
    fn the_slope_is_that_of_the_ramp() {
        for deg in [5.0, 10.0, 20.0] {
            let t = ramp(deg);
            let m = Traversability::new(&TraversabilityConfig::default(), CELL, STEP).measures(&t, 50, 50);
            let s = m.slope_deg.unwrap();
            // The 2 cm quantum over a 33 cm footprint moves a fitted slope by up to ~2°
            // (steep ramps alias with the cell grid: 20° fits as 18.4°).
            assert!((s - deg).abs() < 2.0, "{deg}° ramp measured {s:.2}°");
        }
    }

    #[test]
    fn a_ten_degree_ramp_is_passable_and_its_cost_rises_with_slope() {
        let (c5, g5) = centre_cost(&ramp(5.0));
        let (c10, g10) = centre_cost(&ramp(10.0));
        assert!(c5 < c10, "5°: {c5}, 10°: {c10}");
        assert!((1..=99).contains(&g10), "10° is passable, graded: {g10}");
        assert!(g5 < g10, "{g5} < {g10}");
    }

    #[test]
    fn a_twenty_degree_ramp_and_a_ten_centimetre_step_are_lethal() {
        assert_eq!(centre_cost(&ramp(20.0)).1, LETHAL);
        let step = tile(|x, _| if x < 1.5 { 0.0 } else { 0.10 });
        assert_eq!(centre_cost(&step).1, LETHAL, "{:?}", centre_cost(&step));
    }

    #[test]
    fn gravel_costs_more_than_a_flat_floor() {
        // Stones of ±3 cm on a deterministic pattern.
        let gravel =
            tile(|x, y| 0.03 * (((x * 1000.0) as i64 * 7919 + (y * 1000.0) as i64 * 104_729) % 5 - 2) as f64 / 2.0);
        let flat = tile(|_, _| 0.0);
        let (cg, gg) = centre_cost(&gravel);
        let (cf, gf) = centre_cost(&flat);
        assert!(cg > cf && gg > gf, "gravel {cg}/{gg}, flat {cf}/{gf}");
        assert!(gg >= 1, "gravel is not free: {gg}");
    }

    #[test]
    fn obstacles_are_lethal_and_unknown_stays_unknown() {
        let mut t = tile(|_, _| 0.0);
        t.obstacle[10 * N + 10] = 3;
        t.elevation_steps[20 * N + 20] = ELEVATION_UNKNOWN;
        t.obstacle[30 * N + 30] = -1;
        let mut out = vec![0i8; N * N];
        Traversability::new(&TraversabilityConfig::default(), CELL, STEP).costmap(&t, &mut out);
        assert_eq!(out[10 * N + 10], LETHAL);
        assert_eq!(out[20 * N + 20], UNKNOWN);
        assert_eq!(out[30 * N + 30], UNKNOWN);
        assert_eq!(out[50 * N + 50], FREE);
    }

    #[test]
    fn integral_sums_equal_the_direct_sums() {
        let t = ramp(12.0);
        let mut tr = Traversability::new(&TraversabilityConfig::default(), CELL, STEP);
        tr.prepare(&t);
        for (a, b) in [(0, 0), (3, 97), (50, 50), (99, 99)] {
            let s = tr.window_sums(a, b);
            let (mut n, mut sz) = (0.0, 0.0);
            for i in a.saturating_sub(5)..(a + 6).min(N) {
                for j in b.saturating_sub(5)..(b + 6).min(N) {
                    n += 1.0;
                    sz += f64::from(t.elevation_steps[i * N + j]) * STEP;
                }
            }
            assert_eq!(s[0], n);
            assert!((s[3] - sz).abs() < 1e-9, "{} vs {sz}", s[3]);
        }
    }
}
