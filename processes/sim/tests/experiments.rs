//! The experiments of docs/system.md §11, reproduced offline with the bundled
//! scenarios, scored against the simulator's ground truth (metrics.json).
//!
//! About experiment 1's two numbers: with σ_static = 1 cm noise on cm-quantised
//! ranges, δ = 1 cm (the design's value for a still scene) loses a few % of
//! clean beams (docs/system.md §7 expects up to ~10 % at δ = σ), and δ = 2 cm
//! keeps the loss well under 2 % but lets more mixed pixels through (a mixed
//! pixel passes when the same beam of an adjacent scan happened to mix to a
//! similar range). Both ends of that trade-off are checked.

use std::path::Path;

use tilt3d_config::RobotConfig;
use tilt3d_mapper::read_map_export;
use tilt3d_sim::Scenario;
use tilt3d_sim::metrics::Metrics;
use tilt3d_sim::offline::{OfflineOptions, run_offline};

fn run(name: &str, robot: RobotConfig, dir: &Path) -> Metrics {
    let s = Scenario::bundled(name).expect("bundled");
    let opts = OfflineOptions { out_dir: dir.to_path_buf(), robot, write_png: true };
    run_offline(&s, &opts).unwrap_or_else(|e| panic!("{name}: {e}")).metrics
}

fn print(m: &Metrics) {
    eprintln!("{}", serde_json::to_string_pretty(m).unwrap());
}

#[test]
fn experiment_1_mixed_pixel_edge_at_delta_1cm() {
    let dir = tempfile::tempdir().unwrap();
    let m = run("mixed-pixel-edge", RobotConfig::default(), dir.path());
    print(&m);
    assert!(m.mixed_pixel_beams >= 100, "too few mixed pixels to judge: {}", m.mixed_pixel_beams);
    let mixed = m.mixed_pixel_rejection_rate.unwrap();
    let lost = m.clean_beam_loss_rate.unwrap();
    assert!(mixed >= 0.94, "mixed pixels rejected {mixed}");
    assert!(lost <= 0.10, "clean beams lost {lost}");
}

#[test]
fn experiment_1_mixed_pixel_edge_at_delta_2cm() {
    let dir = tempfile::tempdir().unwrap();
    // δ = σ_static + v_target/25 with v_target = 25 cm/s counted while still: 2 cm.
    let mut robot = RobotConfig::default();
    robot.daf.v_target_when_still = true;
    robot.daf.v_target_cmps = 25.0;
    let m = run("mixed-pixel-edge", robot, dir.path());
    print(&m);
    let mixed = m.mixed_pixel_rejection_rate.unwrap();
    let lost = m.clean_beam_loss_rate.unwrap();
    assert!(lost < 0.02, "clean beams lost {lost}");
    assert!(mixed >= 0.90, "mixed pixels rejected {mixed}");
}

#[test]
fn experiment_2_rotating_table_removes_pulse_noise() {
    let dir = tempfile::tempdir().unwrap();
    let m = run("rotating-table", RobotConfig::default(), dir.path());
    print(&m);
    assert!(m.pulse_noise_beams >= 500, "too little pulse noise to judge: {}", m.pulse_noise_beams);
    let r = m.pulse_noise_rejection_rate.unwrap();
    assert!(r >= 0.95, "pulse noise rejected {r}");
    assert!(m.clean_beam_loss_rate.unwrap() < 0.02, "{:?}", m.clean_beam_loss_rate);
    assert!(m.all_required_objects_marked, "{:?}", m.objects);
}

/// The obstacle cells of the map near one wall, as seen from the robot: the
/// cell centres within `band_m` of the wall's centre line, between `trim_m`
/// from either end of the visible part `from`–`to`, as (along, across)
/// coordinates in metres (across > 0 away from the robot at the origin).
fn wall_obstacle_cells(
    e: &tilt3d_mapper::MapExport,
    from: [f64; 2],
    to: [f64; 2],
    trim_m: f64,
    band_m: f64,
) -> Vec<(f64, f64)> {
    let c = e.meta.cell_m;
    let (dx, dy) = (to[0] - from[0], to[1] - from[1]);
    let len = dx.hypot(dy);
    let (ux, uy) = (dx / len, dy / len);
    // The normal pointing away from the origin (the robot's side is across < 0).
    let (mut nx, mut ny) = (-uy, ux);
    if nx * from[0] + ny * from[1] < 0.0 {
        (nx, ny) = (-nx, -ny);
    }
    let mut out = Vec::new();
    for a in 0..e.rows {
        for b in 0..e.cols {
            if e.obstacle[a * e.cols + b] < 1 {
                continue;
            }
            let x = ((a as i64 + e.meta.m0) as f64 + 0.5) * c;
            let y = ((b as i64 + e.meta.n0) as f64 + 0.5) * c;
            let (rx, ry) = (x - from[0], y - from[1]);
            let along = rx * ux + ry * uy;
            let across = rx * nx + ry * ny;
            if along >= trim_m && along <= len - trim_m && across.abs() <= band_m {
                out.push((along, across));
            }
        }
    }
    out
}

