//! The 3DTK nodding-LMS scans (tests/data/3dtk-tilting-lms, tests/data/README.md)
//! replayed into map exports: the floor cells at the reference height, both
//! scans' floors on one surface in the world frame, and the outputs
//! (beam files, PNG, PLY) consistent with each other and with 3DTK's
//! geometry.

use std::path::{Path, PathBuf};
use std::time::Instant;

use tilt3d_config::RobotConfig;
use tilt3d_mapper::datasets::tdtk as dataset;
use tilt3d_mapper::{BeamLog, MapExport, read_map_export};
use tilt3d_replay::tdtk::{self, TdtkOptions};
use tilt3d_replay::{PLY_FILE, PNG_FILE, ReplaySummary, ply};

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/3dtk-tilting-lms").join(name)
}

fn replay(name: &str, out: &Path) -> (ReplaySummary, MapExport, dataset::TdtkPose) {
    replay_with(name, out, &RobotConfig::default())
}

fn replay_with(name: &str, out: &Path, cfg: &RobotConfig) -> (ReplaySummary, MapExport, dataset::TdtkPose) {
    let t = Instant::now();
    let s = tdtk::replay_3dtk(&data(name), out, cfg, &TdtkOptions::default(), &mut |_| {}).unwrap();
    eprintln!("{name}: replayed in {:.2} s", t.elapsed().as_secs_f64());
    let pose = dataset::load_frames(&data(&format!("{name}.frames"))).unwrap();
    (s, read_map_export(out).unwrap(), pose)
}

/// Percentile `q` (0..1) of `v`.
fn percentile(v: &[f64], q: f64) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// 3DTK's own points (`scanNNN.3d`) placed by 3DTK's pose convention
/// (p_world = M·p + t in its frame) and only then converted to our axes:
/// per grid cell the (sum, min, max, count) of the heights inside the
/// replay's height band (the ceiling above it is not in the map).
fn tdtk_world_cells(
    name: &str,
    pose: &dataset::TdtkPose,
    cell_m: f64,
) -> std::collections::HashMap<(i64, i64), (f64, f64, f64, usize)> {
    let text = std::fs::read_to_string(data(&format!("{name}.3d"))).unwrap();
    let mut cells = std::collections::HashMap::new();
    for l in text.lines() {
        let v: Vec<f64> = l.split_whitespace().map(|t| t.parse().unwrap()).collect();
        let w = dataset::to_tilt3d_frame(pose.apply_cm([v[0], v[1], v[2]])).map(|c| c / 100.0);
        if w[2] > TdtkOptions::default().max_height_m {
            continue;
        }
        let e = cells.entry(((w[0] / cell_m).floor() as i64, (w[1] / cell_m).floor() as i64)).or_insert((
            0.0,
            f64::INFINITY,
            f64::NEG_INFINITY,
            0,
        ));
        e.0 += w[2];
        e.1 = e.1.min(w[2]);
        e.2 = e.2.max(w[2]);
        e.3 += 1;
    }
    cells
}

/// 3DTK's own flat floor cells of a scan (`tdtk_world_cells`): 1–6 m from the
/// scanner's tilt axis `axis`, points spread ≤ 2 cm, mean 25–75 cm below the
/// axis. Mean height per cell.
fn raw_floor_cells(
    raw: &std::collections::HashMap<(i64, i64), (f64, f64, f64, usize)>,
    cell_m: f64,
    axis: [f64; 3],
) -> std::collections::HashMap<(i64, i64), f64> {
    raw.iter()
        .filter_map(|(&k, &(sum, lo, hi, count))| {
            let r = ((k.0 as f64 + 0.5) * cell_m - axis[0]).hypot((k.1 as f64 + 0.5) * cell_m - axis[1]);
            let z = sum / count as f64;
            ((1.0..=6.0).contains(&r) && hi - lo <= 0.02 && (-0.75..-0.25).contains(&(z - axis[2]))).then_some((k, z))
        })
        .collect()
}

