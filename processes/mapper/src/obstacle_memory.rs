//! Obstacle memory (docs/system.md §9, Eq. 14): the update rule of one
//! cell's memory on one observation, which the grid applies to every cell
//! it re-smooths and the CARMEN replay to its 2-D cells.

use tilt3d_config::FlatnessConfig;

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