/// The wall's obstacle line, sampled per cell of length: for each cell-long
/// bin along the wall (from `trim_m` to `len_m − trim_m`) the mean across
/// offset of its obstacle cells, `None` for an empty bin.
fn line_centres(pts: &[(f64, f64)], trim_m: f64, len_m: f64, cell_m: f64) -> Vec<Option<(f64, f64)>> {
    let bins = ((len_m - 2.0 * trim_m) / cell_m).floor() as usize;
    let mut sum = vec![(0.0, 0usize); bins];
    for &(a, c) in pts {
        let k = ((a - trim_m) / cell_m).floor() as usize;
        if k < bins {
            sum[k].0 += c;
            sum[k].1 += 1;
        }
    }
    sum.iter()
        .enumerate()
        .map(|(k, &(s, n))| (n > 0).then(|| (trim_m + (k as f64 + 0.5) * cell_m, s / n as f64)))
        .collect()
}

/// Least-squares line across = a + b·along through the bin centres:
/// (RMS residual m, angle to the wall °, intercept a, slope b).
fn fit_line(centres: &[(f64, f64)]) -> (f64, f64, f64, f64) {
    let n = centres.len() as f64;
    let (ma, mc) = (centres.iter().map(|p| p.0).sum::<f64>() / n, centres.iter().map(|p| p.1).sum::<f64>() / n);
    let (mut saa, mut sac) = (0.0, 0.0);
    for &(a, c) in centres {
        saa += (a - ma) * (a - ma);
        sac += (a - ma) * (c - mc);
    }
    let b = sac / saa;
    let a0 = mc - b * ma;
    let rss: f64 = centres.iter().map(|&(a, c)| (c - a0 - b * a).powi(2)).sum();
    ((rss / n).sqrt(), b.atan().to_degrees(), a0, b)
}

/// The longest run of empty bins of [`line_centres`], in cells.
fn longest_gap_cells(centres: &[Option<(f64, f64)>]) -> usize {
    let (mut best, mut run) = (0, 0);
    for c in centres {
        run = if c.is_some() { 0 } else { run + 1 };
        best = best.max(run);
    }
    best
}

#[test]
fn experiment_3_wall_corner_gives_straight_continuous_walls() {
    let dir = tempfile::tempdir().unwrap();
    let m = run("wall-corner", RobotConfig::default(), dir.path());
    print(&m);
    let e = read_map_export(dir.path()).unwrap();
    let s = Scenario::bundled("wall-corner").unwrap();
    let c = e.meta.cell_m;
    // The walls as seen from the robot at the origin: wall 0 at x = 2 for
    // y ∈ [0, 2] (beyond the corner it is hidden), wall 1 at y = 2 for x ∈ [0, 2].
    // 0.15 m off each end: the corner and the free ends are edges, not line.
    let visible: [([f64; 2], [f64; 2]); 2] = [([2.0, 0.0], [2.0, 2.0]), ([0.0, 2.0], [2.0, 2.0])];
    let trim = 0.15;
    for (i, (from, to)) in visible.iter().enumerate() {
        let len = (to[0] - from[0]).hypot(to[1] - from[1]);
        let half_thickness = s.walls[i].thickness_m / 2.0;
        // Everything within 0.5 m of the wall's centre line counts: a stray
        // or doubled line there shows in the fit.
        let pts = wall_obstacle_cells(&e, *from, *to, trim, 0.5);
        let centres = line_centres(&pts, trim, len, c);
        let gap = longest_gap_cells(&centres);
        let known: Vec<(f64, f64)> = centres.iter().flatten().copied().collect();
        let (rms_m, angle_deg, a0, b) = fit_line(&known);
        let offset_mid_m = a0 + b * 0.5 * len;
        // Cells off the fitted line by more than 4 cells: a blob or a second line.
        let stray = pts.iter().filter(|&&(a, x)| (x - a0 - b * a).abs() > 4.0 * c).count();
        eprintln!(
            "wall {i}: {} obstacle cells, {}/{} bins marked, longest gap {gap} cells; line fit rms {:.2} cm, \
             angle {angle_deg:.2}°, at {:.1} cm from the centre line (near face at {:.1} cm); {stray} cells > 4 cells off it",
            pts.len(),
            known.len(),
            centres.len(),
            rms_m * 100.0,
            offset_mid_m * 100.0,
            -half_thickness * 100.0
        );
        // Continuous: no stretch of the wall longer than 2 cells (6 cm) without an obstacle cell.
        assert!(gap <= 2, "wall {i}: a gap of {gap} cells");
        // Straight: the line's centre wanders by at most one cell RMS from a
        // straight fit, parallel to the wall within 2°, at the wall's near
        // face (the side the robot sees) within 3 cells, with ≤ 2 % of the
        // cells off it.
        assert!(rms_m <= c, "wall {i}: residual {rms_m} m");
        assert!(angle_deg.abs() <= 2.0, "wall {i}: line at {angle_deg}° to the wall");
        assert!((offset_mid_m + half_thickness).abs() <= 3.0 * c, "wall {i}: line {offset_mid_m} m off the centre");
        assert!(stray as f64 <= 0.02 * pts.len() as f64, "wall {i}: {stray} of {} cells off the line", pts.len());
    }
    assert!(m.false_obstacle_rate_open_floor.unwrap() < 0.005);
}