/// Issue 15's real-data check of the edge-aware filter on both 3DTK scans (a
/// nodding LMS: the DAF runs with σ_system): the share of 3DTK's own flat
/// floor cells that lie within 3 cm of the map, and the share of beams within
/// 8 m of the scanner each filter rejects, by reason. Measured (README
/// "Beyond the DAF"): the targets (≥ 99 % of the floor, no more
/// rejected than the DAF) are not met yet; what is asserted is that the
/// edge-aware filter keeps the floor no worse than the DAF and rejects under
/// 10 % of the beams, so a change that made either worse fails here.
#[test]
fn edge_aware_filter_on_the_real_floor_against_the_daf() {
    use tilt3d_config::FilterKind;
    for name in ["scan000", "scan001"] {
        let mut shares = Vec::new();
        // The DAF, the edge-aware filter, and that with edge keeping.
        for (kind, keep_observed_m) in
            [(FilterKind::Daf, 0.0), (FilterKind::EdgeAware, 0.0), (FilterKind::EdgeAware, 0.03)]
        {
            let dir = tempfile::tempdir().unwrap();
            let mut cfg = RobotConfig::default();
            cfg.filter.kind = kind;
            cfg.smoothing.keep_observed_m = keep_observed_m;
            let (summary, e, pose) = replay_with(name, dir.path(), &cfg);
            let axis = pose.to_tilt3d().translation;
            let (_, points) = ply::read(&dir.path().join(PLY_FILE)).unwrap();
            let near: Vec<_> = points
                .iter()
                .filter(|p| {
                    let d = nalgebra::Vector3::from(p.xyz_m.map(f64::from)) - axis;
                    d.norm() <= 8.0
                })
                .collect();
            let rejected = near.iter().filter(|p| p.decision != 0).count() as f64 / near.len() as f64;
            let raw = tdtk_world_cells(name, &pose, e.meta.cell_m);
            let floor = raw_floor_cells(&raw, e.meta.cell_m, [axis.x, axis.y, axis.z]);
            let compared: Vec<f64> = floor
                .iter()
                .filter_map(|(&(m, n), &z)| e.elevation_at(m, n).map(|h| (f64::from(h) - z).abs()))
                .collect();
            let within = compared.iter().filter(|&&d| d <= 0.03).count() as f64 / compared.len() as f64;
            let by_reason = summary.counters.rejected_by_reason;
            eprintln!(
                "{name} {kind:?}, keep_observed_m {keep_observed_m}: {:.2} % of {} beams within 8 m rejected (all beams by reason: daf {}, mixed {}, \
                 pulse {}, isolated {}); {:.2} % of {} raw flat floor cells within 3 cm of the map",
                rejected * 100.0,
                near.len(),
                by_reason[1],
                by_reason[2],
                by_reason[3],
                by_reason[4],
                within * 100.0,
                compared.len()
            );
            assert!(compared.len() > 300, "{name}: {} floor cells compared", compared.len());
            shares.push((rejected, within));
        }
        let ((_, daf_within), (edge_rejected, edge_within), (_, kept_within)) = (shares[0], shares[1], shares[2]);
        // Edge keeping keeps more of the floor where it was seen (the issue's
        // 99 % is not reached yet: README "Beyond the DAF").
        assert!(kept_within >= edge_within + 0.01, "{name}: floor within 3 cm {edge_within} → {kept_within} kept");
        assert!(
            edge_within >= daf_within - 0.005,
            "{name}: floor within 3 cm: edge-aware {edge_within}, DAF {daf_within}"
        );
        assert!(edge_rejected < 0.10, "{name}: edge-aware rejects {edge_rejected} of the beams within 8 m");
    }
}

