//! The site map: every robot's tiles merged into one [`ElevationGrid`] (the
//! robot's own sparse grid code) in the site frame.
//!
//! A tile is the robot's 100 × 100-cell local map (Eq. 8 cells, smoothed
//! heights of Eq. 12 in 2 cm steps, obstacle memory of Eq. 14) in its map
//! frame. Merging maps it by **inverse mapping**: for each site cell under the
//! tile's footprint, the centre is taken into the robot's frame
//! ([`SiteTransform::to_robot`]) and the robot cell there supplies the value,
//! so a rotated tile leaves no holes and no cell is written twice. Cells the
//! tile does not know leave the site map as it was; known ones take the
//! newest tile's value (the robot's own map has already fused its scans).

use std::collections::HashMap;

use tilt3d_config::{BlindAreaPolicy, FlatnessConfig, GridConfig, SmoothingConfig};
use tilt3d_mapper::grid::height_steps;
use tilt3d_mapper::{ElevationGrid, PlanarPose};
use tilt3d_shared_types::{ELEVATION_UNKNOWN, GridTile, OBSTACLE_UNKNOWN, TILE_CELLS};

use crate::site::SiteTransform;

/// The merged map of the site.
#[derive(Debug)]
pub struct SiteMap {
    grid: ElevationGrid,
    cell_m: f64,
    step_m: f64,
    pub tiles_merged: u64,
    /// Per 100 × 100-cell site block: when a tile last wrote into it and when
    /// it was last aged, seconds ([`Self::age`]).
    blocks: HashMap<(i32, i32), (f64, f64)>,
}

/// Why a region query was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RegionError {
    #[error("region {0:?}: expected x0,y0,x1,y1 in metres (site frame)")]
    Syntax(String),
    #[error("region {0:?}: corners must be finite with x0 < x1 and y0 < y1")]
    Empty(String),
    #[error("region {region:?} spans {tiles} tiles of 100 × 100 cells; at most {max}")]
    TooLarge { region: String, tiles: u64, max: u32 },
}

impl SiteMap {
    pub fn new(cell_m: f64, height_step_m: f64) -> Self {
        let grid = GridConfig { cell_m, height_step_m, ..GridConfig::default() };
        // Unknown stays unknown in the site map: no blind area is height 0 here.
        let smoothing = SmoothingConfig { blind_area: BlindAreaPolicy::Interpolate, ..SmoothingConfig::default() };
        Self {
            grid: ElevationGrid::new(&grid, &smoothing, &FlatnessConfig::default(), 1),
            cell_m,
            step_m: height_step_m,
            tiles_merged: 0,
            blocks: HashMap::new(),
        }
    }

    pub fn grid(&self) -> &ElevationGrid {
        &self.grid
    }

    /// Merges one robot's tile at `now_s`; returns the site cells it wrote.
    pub fn merge(&mut self, tile: &GridTile, site: &SiteTransform, now_s: f64) -> usize {
        let c = self.cell_m;
        let side = TILE_CELLS as f64 * c;
        let (x0, y0) = (f64::from(tile.origin_m) * c, f64::from(tile.origin_n) * c);
        let corners =
            [(x0, y0), (x0 + side, y0), (x0, y0 + side), (x0 + side, y0 + side)].map(|(x, y)| site.to_site(x, y));
        let lo = |f: fn(&(f64, f64)) -> f64| (corners.iter().map(f).fold(f64::INFINITY, f64::min) / c).floor() as i64;
        let hi =
            |f: fn(&(f64, f64)) -> f64| (corners.iter().map(f).fold(f64::NEG_INFINITY, f64::max) / c).ceil() as i64;
        let (m_lo, m_hi, n_lo, n_hi) = (lo(|p| p.0), hi(|p| p.0), lo(|p| p.1), hi(|p| p.1));
        let k = TILE_CELLS as i64;
        for bm in m_lo.div_euclid(k)..=(m_hi - 1).div_euclid(k) {
            for bn in n_lo.div_euclid(k)..=(n_hi - 1).div_euclid(k) {
                let e = self.blocks.entry((bm as i32, bn as i32)).or_insert((now_s, now_s));
                *e = (now_s, now_s);
            }
        }
        let mut written = 0;
        for ms in m_lo..m_hi {
            for ns in n_lo..n_hi {
                let (xr, yr) = site.to_robot((ms as f64 + 0.5) * c, (ns as f64 + 0.5) * c);
                let a = (xr / c).floor() as i64 - i64::from(tile.origin_m);
                let b = (yr / c).floor() as i64 - i64::from(tile.origin_n);
                if !(0..TILE_CELLS as i64).contains(&a) || !(0..TILE_CELLS as i64).contains(&b) {
                    continue;
                }
                let i = a as usize * TILE_CELLS + b as usize;
                let (steps, obstacle) = (tile.elevation_steps[i], tile.obstacle[i]);
                if steps == ELEVATION_UNKNOWN && obstacle == OBSTACLE_UNKNOWN {
                    continue;
                }
                // The middle of the 2 cm step (Eq. 8 floors): re-quantised, the same step.
                let z =
                    if steps == ELEVATION_UNKNOWN { f32::NAN } else { ((f64::from(steps) + 0.5) * self.step_m) as f32 };
                self.grid.import_cell(ms as i32, ns as i32, z, obstacle);
                written += 1;
            }
        }
        self.tiles_merged += 1;
        written
    }

