//! The mapping core on real tilting-LMS scans (tests/data/3dtk-tilting-lms,
//! tests/data/README.md): floor plane at the reference height, DAF rejections at
//! depth edges, the room's elevation grid exported.

use std::path::PathBuf;

use tilt3d_config::RobotConfig;
use tilt3d_mapper::datasets::tdtk;
use tilt3d_mapper::{BeamDecision, Mapper, ScanReport, read_map_export};

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/3dtk-tilting-lms").join(name)
}

/// The scanner sits on the tilt axis (d₁ = d₂ = 0) and heights are measured
/// from it (d₀ = 0); a still robot in a static room (v_target = 0), the
/// table nodding: δ = σ_system (Eq. 11, 3 cm up to 5 m).
fn config() -> RobotConfig {
    let mut cfg = RobotConfig::default();
    cfg.mount.d0_m = 0.0;
    cfg.mount.d1_m = 0.0;
    cfg.mount.d2_m = 0.0;
    cfg.daf.v_target_cmps = 0.0;
    cfg
}

fn run(name: &str) -> (Mapper, Vec<ScanReport>, tdtk::TdtkScan) {
    let scan = tdtk::load(&data(name)).unwrap();
    assert_eq!(scan.slices.len(), 226);
    let mut m = Mapper::new(&config()).unwrap();
    let mut reports = Vec::new();
    for step in scan.replay(1_000_000_000, 40_000_000) {
        for t in &step.turntable {
            m.push_turntable(t).unwrap();
        }
        for p in &step.pose {
            m.push_pose(p).unwrap();
        }
        if let Some(r) = m.process_scan(&step.scan) {
            reports.push(r.clone());
        }
    }
    reports.extend(m.flush().cloned());
    assert_eq!(reports.len(), 226);
    (m, reports, scan)
}

/// Floor candidates of 3DTK's own points (`scanNNN.3d`, converted to our
/// frame): 1–6 m away horizontally, more than 10 cm below the tilt axis.
fn raw_floor_candidates(name: &str) -> Vec<[f64; 3]> {
    let text = std::fs::read_to_string(data(name)).unwrap();
    text.lines()
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|t| t.parse().unwrap()).collect();
            tdtk::to_tilt3d_frame([v[0] / 100.0, v[1] / 100.0, v[2] / 100.0])
        })
        .filter(|p| (1.0..=6.0).contains(&p[0].hypot(p[1])) && p[2] < -0.1)
        .collect()
}