#[test]
fn floors_at_the_reference_height_and_one_floor_in_the_world() {
    let d0 = tempfile::tempdir().unwrap();
    let d1 = tempfile::tempdir().unwrap();
    let mut floors = Vec::new();
    for (name, dir, reference_cm) in [("scan000", &d0, -40.74), ("scan001", &d1, -41.29)] {
        let (s, e, pose) = replay(name, dir.path());
        assert_eq!(s.scans, 226);
        let world = pose.to_tilt3d();

        // 1. The reference height (tests/data/README.md, scanner frame): the
        //    replay's accepted world points taken back into the scanner
        //    frame by the inverse .frames pose, fitted as the mapper's test
        //    fits them.
        let (_, points) = ply::read(&dir.path().join(PLY_FILE)).unwrap();
        let local: Vec<[f64; 3]> = points
            .iter()
            .filter(|p| p.decision == 0)
            .map(|p| {
                let q = world.apply_inverse(&nalgebra::Vector3::from(p.xyz_m.map(f64::from)));
                [q.x, q.y, q.z]
            })
            .collect();
        let fit = dataset::floor_plane(&local).expect("a floor");
        let (h, rms, n) = (fit.height_m, fit.rms_m, fit.points);
        let own: Vec<[f64; 3]> = std::fs::read_to_string(data(&format!("{name}.3d")))
            .unwrap()
            .lines()
            .map(|l| {
                let v: Vec<f64> = l.split_whitespace().map(|t| t.parse().unwrap()).collect();
                dataset::to_tilt3d_frame([v[0], v[1], v[2]]).map(|c| c / 100.0)
            })
            .collect();
        let own_fit = dataset::floor_plane(&own).expect("a floor");
        let (own_h, own_rms) = (own_fit.height_m, own_fit.rms_m);
        eprintln!(
            "{name}: floor {:.2} cm below the tilt axis (rms {:.2} cm, {n} accepted points); same fit on 3DTK's own \
             points {:.2} cm (rms {:.2}); README {reference_cm}",
            h * 100.0,
            rms * 100.0,
            own_h * 100.0,
            own_rms * 100.0
        );
        // As the mapper's check of this data (issue 4): within 1 cm of 3DTK's
        // own points and of the README's reference, rms ≤ 2.5 cm.
        assert!((h - own_h).abs() <= 0.01, "{name}: {h} vs 3DTK's points {own_h}");
        assert!((h * 100.0 - reference_cm).abs() <= 1.0, "{name}: floor {} cm vs {reference_cm}", h * 100.0);
        assert!(rms * 100.0 <= 2.5, "{name}: rms {}", rms * 100.0);

        // 2. The map in the world frame against 3DTK's own points in 3DTK's
        //    world: on every cell 1–6 m from the scanner whose points spread
        //    by ≤ 2 cm (one surface) inside a neighbourhood of such cells
        //    within 2 cm of it (the export is smoothed: median + Eq. 12 over
        //    the 5 × 5 window), the exported height matches their mean.
        let axis = world.translation;
        let raw = tdtk_world_cells(name, &pose, e.meta.cell_m);
        let mut diffs = Vec::new();
        let mut floor_cells = std::collections::HashMap::new();
        let flat_mean = |m: i64, n: i64| {
            raw.get(&(m, n)).and_then(|&(sum, lo, hi, count)| (hi - lo <= 0.02).then(|| sum / count as f64))
        };
        for &(m, n) in raw.keys() {
            let c = e.meta.cell_m;
            let r = ((m as f64 + 0.5) * c - axis.x).hypot((n as f64 + 0.5) * c - axis.y);
            let Some(z) = e.elevation_at(m, n) else { continue };
            let Some(mean) = flat_mean(m, n) else { continue };
            // Every observed cell of the 5 × 5 window on the same surface,
            // and at least half of them observed.
            let window: Vec<Option<f64>> = (-2..=2)
                .flat_map(|dm| (-2..=2).map(move |dn| (m + dm, n + dn)))
                .filter(|k| raw.contains_key(k))
                .map(|(a, b)| flat_mean(a, b))
                .collect();
            let interior = window.len() >= 13 && window.iter().all(|v| v.is_some_and(|v| (v - mean).abs() <= 0.02));
            if !(1.0..=6.0).contains(&r) || !interior {
                continue;
            }
            diffs.push((f64::from(z) - mean).abs());
        }
        // Floor cells: free cells (judged flat, obstacle memory 0) 1–6 m
        // from the scanner and 25–75 cm below its tilt axis.
        for a in 0..e.rows {
            for b in 0..e.cols {
                let (z, o) = (e.elevation_m[a * e.cols + b], e.obstacle[a * e.cols + b]);
                let (m, n) = (e.meta.m0 + a as i64, e.meta.n0 + b as i64);
                let c = e.meta.cell_m;
                let r = ((m as f64 + 0.5) * c - axis.x).hypot((n as f64 + 0.5) * c - axis.y);
                if o == 0 && (1.0..=6.0).contains(&r) && (-0.75..-0.25).contains(&(f64::from(z) - axis.z)) {
                    floor_cells.insert((m, n), f64::from(z));
                }
            }
        }
        let (med, p90) = (percentile(&diffs, 0.5), percentile(&diffs, 0.9));
        eprintln!(
            "{name}: {} flat cells vs 3DTK's own world points: median |Δz| {:.2} cm, 90 % {:.2} cm",
            diffs.len(),
            med * 100.0,
            p90 * 100.0
        );
        assert!(diffs.len() > 1000, "{}", diffs.len());
        assert!(med < 0.005 && p90 < 0.015, "{med} {p90}");

        // 3. The floor cells in the world frame: their median height and spread.
        let z: Vec<f64> = floor_cells.values().copied().collect();
        let (p5, p50, p95) = (percentile(&z, 0.05), percentile(&z, 0.5), percentile(&z, 0.95));
        eprintln!(
            "{name}: {} floor cells, world z median {:.2} cm, 5–95 % {:.2} … {:.2} cm (spread {:.2} cm)",
            z.len(),
            p50 * 100.0,
            p5 * 100.0,
            p95 * 100.0,
            (p95 - p5) * 100.0
        );
        assert!(z.len() > 3000, "{}", z.len());
        let raw_floor = raw_floor_cells(&raw, e.meta.cell_m, [axis.x, axis.y, axis.z]);
        floors.push((p50, p95 - p5, floor_cells, raw_floor));
    }
    // Both scans' floors are one floor in the world frame (scan001 placed by
    // its registered pose 1.57 m ahead): where both see the floor, the two
    // maps differ by what 3DTK's own points, registered by the same pose,
    // differ by (the registration leaves a few cm between the scans' floors).
    let common = |a: &std::collections::HashMap<(i64, i64), f64>, b: &std::collections::HashMap<(i64, i64), f64>| {
        let d: Vec<f64> = b.iter().filter_map(|(k, zb)| a.get(k).map(|za| zb - za)).collect();
        let abs: Vec<f64> = d.iter().map(|v| v.abs()).collect();
        (d.len(), percentile(&d, 0.5), percentile(&abs, 0.9))
    };
    let (m0, spread0, map0, raw0) = &floors[0];
    let (m1, spread1, map1, raw1) = &floors[1];
    let (n_map, d_map, p90_map) = common(map0, map1);
    let (n_raw, d_raw, p90_raw) = common(raw0, raw1);
    eprintln!(
        "world floor: scan000 median {:.2} cm, scan001 median {:.2} cm; scan001 − scan000 where both see the floor: \
         maps {:.2} cm (90 % |Δz| {:.2} cm, {n_map} cells), 3DTK's own points {:.2} cm (90 % {:.2} cm, {n_raw} cells)",
        m0 * 100.0,
        m1 * 100.0,
        d_map * 100.0,
        p90_map * 100.0,
        d_raw * 100.0,
        p90_raw * 100.0
    );
    assert!(n_map > 1000 && n_raw > 300, "{n_map} {n_raw}");
    assert!((d_map - d_raw).abs() < 0.01, "maps {d_map} vs 3DTK's points {d_raw}");
    assert!(d_map.abs() < 0.05 && p90_map < 0.08, "{d_map} {p90_map}");
    // Near-level: within 1–6 m of either scanner the floor cells span less
    // than 20 cm (5–95 %): a floor dropping by a few cm per metre along x,
    // not a tilted frame.
    assert!(*spread0 < 0.2 && *spread1 < 0.2, "{spread0} {spread1}");
}

