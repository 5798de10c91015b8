//! A moving obstacle that left its cells stops occupying them (docs/system.md §9,
//! grid.rs "lowering needs free-space evidence"): a pedestrian walks through
//! the area a stationary robot maps by nodding its table, and leaves it.

use std::path::Path;

use tilt3d_config::RobotConfig;
use tilt3d_mapper::read_map_export;
use tilt3d_sim::Scenario;
use tilt3d_sim::offline::{OfflineOptions, run_offline};

/// The pedestrian walks from (1.5, −1) along +y at 1 m/s: it is inside
/// y ∈ [−1.25, 3.25] until t ≈ 4.3 s and beyond the 8 m map range after ~9 s.
fn scenario(duration_s: f64) -> Scenario {
    let text = format!(
        "name = \"pedestrian-leaves\"\nduration_s = {duration_s}\nseed = 5\n\
         [robot]\nstart = [0.0, 0.0, 0.0]\n\
         [[turntable]]\nkind = \"nod\"\npan_deg = 0.0\npitch_min_deg = -50.0\npitch_max_deg = -10.0\n\
         duration_s = {duration_s}\n\
         [[pedestrian]]\npath = [[1.5, -1.0], [1.5, 40.0]]\nspeed_mps = 1.0\nradius_m = 0.25\nheight_m = 1.70\n"
    );
    Scenario::from_toml_str(&text, "pedestrian-leaves").unwrap()
}

/// Obstacle cells of the final map within 0.5 m of the pedestrian's line
/// x = 1.5 for y ∈ [−0.8, 3.0].
fn obstacles_on_the_walk(duration_s: f64, robot: RobotConfig, dir: &Path) -> usize {
    let opts = OfflineOptions { out_dir: dir.to_path_buf(), robot, write_png: false };
    run_offline(&scenario(duration_s), &opts).unwrap();
    let e = read_map_export(dir).unwrap();
    let c = e.meta.cell_m;
    let mut count = 0;
    for a in 0..e.rows {
        for b in 0..e.cols {
            let x = ((a as i64 + e.meta.m0) as f64 + 0.5) * c;
            let y = ((b as i64 + e.meta.n0) as f64 + 0.5) * c;
            if (x - 1.5).abs() <= 0.5 && (-0.8..=3.0).contains(&y) && e.obstacle[a * e.cols + b] >= 1 {
                count += 1;
            }
        }
    }
    count
}

#[test]
fn a_pedestrian_that_walked_away_leaves_no_obstacle_behind() {
    let dir = tempfile::tempdir().unwrap();
    // While it walks there, it is in the map...
    let during = obstacles_on_the_walk(2.5, RobotConfig::default(), dir.path());
    // ...and after it left, the floor seen through its former place frees it.
    let dir = tempfile::tempdir().unwrap();
    let after = obstacles_on_the_walk(20.0, RobotConfig::default(), dir.path());
    // Without free-space evidence no height is ever lowered: it would stay.
    let mut never_lower = RobotConfig::default();
    never_lower.grid.free_space_cells = 0;
    let dir = tempfile::tempdir().unwrap();
    let stuck = obstacles_on_the_walk(20.0, never_lower, dir.path());
    eprintln!("obstacle cells on the walk: {during} while walking, {after} after it left, {stuck} if never lowered");
    assert!(during >= 20, "the pedestrian was not mapped: {during}");
    assert!(stuck >= 20, "the control does not keep the pedestrian: {stuck}");
    assert!(after <= 3, "{after} obstacle cells left behind");
}
