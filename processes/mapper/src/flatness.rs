//! Flatness and obstacle memory (system.md §9, Eq. 13–14): the update rule,
//! the front-strip verdict navigation reads and the local map tile.
//!
//! The gradient itself (Eq. 13, max |A − A_neighbour| over the 8
//! neighbours) is [`ElevationGrid::gradient_m`]; it is judged on the
//! unquantised smoothed heights against `threshold_cm` (4 cm), so a 5 cm step
//! is an obstacle and a 3 cm step is not wherever the surfaces fall inside
//! their 2 cm steps.

use tilt3d_config::FlatnessConfig;
use tilt3d_shared_types::{ELEVATION_UNKNOWN, FlatnessVerdict, GridTile, OBSTACLE_UNKNOWN, StripState, TILE_CELLS};

use crate::grid::{ElevationGrid, height_steps};

/// Eq. 14 on one observation of a cell: above the threshold the memory grows
/// by `obstacle_increment` (default 2) up to `obstacle_cap` (9); at or below
/// it the cell is free (0). An unknown cell (−1) starts from 0.
pub fn obstacle_update(memory: i8, above_threshold: bool, cfg: &FlatnessConfig) -> i8 {
    if above_threshold {
        let cap = cfg.obstacle_cap.clamp(1, i32::from(i8::MAX));
        (i32::from(memory.max(0)) + cfg.obstacle_increment).min(cap) as i8
    } else {
        0
    }
}

/// The robot's planar pose for strips and tiles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarPose {
    pub x_m: f64,
    pub y_m: f64,
    pub heading_deg: f64,
}

/// The strip's counts and worst gradient (system.md §9).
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
    let cell = grid.cell_m();
    let (s, c) = pose.heading_deg.to_radians().sin_cos();
    let mut sum = StripSummary::default();
    let half = f64::from(cfg.strip_width_cells) / 2.0;
    for a in 0..cfg.strip_depth_cells {
        let ahead = cfg.strip_offset_m + (f64::from(a) + 0.5) * cell;
        for b in 0..cfg.strip_width_cells {
            let left = (f64::from(b) + 0.5 - half) * cell;
            let x = pose.x_m + c * ahead - s * left;
            let y = pose.y_m + s * ahead + c * left;
            let Some((m, n)) = grid.cell_of(x, y) else {
                sum.unknown_cells = sum.unknown_cells.saturating_add(1);
                continue;
            };
            let Some((mem, height, gradient)) = grid.strip_cell(m, n) else {
                sum.unknown_cells = sum.unknown_cells.saturating_add(1);
                continue;
            };
            if mem >= 1 {
                sum.obstacle_cells = sum.obstacle_cells.saturating_add(1);
            }
            if height.is_none() {
                sum.unknown_cells = sum.unknown_cells.saturating_add(1);
            } else {
                sum.known_cells = sum.known_cells.saturating_add(1);
                if let Some(g) = gradient {
                    sum.worst_gradient_cm = sum.worst_gradient_cm.max(g * 100.0);
                }
            }
        }
    }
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
    let (m0, n0) = (m - half, n - half);
    tile.origin_m = m0;
    tile.origin_n = n0;
    tile.robot_x_mm = (pose.x_m * 1000.0).round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32;
    tile.robot_y_mm = (pose.y_m * 1000.0).round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32;
    tile.robot_heading_cdeg = (crate::history::wrap_deg(pose.heading_deg) * 100.0).round() as i32;
    tile.elevation_steps.fill(ELEVATION_UNKNOWN);
    tile.obstacle.fill(OBSTACLE_UNKNOWN);
    let step = grid.config().height_step_m;
    let zero_blind = grid.smoothing.blind_area == tilt3d_config::BlindAreaPolicy::Zero;
    grid.for_rect(m0, n0, TILE_CELLS, TILE_CELLS, |a, b, c, l| {
        let i = a * TILE_CELLS + b;
        let mut z = c.smooth[l];
        if z.is_nan() && zero_blind {
            z = 0.0;
        }
        if !z.is_nan() {
            tile.elevation_steps[i] = height_steps(f64::from(z), step);
        }
        tile.obstacle[i] = c.obstacle[l];
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq14_update_rule() {
        let cfg = FlatnessConfig::default();
        assert_eq!(obstacle_update(-1, true, &cfg), 2);
        assert_eq!(obstacle_update(2, true, &cfg), 4);
        assert_eq!(obstacle_update(8, true, &cfg), 9, "cap 9");
        assert_eq!(obstacle_update(9, true, &cfg), 9);
        assert_eq!(obstacle_update(9, false, &cfg), 0, "g ≤ threshold → free");
        assert_eq!(obstacle_update(-1, false, &cfg), 0);
        let prose = FlatnessConfig { obstacle_increment: 1, ..cfg };
        assert_eq!(obstacle_update(0, true, &prose), 1);
    }
}