#[test]
fn outputs_agree_with_each_other_and_with_3dtk_geometry() {
    let dir = tempfile::tempdir().unwrap();
    let (s, e, pose) = replay("scan001", dir.path());
    // The PNG decodes to the rendered map.
    let png = std::fs::read(dir.path().join(PNG_FILE)).unwrap();
    let img = tilt3d_render::decode_png(&png).unwrap();
    assert!(img.width >= e.cols && img.height >= e.rows, "{} × {}", img.width, img.height);
    // PLY: a valid header whose vertex count is the accepted plus the
    // DAF-rejected points; green vertices = decision-0 beams of the beam log.
    let bytes = std::fs::read(dir.path().join(PLY_FILE)).unwrap();
    let h = ply::parse_header(&bytes).unwrap();
    assert_eq!(h.format, "binary_little_endian");
    let props: Vec<&str> = h.properties.iter().map(|p| p.1.as_str()).collect();
    assert_eq!(props[..6], ["x", "y", "z", "red", "green", "blue"]);
    assert_eq!(bytes.len(), h.header_bytes + h.vertex_count * ply::VERTEX_BYTES);
    let beams = BeamLog::read(dir.path()).unwrap();
    assert_eq!((beams.rows(), beams.width), (226, 360));
    let used = beams.decision.iter().filter(|&&d| d == 0).count();
    let (_, points) = ply::read(&dir.path().join(PLY_FILE)).unwrap();
    assert_eq!(points.iter().filter(|p| p.decision == 0).count(), used);
    assert_eq!(s.ply_accepted, used);

    // Every PLY vertex is 3DTK's own point of that beam (r·(cos a, sin a·sin t,
    // sin a·cos t), the cm-rounded range) placed by the .frames pose and
    // converted to our axes: the mapper's Eq. 1–2, 6–7 path (green) and the
    // replay's transform (red) against 3DTK's geometry. DAF-rejected beams
    // are in the PLY when their point lies inside the map's range and
    // height band, like the points the map uses.
    let scan = dataset::load(&data("scan001_ranges_cm.txt")).unwrap();
    let world = pose.to_tilt3d();
    let grid = RobotConfig::default().grid;
    let band = grid.min_height_m..=TdtkOptions::default().max_height_m;
    let mut k = 0;
    let mut worst = 0.0f64;
    for i in 0..beams.rows() {
        for j in 0..beams.width {
            let d = beams.decision[i * beams.width + j];
            let r = beams.range_cm[i * beams.width + j];
            if !(d == 0 || (d == 2 && f64::from(r) <= grid.max_range_m * 100.0)) {
                continue;
            }
            let q = dataset::to_tilt3d_frame(dataset::point_3dtk(
                f64::from(r),
                dataset::beam_angle_deg(j),
                scan.slices[i].tilt_deg,
            ));
            let w = world.apply(&nalgebra::Vector3::from(q.map(|v| v / 100.0)));
            if d == 2 && !band.contains(&w.z) {
                continue;
            }
            let p = points[k];
            assert_eq!(p.decision, d);
            for c in 0..3 {
                worst = worst.max((f64::from(p.xyz_m[c]) - w[c]).abs());
            }
            k += 1;
        }
    }
    assert_eq!(k, points.len());
    assert_eq!(h.vertex_count, k);
    assert_eq!(s.ply_rejected, k - used);
    eprintln!("scan001: {k} PLY vertices, worst deviation from 3DTK's geometry {:.3} mm", worst * 1000.0);
    assert!(worst < 1e-4, "{worst} m");
}
