//! The costmap's traversability in simulated worlds (docs/ros2.md): the
//! robot drives up ramps of 5°, 10° and 20° and past a 10 cm step, the whole
//! robot runs in simulated time (`tilt3d-sim offline`), and the map it
//! exports is costed by the bridge's own rules. A 10° ramp must be passable
//! with a cost that rises with the slope; a 20° ramp and the step lethal;
//! a bed of gravel (stones of 1–3 cm as small boxes) costlier than the floor.

use std::path::Path;
use std::process::Command;

use tilt3d_config::TraversabilityConfig;
use tilt3d_mapper::{MapExport, read_map_export};
use tilt3d_ros2::cost::{LETHAL, Traversability, UNKNOWN};
use tilt3d_shared_types::TILE_CELLS;
use tilt3d_tests::{bin, tile_from_export};

const CELL: f64 = 0.03;
const STEP: f64 = 0.02;

/// A world: the robot drives 3 m along x at 0.25 m/s, scanner pitched −45°.
fn scenario(name: &str, extra: &str) -> String {
    format!(
        "name = \"{name}\"\nduration_s = 14.0\nseed = 3\n\
         [mount]\nd0_m = 0.60\nd1_m = 0.025\nd2_m = 0.075\n\
         [robot]\nstart = [0.0, 0.0, 0.0]\nspeed_mps = 0.25\npath = [[3.0, 0.0]]\n\
         [robot.noise]\nodometry_scale = 0.005\ngyro_drift_dps = 0.01\ntilt_sigma_deg = 0.05\n\
         [[turntable]]\nkind = \"hold\"\npan_deg = 0.0\npitch_deg = -45.0\nduration_s = 14.0\n{extra}"
    )
}

fn run(dir: &Path, name: &str, extra: &str) -> MapExport {
    let file = dir.join(format!("{name}.toml"));
    std::fs::write(&file, scenario(name, extra)).unwrap();
    let out = dir.join(name);
    let st = Command::new(bin("tilt3d-sim"))
        .arg("offline")
        .arg(&file)
        .arg("--out")
        .arg(&out)
        .arg("--no-png")
        .status()
        .unwrap();
    assert!(st.success(), "tilt3d-sim offline {name} failed");
    read_map_export(&out).expect("the offline run's export")
}

/// The costmap of the 3 m × 3 m tile whose corner is world (x0, y0).
fn costmap(export: &MapExport, x0: f64, y0: f64) -> Vec<i8> {
    let (m0, n0) = ((x0 / CELL).floor() as i64, (y0 / CELL).floor() as i64);
    let tile = tile_from_export(export, m0, n0, STEP);
    let mut out = vec![0i8; TILE_CELLS * TILE_CELLS];
    Traversability::new(&TraversabilityConfig::default(), CELL, STEP).costmap(&tile, &mut out);
    out
}

/// The known cells of a costmap from [`costmap`] with corner (x0, y0): the
/// world centre of each and its cost.
fn known_cells(c: &[i8], x0: f64, y0: f64) -> impl Iterator<Item = (f64, f64, i8)> + '_ {
    (0..TILE_CELLS * TILE_CELLS).filter(|&i| c[i] != UNKNOWN).map(move |i| {
        let (a, b) = (i / TILE_CELLS, i % TILE_CELLS);
        (x0 + (a as f64 + 0.5) * CELL, y0 + (b as f64 + 0.5) * CELL, c[i])
    })
}

/// Costs of the known cells of the tile's middle (away from its edges and
/// from where the map's coverage ends, where a footprint is half empty).
fn middle_costs(c: &[i8]) -> Vec<i8> {
    let mut v = Vec::new();
    for a in 15..85 {
        for b in 35..65 {
            let x = c[a * TILE_CELLS + b];
            if x != UNKNOWN {
                v.push(x);
            }
        }
    }
    v
}

fn median(mut v: Vec<i8>) -> i8 {
    v.sort();
    v[v.len() / 2]
}

fn share(v: &[i8], f: impl Fn(i8) -> bool) -> f64 {
    v.iter().filter(|&&x| f(x)).count() as f64 / v.len() as f64
}

#[test]
fn ramps_are_graded_by_slope_and_a_twenty_degree_ramp_is_lethal() {
    let dir = tempfile::tempdir().unwrap();
    let mut medians = Vec::new();
    for deg in [5.0, 10.0, 20.0] {
        let e = run(dir.path(), &format!("ramp-{deg}"), &format!("[ground]\nslope_deg = {deg}\n"));
        // The scanned swath ahead of the path, x 0.6..3.6 m.
        let v = middle_costs(&costmap(&e, 0.6, -1.5));
        assert!(v.len() > 1000, "{deg}°: {} known cells", v.len());
        let (passable, lethal) = (share(&v, |x| x < LETHAL), share(&v, |x| x == LETHAL));
        eprintln!(
            "{deg}° ramp: median {} passable {:.1} % lethal {:.1} %",
            median(v.clone()),
            passable * 100.0,
            lethal * 100.0
        );
        match deg {
            10.0 => {
                assert!(passable >= 0.9, "10°: {:.1} % passable", passable * 100.0);
                assert!((1..=99).contains(&median(v.clone())), "10°: graded, median {}", median(v.clone()));
            }
            20.0 => assert!(lethal >= 0.9, "20°: {:.1} % lethal", lethal * 100.0),
            _ => assert!(passable >= 0.95, "5°: {:.1} % passable", passable * 100.0),
        }
        medians.push(median(v));
    }
    assert!(medians[0] < medians[1], "cost rises with slope: {medians:?}");
}