    /// Eq. 14's forgetting where no robot looks any more: every `period_s`,
    /// −1 on each obstacle cell of a site block (100 × 100 cells) that no
    /// tile has written for `period_s`, as the robot forgets, period by
    /// period, the cells it does not see confirmed. A silent robot's
    /// obstacles so fade out within cap × period (9 × 10 s by default)
    /// unless a robot maps them again. Returns the cells decremented.
    pub fn age(&mut self, now_s: f64, period_s: f64) -> u32 {
        if period_s <= 0.0 {
            return 0;
        }
        let k = TILE_CELLS as i32;
        let mut n = 0;
        for (&(bm, bn), (written, aged)) in &mut self.blocks {
            if now_s - *written >= period_s && now_s - *aged >= period_s {
                *aged = now_s;
                n += self.grid.forget_square(bm * k + k / 2, bn * k + k / 2, TILE_CELLS as u32);
            }
        }
        n
    }

    /// The site map's 100 × 100 cells from cell (`m0`, `n0`) as a tile (the
    /// wire type the robots send; `seq` and stamps are the caller's).
    pub fn cut(&self, m0: i32, n0: i32, out: &mut GridTile) {
        out.origin_m = m0;
        out.origin_n = n0;
        for a in 0..TILE_CELLS {
            for b in 0..TILE_CELLS {
                let (m, n) = (m0 + a as i32, n0 + b as i32);
                let i = a * TILE_CELLS + b;
                out.elevation_steps[i] = match self.grid.smoothed_m(m, n) {
                    Some(z) => height_steps(f64::from(z), self.step_m),
                    None => ELEVATION_UNKNOWN,
                };
                out.obstacle[i] = self.grid.obstacle(m, n);
            }
        }
    }

    /// The tile origins (multiples of 100 cells) covering a region given as
    /// `x0,y0,x1,y1` in site metres, at most `max` of them.
    pub fn region_tiles(&self, region: &str, max: u32) -> Result<Vec<(i32, i32)>, RegionError> {
        let v: Vec<f64> = region
            .split(',')
            .map(|s| s.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| RegionError::Syntax(region.into()))?;
        let [x0, y0, x1, y1] = v[..] else { return Err(RegionError::Syntax(region.into())) };
        if !(v.iter().all(|x| x.is_finite() && x.abs() <= tilt3d_config::limits::WORLD_LIMIT_M) && x0 < x1 && y0 < y1) {
            return Err(RegionError::Empty(region.into()));
        }
        let t = TILE_CELLS as f64 * self.cell_m;
        let (a0, a1) = ((x0 / t).floor() as i64, (x1 / t).ceil() as i64);
        let (b0, b1) = ((y0 / t).floor() as i64, (y1 / t).ceil() as i64);
        let tiles = ((a1 - a0) * (b1 - b0)) as u64;
        if tiles > u64::from(max) {
            return Err(RegionError::TooLarge { region: region.into(), tiles, max });
        }
        let k = TILE_CELLS as i64;
        Ok((a0..a1).flat_map(|a| (b0..b1).map(move |b| ((a * k) as i32, (b * k) as i32))).collect())
    }

