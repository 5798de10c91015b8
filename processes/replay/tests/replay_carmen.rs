//! The csail CARMEN log (tests/data/carmen-lms, tests/data/README.md) replayed
//! as a 2-D scan plane: the building's walls come out as obstacle lines.

use std::path::PathBuf;
use std::time::Instant;

use tilt3d_config::RobotConfig;
use tilt3d_mapper::{BeamLog, read_map_export};
use tilt3d_replay::carmen::{self, CarmenOptions};

fn csail() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/carmen-lms/csail-corrected.log.gz")
}

/// Sizes of the 8-connected components of `mask` (rows × cols), with the
/// diagonal of each one's bounding box in cells.
fn components(mask: &[bool], rows: usize, cols: usize) -> Vec<(usize, f64)> {
    let mut seen = vec![false; mask.len()];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for start in 0..mask.len() {
        if !mask[start] || seen[start] {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let (mut n, mut a0, mut a1, mut b0, mut b1) = (0usize, usize::MAX, 0usize, usize::MAX, 0usize);
        while let Some(k) = stack.pop() {
            n += 1;
            let (a, b) = (k / cols, k % cols);
            (a0, a1, b0, b1) = (a0.min(a), a1.max(a), b0.min(b), b1.max(b));
            for da in -1i64..=1 {
                for db in -1i64..=1 {
                    let (x, y) = (a as i64 + da, b as i64 + db);
                    if x < 0 || y < 0 || x >= rows as i64 || y >= cols as i64 {
                        continue;
                    }
                    let q = x as usize * cols + y as usize;
                    if mask[q] && !seen[q] {
                        seen[q] = true;
                        stack.push(q);
                    }
                }
            }
        }
        out.push((n, ((a1 - a0) as f64).hypot((b1 - b0) as f64)));
    }
    out.sort_by_key(|c| std::cmp::Reverse(c.0));
    out
}

#[test]
fn csail_walls_are_obstacle_lines() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = RobotConfig::default();
    let height = 0.40;
    let opts = CarmenOptions { scanner_height_m: Some(height), ..CarmenOptions::default() };
    let t = Instant::now();
    let s = carmen::replay_carmen(&csail(), dir.path(), &cfg, &opts, &mut |_| {}).unwrap();
    let secs = t.elapsed().as_secs_f64();
    assert_eq!(s.scans, 406);
    let e = read_map_export(dir.path()).unwrap();
    let (rows, cols) = (e.rows, e.cols);
    let cell = e.meta.cell_m;
    assert_eq!(e.meta.frame, "world");

    // Wall cells: observed at the scan-plane height (the export's smoothed
    // heights; the blind cells read 0 under the imposed policy).
    let wall: Vec<bool> = e.elevation_m.iter().map(|&z| (z - height as f32).abs() <= 0.05).collect();
    let walls = wall.iter().filter(|&&w| w).count();
    let wall_obstacle = wall.iter().zip(&e.obstacle).filter(|(w, o)| **w && **o >= 1).count();
    let obstacle: Vec<bool> = e.obstacle.iter().map(|&o| o >= 1).collect();
    let obstacles = obstacle.iter().filter(|&&o| o).count();
    let free = e.obstacle.iter().filter(|&&o| o == 0).count();
    let unknown = e.obstacle.iter().filter(|&&o| o < 0).count();
    let comps = components(&obstacle, rows, cols);
    let long: Vec<&(usize, f64)> = comps.iter().filter(|c| c.1 * cell >= 5.0).collect();
    let longest_m = comps.iter().map(|c| c.1).fold(0.0, f64::max) * cell;
    let in_long: usize = long.iter().map(|c| c.0).sum();
    // Other heights than 0 and h: none (the only points are wall hits at h).
    let odd =
        e.elevation_m.iter().filter(|z| !z.is_nan() && z.abs() > 0.01 && (**z - height as f32).abs() > 0.05).count();
    eprintln!(
        "csail: {} scans in {secs:.2} s; export {rows} × {cols} cells; {walls} wall cells, {:.1} % of them obstacle; \
         {obstacles} obstacle / {free} free / {unknown} unknown cells (free/unknown {:.3}); {} obstacle components, \
         {} spanning ≥ 5 m holding {:.1} % of the obstacle cells, longest {longest_m:.1} m; {odd} cells at other heights; \
         DAF rejected {} of {} ranged beams",
        s.scans,
        100.0 * wall_obstacle as f64 / walls as f64,
        free as f64 / unknown as f64,
        comps.len(),
        long.len(),
        100.0 * in_long as f64 / obstacles as f64,
        s.counters.beams_daf_rejected,
        s.counters.beams_used + s.counters.beams_daf_rejected + s.counters.beams_unused,
    );
    assert!(walls > 20_000, "{walls}");
    assert!(wall_obstacle as f64 >= 0.8 * walls as f64, "{wall_obstacle} of {walls} wall cells are obstacles");
    // Lines, not speckle: most obstacle cells belong to components spanning
    // several metres, and there are many such walls.
    assert!(long.len() >= 10, "{} long components", long.len());
    assert!(in_long as f64 >= 0.5 * obstacles as f64, "{in_long} of {obstacles}");
    assert!(longest_m >= 20.0, "{longest_m}");
    // Free space is where the robot drove: far more free than obstacle
    // cells, and the unknown rest is the bounding box outside the building.
    assert!(free > 5 * obstacles, "{free} free vs {obstacles} obstacle cells");
    assert!((0.1..10.0).contains(&(free as f64 / unknown as f64)), "{free} free vs {unknown} unknown");
    assert!(odd < walls / 100, "{odd}");
    // Every cell of the robot's path (more than 30 cm from a wall) is free.
    let path = tilt3d_mapper::npy::read::<f32>(&dir.path().join(tilt3d_replay::PATH_FILE)).unwrap();
    assert_eq!(path.shape, vec![406, 3]);
    let (mut on_path, mut path_free) = (0, 0);
    for p in path.data.chunks(3) {
        let (m, n) = ((f64::from(p[0]) / cell).floor() as i64, (f64::from(p[1]) / cell).floor() as i64);
        let (a, b) = ((m - e.meta.m0) as usize, (n - e.meta.n0) as usize);
        let near_wall = (a.saturating_sub(10)..(a + 11).min(rows))
            .any(|x| (b.saturating_sub(10)..(b + 11).min(cols)).any(|y| obstacle[x * cols + y]));
        if !near_wall {
            on_path += 1;
            path_free += usize::from(e.obstacle[a * cols + b] == 0);
        }
    }
    eprintln!("csail: {path_free} of {on_path} path cells away from walls are free");
    assert!(on_path > 200 && path_free as f64 >= 0.95 * on_path as f64, "{path_free} of {on_path}");

    // The beam log: one row per scan, the log's 361 beams.
    let beams = BeamLog::read(dir.path()).unwrap();
    assert_eq!((beams.rows(), beams.width), (406, 361));
    assert_eq!(beams.seq[..3], [0, 2, 4], "scan k is fed as seq 2k: no DAF scan neighbours");
}

#[test]
fn csail_subset_and_scanner_height_default() {
    // The default height is the configuration's scanner centre (d₀ + d₁).
    let dir = tempfile::tempdir().unwrap();
    let cfg = RobotConfig::default();
    let opts = CarmenOptions { max_scans: Some(40), ..CarmenOptions::default() };
    let s = carmen::replay_carmen(&csail(), dir.path(), &cfg, &opts, &mut |_| {}).unwrap();
    assert_eq!(s.scans, 40);
    let e = read_map_export(dir.path()).unwrap();
    let h = (cfg.mount.d0_m + cfg.mount.d1_m) as f32;
    let walls = e.elevation_m.iter().filter(|&&z| (z - h).abs() <= 0.05).count();
    assert!(walls > 2000, "{walls} cells at {h} m");
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join(tilt3d_replay::SUMMARY_FILE)).unwrap()).unwrap();
    assert_eq!(info["scanner_height_m"].as_f64(), Some(f64::from(h)));
    assert_eq!(info["imposed"]["smoothing.blind_area"], "zero");
}