#[test]
fn a_ten_centimetre_step_is_lethal_and_the_floor_beside_it_is_not() {
    let dir = tempfile::tempdir().unwrap();
    // A 60 × 60 cm block of 10 cm beside the path.
    let e = run(dir.path(), "step", "[[box]]\ncenter = [2.0, 0.7]\nsize = [0.60, 0.60, 0.10]\n");
    let (x0, y0) = (0.6, -1.5);
    let c = costmap(&e, x0, y0);
    let (mut edge, mut edge_lethal, mut floor, mut floor_lethal) = (0, 0, 0, 0);
    for (x, y, v) in known_cells(&c, x0, y0) {
        // Distance outside the block's square (0 inside), and to its edge.
        let (dx, dy) = ((x - 2.0).abs() - 0.3, (y - 0.7).abs() - 0.3);
        let outside = dx.max(0.0).hypot(dy.max(0.0));
        let to_edge = if dx <= 0.0 && dy <= 0.0 { -dx.max(dy) } else { outside };
        if to_edge < 0.05 {
            edge += 1;
            edge_lethal += usize::from(v == LETHAL);
        } else if outside > 0.4 && (0.9..3.3).contains(&x) {
            floor += 1;
            floor_lethal += usize::from(v == LETHAL);
        }
    }
    eprintln!("step: edge {edge_lethal}/{edge} lethal, floor {floor_lethal}/{floor} lethal");
    assert!(edge > 30 && edge_lethal as f64 / edge as f64 >= 0.9, "{edge_lethal} of {edge} edge cells lethal");
    assert!(
        floor > 1000 && (floor_lethal as f64 / floor as f64) < 0.01,
        "{floor_lethal} of {floor} floor cells lethal"
    );
}

#[test]
fn gravel_costs_more_than_the_flat_floor_beside_it() {
    let dir = tempfile::tempdir().unwrap();
    // A 0.6 m × 1.2 m bed beside the path, x 1.5..2.7 m, y 0.3..0.9 m: stones
    // of 6–8 cm side and 2–5 cm height on a 9 cm pitch (a fixed pattern, so the
    // run is the same every time). Stones below the map's resolution (3 cm
    // cells, 2 cm steps, the median of Eq. 12) vanish into a flat floor.
    let mut stones = String::new();
    for i in 0..13 {
        for j in 0..7 {
            let h = 0.02 + 0.015 * ((i * 7 + j * 13) % 3) as f64;
            let side = 0.06 + 0.01 * ((i * 5 + j * 3) % 3) as f64;
            let (x, y) = (1.54 + 0.09 * i as f64, 0.34 + 0.09 * j as f64);
            stones += &format!(
                "[[box]]\ncenter = [{x:.3}, {y:.3}]\nsize = [{side:.3}, {side:.3}, {h:.3}]\nyaw_deg = {}\n",
                (i * 17 + j * 29) % 90
            );
        }
    }
    let e = run(dir.path(), "gravel", &stones);
    let (x0, y0) = (0.6, -1.5);
    let c = costmap(&e, x0, y0);
    let (mut gravel, mut floor) = (Vec::new(), Vec::new());
    for (x, y, v) in known_cells(&c, x0, y0) {
        if (1.7..2.5).contains(&x) && (0.45..0.75).contains(&y) {
            gravel.push(v);
        } else if (1.7..2.5).contains(&x) && (-0.75..-0.45).contains(&y) {
            // The same stretch on the other side of the path.
            floor.push(v);
        }
    }
    let mean = |v: &[i8]| v.iter().map(|&x| f64::from(x)).sum::<f64>() / v.len() as f64;
    eprintln!(
        "gravel: {} cells, mean {:.1}, not free {:.1} %, lethal {:.1} %; floor: {} cells, mean {:.1}, not free {:.1} %",
        gravel.len(),
        mean(&gravel),
        share(&gravel, |x| x > 0) * 100.0,
        share(&gravel, |x| x == LETHAL) * 100.0,
        floor.len(),
        mean(&floor),
        share(&floor, |x| x > 0) * 100.0,
    );
    assert!(gravel.len() > 100 && floor.len() > 100, "{} gravel, {} floor cells seen", gravel.len(), floor.len());
    // The map's 3 cm cells, 2 cm steps and median (Eq. 12) flatten much of a
    // stone bed: costlier, not impassable.
    assert!(mean(&gravel) > mean(&floor) + 1.0, "gravel {:.1} vs floor {:.1}", mean(&gravel), mean(&floor));
    assert!(share(&gravel, |x| x > 0) >= 0.05 + 3.0 * share(&floor, |x| x > 0), "gravel is graded more often");
    assert!(share(&floor, |x| x == LETHAL) < 0.01);
}