    /// Writes the map export of docs/interfaces.md into `dir` (frame: the site).
    pub fn export(
        &self,
        dir: &std::path::Path,
        stamp_ns: u64,
        pose: [f64; 3],
    ) -> Result<(), tilt3d_mapper::MapperError> {
        let robot = PlanarPose { x_m: pose[0], y_m: pose[1], heading_deg: pose[2] };
        tilt3d_mapper::write_map_export(&self.grid, dir, stamp_ns, &robot)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bytemuck::Zeroable;

    const CELL: f64 = 0.03;

    /// A tile at `origin` whose cell (a, b) holds height steps a + b and an
    /// obstacle on the row a = 10.
    fn tile(origin: (i32, i32)) -> Box<GridTile> {
        let mut t = Box::new(GridTile::zeroed());
        t.origin_m = origin.0;
        t.origin_n = origin.1;
        for a in 0..TILE_CELLS {
            for b in 0..TILE_CELLS {
                t.elevation_steps[a * TILE_CELLS + b] = (a + b) as i16;
                t.obstacle[a * TILE_CELLS + b] = if a == 10 { 3 } else { 0 };
            }
        }
        t
    }

    #[test]
    fn an_identity_site_copies_the_tile_cell_for_cell() {
        let mut map = SiteMap::new(CELL, 0.02);
        assert_eq!(map.merge(&tile((-50, 20)), &SiteTransform::identity(), 0.0), 10_000);
        let mut out = Box::new(GridTile::zeroed());
        map.cut(-50, 20, &mut out);
        assert_eq!(out.elevation_steps, tile((-50, 20)).elevation_steps);
        assert_eq!(out.obstacle, tile((-50, 20)).obstacle);
    }

    #[test]
    fn a_quarter_turn_puts_each_cell_where_the_transform_says() {
        // Robot frame x along site y, origin at site (30 m, 6 m) (whole cells).
        let site = SiteTransform::new(30.0, 6.0, 90.0);
        let mut map = SiteMap::new(CELL, 0.02);
        assert_eq!(map.merge(&tile((0, 0)), &site, 0.0), 10_000, "a quarter turn covers as many cells");
        for (a, b) in [(0usize, 0usize), (10, 37), (99, 99), (55, 3)] {
            let (xs, ys) = site.to_site((a as f64 + 0.5) * CELL, (b as f64 + 0.5) * CELL);
            let (m, n) = ((xs / CELL).floor() as i32, (ys / CELL).floor() as i32);
            let steps = map.grid().elevation_steps(m, n);
            assert_eq!(steps, Some((a + b) as i16), "robot cell ({a}, {b}) at site cell ({m}, {n})");
            assert_eq!(map.grid().obstacle(m, n), if a == 10 { 3 } else { 0 });
        }
    }

    #[test]
    fn a_tile_at_an_angle_leaves_no_hole_inside_its_footprint() {
        let site = SiteTransform::new(1.0, 2.0, 33.0);
        let mut map = SiteMap::new(CELL, 0.02);
        let written = map.merge(&tile((0, 0)), &site, 0.0);
        // Inverse mapping: each site cell whose centre falls in the tile, once.
        assert!((9_700..=10_300).contains(&written), "{written}");
        // Every site cell whose centre lies well inside the footprint is known.
        for (u, v) in [(0.2, 0.2), (1.5, 1.5), (2.8, 0.1), (0.1, 2.8)] {
            let (xs, ys) = site.to_site(u, v);
            let (m, n) = ((xs / CELL).floor() as i32, (ys / CELL).floor() as i32);
            assert!(map.grid().elevation_steps(m, n).is_some(), "hole at ({u}, {v})");
        }
    }

    #[test]
    fn unknown_cells_of_a_newer_tile_do_not_erase_known_ones() {
        let mut map = SiteMap::new(CELL, 0.02);
        map.merge(&tile((0, 0)), &SiteTransform::identity(), 0.0);
        let mut blank = Box::new(GridTile::zeroed());
        blank.elevation_steps.fill(ELEVATION_UNKNOWN);
        blank.obstacle.fill(OBSTACLE_UNKNOWN);
        blank.elevation_steps[5 * TILE_CELLS + 5] = 77;
        assert_eq!(map.merge(&blank, &SiteTransform::identity(), 1.0), 1);
        assert_eq!(map.grid().elevation_steps(5, 5), Some(77), "the newer known value wins");
        assert_eq!(map.grid().elevation_steps(5, 6), Some(11), "unknown leaves the older value");
    }

    #[test]
    fn obstacles_nobody_refreshes_fade_one_step_per_period_and_refreshed_ones_stay() {
        let mut map = SiteMap::new(CELL, 0.02);
        // Robot A's tile at block (0, 0), robot B's at block (5, 0); both with memory 3 on row 10.
        map.merge(&tile((0, 0)), &SiteTransform::identity(), 0.0);
        map.merge(&tile((500, 0)), &SiteTransform::identity(), 0.0);
        assert_eq!(map.age(5.0, 10.0), 0, "nothing is a period old yet");
        // B keeps mapping its block; A has gone silent.
        for t in [8.0, 16.0, 24.0, 32.0] {
            map.merge(&tile((500, 0)), &SiteTransform::identity(), t);
            map.age(t + 2.0, 10.0);
        }
        // A's block aged at 10 and 26 s (the calls at 18 and 34 s come less
        // than a period after the last ageing).
        assert_eq!(map.grid().obstacle(10, 5), 1, "3 − 2 periods");
        assert_eq!(map.age(36.0, 10.0), 100, "the row of 100 cells, once more");
        assert_eq!(map.grid().obstacle(10, 5), 0);
        assert_eq!(map.grid().obstacle(11, 5), 0, "free cells stay free");
        assert_eq!(map.grid().elevation_steps(10, 5), Some(15), "heights are kept");
        assert_eq!(map.grid().obstacle(510, 5), 3, "a refreshed block keeps its memory");
        assert_eq!(map.age(100.0, 0.0), 0, "period 0: never");
    }

    #[test]
    fn regions_are_parsed_bounded_and_named_when_bad() {
        let map = SiteMap::new(CELL, 0.02);
        // 3 m tiles: [-1, 4] × [0, 2.9] spans tiles -1..2 × 0..1.
        assert_eq!(map.region_tiles("-1,0,4,2.9", 64).unwrap(), vec![(-100, 0), (0, 0), (100, 0)]);
        for bad in ["", "1,2,3", "a,b,c,d", "0,0,0,1", "NaN,0,1,1", "0,0,1e12,1"] {
            assert!(map.region_tiles(bad, 64).is_err(), "{bad:?}");
        }
        let err = map.region_tiles("0,0,100,100", 64).unwrap_err();
        assert!(matches!(err, RegionError::TooLarge { tiles: 1156, .. }), "{err}");
    }
}