#[test]
fn experiment_4_obstacle_course_marks_every_obstacle_of_5cm() {
    let dir = tempfile::tempdir().unwrap();
    let m = run("obstacle-course", RobotConfig::default(), dir.path());
    print(&m);
    for o in &m.objects {
        if o.must_be_marked {
            assert!(o.marked, "{} {} ({} cm) not marked: {o:?}", o.kind, o.index, o.height_cm);
        }
    }
    let three_cm = m.objects.iter().find(|o| o.kind == "box" && o.index == 0).unwrap();
    assert_eq!(three_cm.height_cm, 3.0);
    assert!(three_cm.observed_cells > 50, "the 3 cm box was not even seen: {three_cm:?}");
    assert!(!three_cm.marked, "the 3 cm box is marked: {three_cm:?}");
    let false_rate = m.false_obstacle_rate_open_floor.unwrap();
    assert!(m.open_floor_cells > 10_000 && false_rate < 0.005, "{false_rate} of {}", m.open_floor_cells);
    // The robot drove 8 m with odometry and gyro errors: the map saw real drift.
    assert!(m.final_position_error_m > 0.01 && m.final_position_error_m < 0.2, "{}", m.final_position_error_m);

    // map.png shows the 20 cm box in the obstacle colour.
    let png = tilt3d_render::decode_png(&std::fs::read(dir.path().join("map.png")).unwrap()).unwrap();
    let (map, overlay) = tilt3d_render::load_export(dir.path()).unwrap();
    let (_, layout) = tilt3d_render::render(&map, &overlay);
    let e = read_map_export(dir.path()).unwrap();
    let c = e.meta.cell_m;
    let b = &Scenario::bundled("obstacle-course").unwrap().boxes[3];
    let mut red = 0;
    let mut inside = 0;
    for k in -6..=6 {
        for l in -6..=6 {
            let (x, y) = (b.center[0] + k as f64 * 0.03, b.center[1] + l as f64 * 0.03);
            let (m_, n_) = ((x / c).floor() as i64, (y / c).floor() as i64);
            if e.obstacle.get(((m_ - e.meta.m0) as usize) * e.cols + (n_ - e.meta.n0) as usize).copied().unwrap_or(-1)
                >= 1
            {
                inside += 1;
                let (px, py) = layout.cell_to_pixel(m_, n_).unwrap();
                red += usize::from(png.pixel(px, py) == Some(tilt3d_render::OBSTACLE_RGB));
            }
        }
    }
    assert!(inside > 0, "no obstacle cell on the 20 cm box");
    assert_eq!(red, inside, "obstacle cells of the 20 cm box not drawn in the obstacle colour");
}