fn check_scan(name: &str, reference_cm: f64) {
    let (m, reports, _) = run(name);
    // Floor: used points 1–6 m away horizontally and more than 10 cm below the
    // tilt axis; the fit finds the floor among them.
    let mut floor = Vec::new();
    for r in &reports {
        for j in 0..r.value_count {
            if r.decisions[j] != BeamDecision::Used as u8 {
                continue;
            }
            let p = r.points_world_m[j].map(f64::from);
            let h = p[0].hypot(p[1]);
            if (1.0..=6.0).contains(&h) && p[2] < -0.1 {
                floor.push(p);
            }
        }
    }
    let plane = tdtk::floor_plane(&floor).expect("a floor");
    let (h, hrms, slope) = (plane.height_m, plane.rms_m, plane.slope_x.hypot(plane.slope_y));
    let raw = tdtk::floor_plane(&raw_floor_candidates(&name.replace("_ranges_cm.txt", ".3d"))).expect("a floor");
    let (raw_h, raw_rms) = (raw.height_m, raw.rms_m);
    eprintln!(
        "{name}: floor plane {:.2} cm below the tilt axis (rms {:.2} cm, slope {:.1} cm/m, {} candidates); same fit on 3DTK's own points {:.2} cm (rms {:.2}); README reference {reference_cm}",
        h * 100.0,
        hrms * 100.0,
        slope * 100.0,
        floor.len(),
        raw_h * 100.0,
        raw_rms * 100.0
    );
    assert!(floor.len() > 5000, "{}", floor.len());
    // The pipeline (cm-rounded ranges → DAF → Eq. 1–2) reproduces the floor of
    // 3DTK's own xyz points.
    assert!((h - raw_h).abs() * 100.0 <= 1.0, "{name}: {} vs 3DTK's points {}", h * 100.0, raw_h * 100.0);
    // tests/data/README.md: −40.74 / −41.29 cm (rms 2.1 / 1.7) — issue 4: within
    // 1 cm, rms ≤ 2.5 cm. The candidates below the axis hold a second
    // level ~7 cm under the floor in scan000 (−0.50 vs −0.43 m peaks of
    // its height histogram): the ±4 cm band keeps it out of the fit.
    assert!((h * 100.0 - reference_cm).abs() <= 1.0, "{name}: floor {} cm vs {reference_cm}", h * 100.0);
    assert!(hrms * 100.0 <= 2.5, "{name}: rms {}", hrms * 100.0);

    // The elevation grid agrees with 3DTK's own points cell by cell: on every
    // cell 1–6 m away whose points spread by ≤ 2 cm (one surface), the
    // grid's unquantised height matches their mean.
    let g = m.grid();
    let text = std::fs::read_to_string(data(&name.replace("_ranges_cm.txt", ".3d"))).unwrap();
    let mut raw = std::collections::HashMap::<(i32, i32), (f64, f64, f64, usize)>::new();
    for l in text.lines() {
        let v: Vec<f64> = l.split_whitespace().map(|t| t.parse().unwrap()).collect();
        let p = tdtk::to_tilt3d_frame([v[0] / 100.0, v[1] / 100.0, v[2] / 100.0]);
        if !(1.0..=6.0).contains(&p[0].hypot(p[1])) {
            continue;
        }
        let e = raw.entry(g.cell_of(p[0], p[1]).unwrap()).or_insert((0.0, f64::INFINITY, f64::NEG_INFINITY, 0));
        e.0 += p[2];
        e.1 = e.1.min(p[2]);
        e.2 = e.2.max(p[2]);
        e.3 += 1;
    }
    let mut diffs: Vec<f64> = raw
        .iter()
        .filter(|(_, e)| e.2 - e.1 <= 0.02)
        .filter_map(|(&(cm, cn), e)| g.raw_m(cm, cn).map(|z| (f64::from(z) - e.0 / e.3 as f64).abs()))
        .collect();
    diffs.sort_by(f64::total_cmp);
    let (med, p90) = (diffs[diffs.len() / 2], diffs[diffs.len() * 9 / 10]);
    eprintln!(
        "{name}: {} flat cells compared with 3DTK's points: median |Δz| {:.2} cm, 90 % {:.2} cm",
        diffs.len(),
        med * 100.0,
        p90 * 100.0
    );
    assert!(diffs.len() > 2000, "{}", diffs.len());
    assert!(med < 0.005 && p90 < 0.015, "{med} {p90}");

    // DAF rejections concentrate at depth edges: a beam is "at a depth edge"
    // when the ranges of its 5 × 5 (slice, beam) window span more than 30 cm.
    let ranges: Vec<&[u16]> = reports.iter().map(|r| r.ranges()).collect();
    let at_edge = |i: usize, j: usize| {
        let (mut lo, mut hi) = (u16::MAX, 0u16);
        for row in &ranges[i.saturating_sub(2)..(i + 3).min(ranges.len())] {
            for &v in &row[j.saturating_sub(2)..(j + 3).min(360)] {
                if v < tilt3d_shared_types::NO_ECHO_MIN {
                    lo = lo.min(v);
                    hi = hi.max(v);
                }
            }
        }
        hi > lo && hi - lo > 30
    };
    let (mut ranged, mut rejected, mut edge_all, mut edge_rejected) = (0usize, 0usize, 0usize, 0usize);
    for (i, r) in reports.iter().enumerate() {
        for j in 0..r.value_count {
            let d = r.decisions[j];
            if d == BeamDecision::NoEcho as u8 {
                continue;
            }
            ranged += 1;
            let e = at_edge(i, j);
            edge_all += usize::from(e);
            if d == BeamDecision::DafRejected as u8 {
                rejected += 1;
                edge_rejected += usize::from(e);
            }
        }
    }
    let reject_frac = rejected as f64 / ranged as f64;
    let edge_base = edge_all as f64 / ranged as f64;
    let edge_share = edge_rejected as f64 / rejected.max(1) as f64;
    eprintln!(
        "{name}: DAF rejected {rejected} of {ranged} ranged beams ({:.2} %); {:.1} % of them at depth edges vs {:.1} % of all beams",
        100.0 * reject_frac,
        100.0 * edge_share,
        100.0 * edge_base
    );
    assert!(reject_frac > 0.001 && reject_frac < 0.15, "{reject_frac}");
    assert!(edge_share > 2.0 * edge_base && edge_share > 0.5, "{edge_share} vs {edge_base}");

    // The room's elevation grid, exported and read back.
    let dir = tempfile::tempdir().unwrap();
    m.export_map(dir.path(), 1).unwrap();
    let e = read_map_export(dir.path()).unwrap();
    let known = e.elevation_m.iter().filter(|v| !v.is_nan()).count();
    eprintln!(
        "{name}: export {} × {} cells, {known} known, {} obstacle",
        e.rows,
        e.cols,
        e.obstacle.iter().filter(|&&o| o >= 1).count()
    );
    assert!(known > 10_000);
    assert!(e.rows * 3 <= 1700 && e.cols * 3 <= 1700, "within 8 m + a chunk of the scanner");
}

#[test]
fn scan000_floor_plane_daf_and_export() {
    check_scan("scan000_ranges_cm.txt", -40.74);
}

#[test]
fn scan001_floor_plane_daf_and_export() {
    check_scan("scan001_ranges_cm.txt", -41.29);
}

#[test]
fn loader_points_match_the_3d_file() {
    // The derived ranges reproduce the points of scan000.3d (tests/data/README.md:
    // exact to < 0.01 cm) through our frame conversion.
    let scan = tdtk::load(&data("scan000_ranges_cm.txt")).unwrap();
    let text = std::fs::read_to_string(data("scan000.3d")).unwrap();
    let pts: Vec<[f64; 3]> = text
        .lines()
        .take(720)
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|t| t.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect();
    let mut matched = 0;
    for (k, p) in pts.iter().enumerate() {
        let (i, j) = (k / 360, k % 360);
        let r = scan.slices[i].ranges_cm[j];
        if (r - tdtk::TDTK_INVALID_CM).abs() < 0.05 {
            continue;
        }
        let q = tdtk::point_3dtk(r, tdtk::beam_angle_deg(j), scan.slices[i].tilt_deg);
        if (0..3).all(|c| (q[c] - p[c]).abs() < 0.02) {
            matched += 1;
        }
    }
    assert!(matched > 600, "{matched} of 720 points reproduced");
}
