//! Flatness and obstacle memory (docs/system.md §9, Eq. 13–14): the update rule,
//! the front-strip verdict navigation reads and the local map tile.
//!
//! The gradient itself (Eq. 13, max |A − A_neighbour| over the 8
//! neighbours) is [`ElevationGrid::gradient_m`]; it is judged on the
//! unquantised smoothed heights against `threshold_cm` (4 cm), so a 5 cm step
//! is an obstacle and a 3 cm step is not wherever the surfaces fall inside
//! their 2 cm steps.

use tilt3d_config::FlatnessConfig;
use tilt3d_shared_types::{ELEVATION_UNKNOWN, FlatnessVerdict, GridTile, OBSTACLE_UNKNOWN, StripState, TILE_CELLS};

use crate::grid::{ElevationGrid, IndexTracker, StripReader, height_steps};

/// The robot's planar pose for strips and tiles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarPose {
    pub x_m: f64,
    pub y_m: f64,
    pub heading_deg: f64,
}

/// The strip's counts and worst gradient (docs/system.md §9).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StripSummary {
    pub obstacle_cells: u16,
    pub unknown_cells: u16,
    pub known_cells: u16,
    pub worst_gradient_cm: f32,
}

/// Judges the `strip_width_cells` × `strip_depth_cells` strip in front of the
/// robot: cell (a, b) of the strip is the grid cell under the point
/// `strip_offset_m + (a + ½)·cell` ahead and `(b + ½ − width/2)·cell` to the
/// left of the robot, in its heading. Obstacle when any cell's memory is ≥ 1;
/// otherwise unknown when more than `strip_max_unknown_fraction` of the
/// cells are unknown; otherwise free.
pub fn judge_strip(grid: &ElevationGrid, cfg: &FlatnessConfig, pose: &PlanarPose) -> (StripState, StripSummary) {
    let (obstacle, known, worst_gradient_cm) = if grid.smoothing.blind_area == tilt3d_config::BlindAreaPolicy::Zero {
        strip_counts::<true>(grid, cfg, pose)
    } else {
        strip_counts::<false>(grid, cfg, pose)
    };
    // Every cell is known or unknown (off the map, in no chunk, or NaN).
    let unknown = cfg.strip_width_cells * cfg.strip_depth_cells - known;
    let sat = |v: u32| v.min(u32::from(u16::MAX)) as u16;
    let sum = StripSummary {
        obstacle_cells: sat(obstacle),
        unknown_cells: sat(unknown),
        known_cells: sat(known),
        worst_gradient_cm,
    };
    let total = f64::from(cfg.strip_width_cells * cfg.strip_depth_cells);
    let state = if sum.obstacle_cells > 0 {
        StripState::Obstacle
    } else if f64::from(sum.unknown_cells) > cfg.strip_max_unknown_fraction * total {
        StripState::Unknown
    } else {
        StripState::Free
    };
    (state, sum)
}

/// The strip's (obstacle cells, known cells, worst gradient in cm), without
/// per-cell branches (known/unknown is data, not a pattern the CPU can
/// predict). The order of the cells does not matter (counts and a maximum).
fn strip_counts<const ZERO_BLIND: bool>(
    grid: &ElevationGrid,
    cfg: &FlatnessConfig,
    pose: &PlanarPose,
) -> (u32, u32, f32) {
    let (cell, inv_cell) = (grid.cell_m(), grid.inv_cell_m());
    let (s, c) = pose.heading_deg.to_radians().sin_cos();
    let half = f64::from(cfg.strip_width_cells) / 2.0;
    let mut cells = StripReader::<ZERO_BLIND>::new(grid);
    let (mut obstacle, mut known) = (0u32, 0u32);
    let mut worst_cm = StripSummary::default().worst_gradient_cm;
    // The lateral terms s·left and c·left per column, a block at a time:
    // x = (x_r + c·ahead) − s·left and y = (y_r + s·ahead) + c·left as the
    // per-cell expressions evaluate them.
    const BLOCK: usize = 128;
    let (mut s_left, mut c_left) = ([0.0f64; BLOCK], [0.0f64; BLOCK]);
    let width = cfg.strip_width_cells as usize;
    for b0 in (0..width).step_by(BLOCK) {
        let cols = BLOCK.min(width - b0);
        for k in 0..cols {
            let left = ((b0 + k) as f64 + 0.5 - half) * cell;
            s_left[k] = s * left;
            c_left[k] = c * left;
        }
        for a in 0..cfg.strip_depth_cells {
            let ahead = cfg.strip_offset_m + (f64::from(a) + 0.5) * cell;
            let (x_row, y_row) = (pose.x_m + c * ahead, pose.y_m + s * ahead);
            // Eq. 8 as ElevationGrid::cell_of, from the row's previous cell.
            let (mut mt, mut nt) = (IndexTracker::new(), IndexTracker::new());
            for (&sl, &cl) in s_left[..cols].iter().zip(&c_left[..cols]) {
                // Off the map: unknown.
                let Some(m) = mt.index(x_row - sl, cell, inv_cell) else { continue };
                let Some(n) = nt.index(y_row + cl, cell, inv_cell) else { continue };
                // No chunk: (−1, NaN, NaN), an unknown cell like any other.
                let (mem, height, gradient) = cells.read(m, n);
                obstacle += u32::from(mem >= 1);
                known += u32::from(!height.is_nan());
                // NaN (no gradient, or an unknown cell) never compares greater:
                // the maximum of the known gradients (all ≥ +0) as f32::max.
                let g_cm = gradient * 100.0;
                worst_cm = if g_cm > worst_cm { g_cm } else { worst_cm };
            }
        }
    }
    (obstacle, known, worst_cm)
}