/// The obstacle course's first 8 s: robot motion, drift, a pedestrian,
/// every noise source.
/// docs/system.md §9: a 5 cm step is an obstacle and a 3 cm one is not, on
/// the real pipeline's map and not only on a clean step. Over 5 seeds of the
/// obstacle course the 5 cm box's outline (its cells within one cell of the
/// footprint's edge that the map knows) is marked on ≥ 80 % of those cells,
/// the 3 cm box nowhere, and the open floor stays free.
#[test]
fn experiment_4_a_5cm_box_outline_is_marked_and_a_3cm_box_never_over_5_seeds() {
    let dir = tempfile::tempdir().unwrap();
    let course = Scenario::bundled("obstacle-course").unwrap();
    let (mut marked, mut observed) = (0, 0);
    for seed in 1..=5 {
        let mut s = course.clone();
        s.seed = seed;
        let opts = OfflineOptions {
            out_dir: dir.path().join(format!("s{seed}")),
            robot: RobotConfig::default(),
            write_png: false,
        };
        let m = run_offline(&s, &opts).unwrap().metrics;
        let of = |h: f64| m.objects.iter().find(|o| o.kind == "box" && (o.height_cm - h).abs() < 0.01).unwrap();
        let (five, three) = (of(5.0), of(3.0));
        assert!(three.observed_cells > 50 && !three.marked, "seed {seed}: the 3 cm box: {three:?}");
        marked += five.edge_cells_marked;
        observed += five.edge_cells_observed;
        let false_rate = m.false_obstacle_rate_open_floor.unwrap();
        assert!(false_rate < 0.001, "seed {seed}: false floor {false_rate}");
    }
    assert!(observed > 250, "the 5 cm box's outline was hardly seen: {observed} cells");
    assert!(marked as f64 >= 0.8 * observed as f64, "5 cm box outline: {marked} of {observed} cells marked");
}

fn short_course() -> Scenario {
    let mut s = Scenario::bundled("obstacle-course").unwrap();
    s.duration_s = 8.0;
    s
}

#[test]
fn same_seed_gives_identical_files() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let opts = |d: &Path| OfflineOptions { out_dir: d.to_path_buf(), robot: RobotConfig::default(), write_png: true };
    run_offline(&short_course(), &opts(a.path())).unwrap();
    run_offline(&short_course(), &opts(b.path())).unwrap();
    let mut names: Vec<_> = std::fs::read_dir(a.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    names.sort();
    assert!(names.len() >= 12, "{names:?}");
    for n in &names {
        let (x, y) = (std::fs::read(a.path().join(n)).unwrap(), std::fs::read(b.path().join(n)).unwrap());
        assert!(x == y, "{n:?} differs between two runs with the same seed");
    }
    // And a different seed changes the noise.
    let mut s = short_course();
    s.seed += 1;
    let c = tempfile::tempdir().unwrap();
    run_offline(&s, &opts(c.path())).unwrap();
    let r = |d: &Path| std::fs::read(d.join("beams_range_cm.npy")).unwrap();
    assert_ne!(r(a.path()), r(c.path()));
}

#[test]
fn corrupted_telegrams_are_dropped_and_truth_rows_stay_aligned() {
    let mut s = short_course();
    s.scanner.crc_error_rate = 0.1;
    let dir = tempfile::tempdir().unwrap();
    let opts = OfflineOptions { out_dir: dir.path().to_path_buf(), robot: RobotConfig::default(), write_png: false };
    let m = run_offline(&s, &opts).unwrap().metrics;
    let c = &m.counts;
    eprintln!("{c:?}");
    assert_eq!(c.scan_requests, 200);
    assert!(c.telegrams_corrupted >= 10 && c.telegrams_corrupted <= 35, "{c:?}");
    let rejected = c.decoder_rejected_bad_crc + c.decoder_rejected_other;
    assert!(rejected >= c.telegrams_corrupted, "{c:?}");
    // Every corrupted telegram is lost, and nothing else is.
    assert_eq!(c.telegrams_lost, c.telegrams_corrupted, "{c:?}");
    assert_eq!(c.scans_decoded, c.scan_requests - c.telegrams_corrupted, "{c:?}");
    assert_eq!(c.scans_mapped, c.scans_decoded);
    // One truth row per beam row, same scans in the same order.
    let beams = tilt3d_mapper::BeamLog::read(dir.path()).unwrap();
    let truth_seq = tilt3d_mapper::npy::read::<u32>(&dir.path().join("truth_seq.npy")).unwrap();
    let truth_label = tilt3d_mapper::npy::read::<u8>(&dir.path().join("truth_label.npy")).unwrap();
    let truth_range = tilt3d_mapper::npy::read::<f32>(&dir.path().join("truth_range_cm.npy")).unwrap();
    assert_eq!(truth_seq.data, beams.seq);
    assert_eq!(truth_label.shape, vec![beams.rows(), 361]);
    assert_eq!(truth_range.shape, vec![beams.rows(), 361]);
    // The sequence has gaps where telegrams were lost.
    let gaps = beams.seq.windows(2).filter(|w| w[1] != w[0] + 1).count();
    assert!(gaps > 0);
}