/// Fills a [`FlatnessVerdict`]'s strip fields (the caller sets `seq`,
/// `stamp_ns` and the scan fields).
pub fn fill_verdict(v: &mut FlatnessVerdict, state: StripState, sum: &StripSummary, degraded: bool) {
    v.worst_gradient_cm = sum.worst_gradient_cm;
    v.obstacle_cells = sum.obstacle_cells;
    v.unknown_cells = sum.unknown_cells;
    v.known_cells = sum.known_cells;
    v.state = state as u8;
    v.degraded = u8::from(degraded);
}

/// Fills the 100 × 100 local map centred on the robot in place: origin cell
/// = robot cell − 50; smoothed elevation in 2 cm steps (Eq. 8) or
/// [`ELEVATION_UNKNOWN`], obstacle memory or −1. No allocation.
pub fn fill_tile(grid: &ElevationGrid, pose: &PlanarPose, tile: &mut GridTile) {
    let half = (TILE_CELLS / 2) as i32;
    let (m, n) = grid.cell_of(pose.x_m, pose.y_m).unwrap_or((0, 0));
    tile.robot_x_mm = (pose.x_m * 1000.0).round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32;
    tile.robot_y_mm = (pose.y_m * 1000.0).round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32;
    tile.robot_heading_cdeg = (tilt3d_shared_types::wrap_deg(pose.heading_deg) * 100.0).round() as i32;
    fill_tile_cells(grid, m - half, n - half, tile);
}

/// The cells of the tile whose first cell is (`m0`, `n0`), and that origin;
/// the robot fields are left as they are (a replay cuts the tile a recording
/// holds at that recording's origin).
pub fn fill_tile_cells(grid: &ElevationGrid, m0: i32, n0: i32, tile: &mut GridTile) {
    tile.origin_m = m0;
    tile.origin_n = n0;
    tile.elevation_steps.fill(ELEVATION_UNKNOWN);
    tile.obstacle.fill(OBSTACLE_UNKNOWN);
    let step = grid.config().height_step_m;
    let zero_blind = grid.smoothing.blind_area == tilt3d_config::BlindAreaPolicy::Zero;
    // Slice by slice, so the compiler can run the Eq. 8 divisions side by
    // side: one per cell, they were most of the tile's cost.
    grid.for_rect(m0, n0, TILE_CELLS, TILE_CELLS, |a, b0, c, l0, len| {
        let i0 = a * TILE_CELLS + b0;
        for (e, &z) in tile.elevation_steps[i0..i0 + len].iter_mut().zip(&c.smooth[l0..l0 + len]) {
            let z = if z.is_nan() && zero_blind { 0.0 } else { z };
            *e = if z.is_nan() { ELEVATION_UNKNOWN } else { height_steps(f64::from(z), step) };
        }
        tile.obstacle[i0..i0 + len].copy_from_slice(&c.obstacle[l0..l0 + len]);
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tile cut across four chunks and past the mapped area holds, cell
    /// for cell, what the grid's per-cell reads say (Eq. 8 steps, obstacle
    /// memory, unknown outside), under both blind-area policies.
    #[test]
    fn a_tile_across_chunks_holds_each_cells_own_values() {
        use bytemuck::Zeroable;
        use tilt3d_config::{BlindAreaPolicy, GridConfig, SmoothingConfig};
        for blind_area in [BlindAreaPolicy::Interpolate, BlindAreaPolicy::Zero] {
            let smoothing = SmoothingConfig { blind_area, ..SmoothingConfig::default() };
            let mut g = ElevationGrid::new(&GridConfig::default(), &smoothing, &FlatnessConfig::default(), 4000);
            let cell = g.cell_m();
            // Around the corner of four chunks at the origin, with gaps, a
            // slope and a 12 cm box, heights on both sides of 0.
            let mut st = crate::grid::GridScanStats::default();
            g.begin_scan();
            for i in -40..40 {
                for j in -30..45 {
                    if (i * 7 + j * 3) % 5 == 0 {
                        continue;
                    }
                    let z = 0.004 * f64::from(i) - 0.003 * f64::from(j) + if (5..12).contains(&i) { 0.12 } else { 0.0 };
                    g.add_point((f64::from(i) + 0.5) * cell, (f64::from(j) + 0.5) * cell, z, &mut st);
                }
            }
            g.end_scan(None, &mut st);
            g.set_obstacle(3, -2, 5);
            let mut tile: Box<GridTile> = Box::new(GridTile::zeroed());
            let (m0, n0) = (-70, -20);
            fill_tile_cells(&g, m0, n0, &mut tile);
            let mut known = 0;
            for a in 0..TILE_CELLS {
                for b in 0..TILE_CELLS {
                    let (m, n) = (m0 + a as i32, n0 + b as i32);
                    let i = a * TILE_CELLS + b;
                    let want = g.elevation_steps(m, n).unwrap_or(ELEVATION_UNKNOWN);
                    assert_eq!(tile.elevation_steps[i], want, "{blind_area:?} cell {m},{n}");
                    assert_eq!(tile.obstacle[i], g.obstacle(m, n), "{blind_area:?} cell {m},{n}");
                    known += usize::from(want != ELEVATION_UNKNOWN);
                }
            }
            assert!(known > 3000, "{blind_area:?}: {known} known cells");
            assert_eq!(tile.obstacle[(3 - m0) as usize * TILE_CELLS + (-2 - n0) as usize], 5);
        }
    }
}
