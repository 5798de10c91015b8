//! Scoring a run against the ground truth (`metrics.json`).
//!
//! Beam metrics pair each row of the beam decisions (the mapper's
//! `beams_*`) with the truth row of the same scan (`truth_*`):
//! - `mixed_pixel_rejection_rate`: truth label 1 beams that did not build
//!   the map (decision ≠ 0), over all label 1 beams;
//! - `pulse_noise_rejection_rate`: the same for label 2;
//! - `clean_beam_loss_rate`: label 0 beams the DAF rejected (decision 2),
//!   over the label 0 beams that carried a range (decision ≠ 1).
//!
//! Map metrics read the final map export against the world:
//! - elevation errors over every known cell, the truth being the static
//!   surface height at the cell centre; cells a pedestrian walks through
//!   are left out (they have no static truth);
//! - an object counts as marked when a cell whose centre lies within one
//!   cell of its footprint has obstacle memory ≥ 1 (the gradient of Eq. 13
//!   marks the cells on both sides of an edge); its edge cells are those
//!   whose centre lies within one cell of the footprint's outline, inside or
//!   out (where a step's gradient is), and `edge_cells_marked` over
//!   `edge_cells_observed` says how completely its outline is marked;
//! - open floor: known cells whose centre is at least
//!   [`OPEN_FLOOR_MARGIN_M`] from every object footprint and pedestrian
//!   path; a false obstacle is such a cell with obstacle memory ≥ 1.
//!
//! Rates whose denominator is empty are `null`.

use serde::Serialize;
use tilt3d_mapper::{BeamDecision, BeamLog, MapExport};

use crate::scenario::Scenario;
use crate::sensor::TruthLabel;
use crate::world::{SurfaceKind, World};

/// Objects at least this tall must be marked (docs/system.md §9, §11.4).
pub const REQUIRED_OBSTACLE_HEIGHT_M: f64 = 0.05;
/// Distance from any object or pedestrian path beyond which a cell is open
/// floor: the reach of the median (1 cell), the Gaussian (R = 2) and the
/// gradient (1 cell) from an edge is 4 cells = 12 cm.
pub const OPEN_FLOOR_MARGIN_M: f64 = 0.15;
/// Cells this close to a height change are "at an edge" for the
/// edge-free elevation error (two cells: smoothing blurs R = 2 cells).
pub const EDGE_MARGIN_M: f64 = 0.06;

/// Ground truth rows of a run, aligned with the beam log.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TruthLog {
    pub width: usize,
    pub seq: Vec<u32>,
    pub range_cm: Vec<f32>,
    pub label: Vec<u8>,
}

/// How one object fared in the map.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ObjectDetection {
    /// "box", "cylinder" or "wall".
    pub kind: &'static str,
    /// Index among the scenario's objects of that kind.
    pub index: usize,
    pub height_cm: f64,
    /// Whether the object is tall enough that it must be marked.
    pub must_be_marked: bool,
    pub marked: bool,
    /// Cells on or next to the footprint with obstacle memory ≥ 1 / known.
    pub marked_cells: usize,
    pub observed_cells: usize,
    /// Known cells within one cell of the footprint's outline / those of
    /// them with obstacle memory ≥ 1.
    pub edge_cells_observed: usize,
    pub edge_cells_marked: usize,
}

/// Event and beam counts of a run.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RunCounts {
    pub scan_requests: u64,
    pub telegrams_corrupted: u64,
    /// Requests whose telegram never became a scan (corrupted on the wire).
    pub telegrams_lost: u64,
    /// Candidate telegrams the scanner's streaming decoder rejected: a
    /// corrupted telegram's bytes can form several false candidates (every
    /// 0x02 inside it is tried as a start), so these exceed the losses.
    pub decoder_rejected_bad_crc: u64,
    pub decoder_rejected_other: u64,
    pub scans_decoded: u64,
    pub scans_mapped: u64,
    pub beams: u64,
    pub beams_used: u64,
    pub beams_no_echo: u64,
    pub beams_daf_rejected: u64,
    pub beams_unused: u64,
    /// Why beams were unused (decision 3), from the mapper's per-scan counts.
    pub beams_unused_no_state_at_beam_time: u64,
    pub beams_unused_beyond_map_range: u64,
    pub beams_unused_outside_height_band: u64,
    pub beams_unused_bad_attitude: u64,
    pub truth_clean: u64,
    pub truth_mixed: u64,
    pub truth_pulse: u64,
    pub truth_no_echo: u64,
    pub turntable_states: u64,
    pub poses: u64,
    pub poses_rejected: u64,
}

/// `metrics.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metrics {
    pub scenario: String,
    pub seed: u64,
    pub duration_s: f64,
    pub mixed_pixel_rejection_rate: Option<f64>,
    pub mixed_pixel_beams: u64,
    pub pulse_noise_rejection_rate: Option<f64>,
    pub pulse_noise_beams: u64,
    pub clean_beam_loss_rate: Option<f64>,
    pub clean_beams_with_range: u64,
    pub elevation_rmse_cm: Option<f64>,
    pub elevation_p95_cm: Option<f64>,
    /// The same over cells at least [`EDGE_MARGIN_M`] from any height change.
    pub elevation_rmse_cm_away_from_edges: Option<f64>,
    pub elevation_cells_scored: usize,
    pub objects: Vec<ObjectDetection>,
    pub all_required_objects_marked: bool,
    pub false_obstacle_rate_open_floor: Option<f64>,
    pub open_floor_cells: usize,
    /// Dead-reckoned vs true robot position at the end of the run.
    pub final_position_error_m: f64,
    pub final_heading_error_deg: f64,
    pub counts: RunCounts,
}

fn rate(num: u64, den: u64) -> Option<f64> {
    (den > 0).then(|| num as f64 / den as f64)
}

/// Beam metrics: (mixed rejection, mixed n, pulse rejection, pulse n, clean loss, clean n).
fn beam_metrics(beams: &BeamLog, truth: &TruthLog, counts: &mut RunCounts) -> [(Option<f64>, u64); 3] {
    let (mut mixed, mut mixed_rej, mut pulse, mut pulse_rej, mut clean, mut clean_lost) =
        (0u64, 0u64, 0u64, 0u64, 0u64, 0u64);
    let w = beams.width;
    for (row, seq) in beams.seq.iter().enumerate() {
        // Rows are written in the same order; a missing truth row is a defect
        // of the run, and its beams are not scored.
        let Some(trow) = truth.seq.iter().position(|s| s == seq) else { continue };
        for j in 0..w.min(truth.width) {
            let d = beams.decision[row * w + j];
            let l = truth.label[trow * truth.width + j];
            counts.beams += 1;
            match d {
                x if x == BeamDecision::Used as u8 => counts.beams_used += 1,
                x if x == BeamDecision::NoEcho as u8 => counts.beams_no_echo += 1,
                x if x == BeamDecision::DafRejected as u8 => counts.beams_daf_rejected += 1,
                _ => counts.beams_unused += 1,
            }
            let used = d == BeamDecision::Used as u8;
            match l {
                x if x == TruthLabel::Mixed as u8 => {
                    counts.truth_mixed += 1;
                    mixed += 1;
                    mixed_rej += u64::from(!used);
                }
                x if x == TruthLabel::Pulse as u8 => {
                    counts.truth_pulse += 1;
                    pulse += 1;
                    pulse_rej += u64::from(!used);
                }
                x if x == TruthLabel::Clean as u8 => {
                    counts.truth_clean += 1;
                    if d != BeamDecision::NoEcho as u8 {
                        clean += 1;
                        clean_lost += u64::from(d == BeamDecision::DafRejected as u8);
                    }
                }
                _ => counts.truth_no_echo += 1,
            }
        }
    }
    [(rate(mixed_rej, mixed), mixed), (rate(pulse_rej, pulse), pulse), (rate(clean_lost, clean), clean)]
}

/// Centre of grid cell (m, n), metres.
fn cell_centre(export: &MapExport, a: usize, b: usize) -> (f64, f64) {
    let c = export.meta.cell_m;
    ((export.meta.m0 as f64 + a as f64 + 0.5) * c, (export.meta.n0 as f64 + b as f64 + 0.5) * c)
}

fn kind_name(k: SurfaceKind) -> &'static str {
    match k {
        SurfaceKind::Box => "box",
        SurfaceKind::Cylinder => "cylinder",
        SurfaceKind::Wall => "wall",
        SurfaceKind::Pedestrian => "pedestrian",
        SurfaceKind::Ground => "ground",
    }
}

/// Everything but the pose errors and the event counts, which the run fills.
pub fn score(
    scenario: &Scenario,
    world: &World,
    beams: &BeamLog,
    truth: &TruthLog,
    export: &MapExport,
    mut counts: RunCounts,
) -> Metrics {
    let [(mixed_rate, mixed_n), (pulse_rate, pulse_n), (clean_rate, clean_n)] = beam_metrics(beams, truth, &mut counts);

    let cell = export.meta.cell_m;
    let mut errors_cm = Vec::new();
    let mut interior_sq = (0.0f64, 0usize);
    let mut open = (0usize, 0usize);
    let objects = world.static_objects();
    // (marked, observed, edge marked, edge observed) cells per object.
    let mut per_object = vec![(0usize, 0usize, 0usize, 0usize); objects.len()];
    for a in 0..export.rows {
        for b in 0..export.cols {
            let i = a * export.cols + b;
            let (x, y) = cell_centre(export, a, b);
            let z = export.elevation_m[i];
            let obstacle = export.obstacle[i];
            let by_pedestrian = world.near_pedestrian_path(x, y, cell);
            if z.is_finite() && !by_pedestrian {
                let truth_z = world.static_surface_height_m(x, y);
                let e = (f64::from(z) - truth_z) * 100.0;
                errors_cm.push(e);
                let flat_around = [
                    (-1.0, 0.0),
                    (1.0, 0.0),
                    (0.0, -1.0),
                    (0.0, 1.0),
                    (-0.7, -0.7),
                    (0.7, 0.7),
                    (-0.7, 0.7),
                    (0.7, -0.7),
                ]
                .iter()
                .all(|(dx, dy)| {
                    (world.static_surface_height_m(x + dx * EDGE_MARGIN_M, y + dy * EDGE_MARGIN_M) - truth_z).abs()
                        < 1e-9
                });
                if flat_around {
                    interior_sq.0 += e * e;
                    interior_sq.1 += 1;
                }
            }
            if obstacle >= 0 {
                for (k, o) in objects.iter().enumerate() {
                    if o.footprint.contains_xy(x, y, cell) {
                        let p = &mut per_object[k];
                        p.1 += 1;
                        p.0 += usize::from(obstacle >= 1);
                        if !o.footprint.contains_xy(x, y, -cell) {
                            p.3 += 1;
                            p.2 += usize::from(obstacle >= 1);
                        }
                    }
                }
                if !world.near_static_object(x, y, OPEN_FLOOR_MARGIN_M)
                    && !world.near_pedestrian_path(x, y, OPEN_FLOOR_MARGIN_M)
                {
                    open.1 += 1;
                    open.0 += usize::from(obstacle >= 1);
                }
            }
        }
    }
    let rmse =
        (!errors_cm.is_empty()).then(|| (errors_cm.iter().map(|e| e * e).sum::<f64>() / errors_cm.len() as f64).sqrt());
    let p95 = (!errors_cm.is_empty()).then(|| {
        let mut abs: Vec<f64> = errors_cm.iter().map(|e| e.abs()).collect();
        abs.sort_by(f64::total_cmp);
        abs[((abs.len() as f64 * 0.95).ceil() as usize).clamp(1, abs.len()) - 1]
    });
    let mut kind_index = std::collections::HashMap::new();
    let detections: Vec<ObjectDetection> = objects
        .iter()
        .zip(&per_object)
        .map(|(o, &(marked_cells, observed_cells, edge_cells_marked, edge_cells_observed))| {
            let idx = kind_index.entry(o.surface.kind).or_insert(0usize);
            let index = *idx;
            *idx += 1;
            ObjectDetection {
                kind: kind_name(o.surface.kind),
                index,
                height_cm: (o.height_m * 1e4).round() / 100.0,
                must_be_marked: o.height_m >= REQUIRED_OBSTACLE_HEIGHT_M - 1e-9,
                marked: marked_cells > 0,
                marked_cells,
                observed_cells,
                edge_cells_observed,
                edge_cells_marked,
            }
        })
        .collect();
    Metrics {
        scenario: scenario.name.clone(),
        seed: scenario.seed,
        duration_s: scenario.duration_s,
        mixed_pixel_rejection_rate: mixed_rate,
        mixed_pixel_beams: mixed_n,
        pulse_noise_rejection_rate: pulse_rate,
        pulse_noise_beams: pulse_n,
        clean_beam_loss_rate: clean_rate,
        clean_beams_with_range: clean_n,
        elevation_rmse_cm: rmse,
        elevation_p95_cm: p95,
        elevation_rmse_cm_away_from_edges: (interior_sq.1 > 0).then(|| (interior_sq.0 / interior_sq.1 as f64).sqrt()),
        elevation_cells_scored: errors_cm.len(),
        all_required_objects_marked: detections.iter().all(|d| !d.must_be_marked || d.marked),
        objects: detections,
        false_obstacle_rate_open_floor: (open.1 > 0).then(|| open.0 as f64 / open.1 as f64),
        open_floor_cells: open.1,
        final_position_error_m: 0.0,
        final_heading_error_deg: 0.0,
        counts,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tilt3d_mapper::MapMeta;

    fn scenario() -> Scenario {
        Scenario::from_toml_str(
            "name = \"m\"\nduration_s = 1.0\n[[box]]\ncenter = [1.0, 0.0]\nsize = [0.3, 0.3, 0.1]\n",
            "m",
        )
        .unwrap()
    }

    /// x ∈ [0, 2), y ∈ [−0.51, 0.51): the true heights plus `err_m`, all free
    /// except the box's rim (memory 5) and one false obstacle at (0.2, 0.4).
    fn export(world: &World, err_m: f32) -> MapExport {
        let (m0, n0, rows, cols) = (0i64, -17i64, 67usize, 34usize);
        let mut elevation_m = vec![0.0f32; rows * cols];
        let mut obstacle = vec![0i8; rows * cols];
        for a in 0..rows {
            for b in 0..cols {
                let (x, y) = ((m0 + a as i64) as f64 * 0.03 + 0.015, (n0 + b as i64) as f64 * 0.03 + 0.015);
                elevation_m[a * cols + b] = world.static_surface_height_m(x, y) as f32 + err_m;
                let on_rim = world.near_static_object(x, y, 0.03) && !world.near_static_object(x, y, -0.03);
                if on_rim {
                    obstacle[a * cols + b] = 5;
                }
                if (x - 0.2).abs() < 0.015 && (y - 0.4).abs() < 0.015 {
                    obstacle[a * cols + b] = 1;
                }
            }
        }
        let meta =
            MapMeta { m0, n0, cell_m: 0.03, height_step_m: 0.02, frame: "world".into(), stamp_ns: 0, robot: [0.0; 3] };
        MapExport { meta, rows, cols, elevation_m, obstacle }
    }

    #[test]
    fn beam_rates_follow_their_definitions() {
        let s = scenario();
        let world = World::from_scenario(&s);
        // One scan of 8 beams: labels vs decisions.
        let labels = [1u8, 1, 2, 2, 0, 0, 0, 3];
        let decisions = [2u8, 0, 3, 2, 0, 2, 1, 1];
        let beams = BeamLog { width: 8, seq: vec![7], range_cm: vec![100; 8], decision: decisions.to_vec() };
        let truth = TruthLog { width: 8, seq: vec![7], range_cm: vec![100.0; 8], label: labels.to_vec() };
        let m = score(&s, &world, &beams, &truth, &export(&world, 0.0), RunCounts::default());
        assert_eq!(m.mixed_pixel_rejection_rate, Some(0.5));
        assert_eq!(m.pulse_noise_rejection_rate, Some(1.0));
        // Clean beams with a range: decisions 0 and 2 (the no-echo one does not count).
        assert_eq!(m.clean_beam_loss_rate, Some(0.5));
        assert_eq!((m.mixed_pixel_beams, m.pulse_noise_beams, m.clean_beams_with_range), (2, 2, 2));
        assert_eq!((m.counts.truth_clean, m.counts.truth_no_echo, m.counts.beams_daf_rejected), (3, 1, 3));
        // A truth row for another scan is not paired.
        let other = TruthLog { seq: vec![8], ..truth };
        let m = score(&s, &world, &beams, &other, &export(&world, 0.0), RunCounts::default());
        assert_eq!(m.mixed_pixel_rejection_rate, None);
    }

    #[test]
    fn map_metrics_score_heights_objects_and_open_floor() {
        let s = scenario();
        let world = World::from_scenario(&s);
        let empty = BeamLog::default();
        let m = score(&s, &world, &empty, &TruthLog::default(), &export(&world, 0.01), RunCounts::default());
        assert!((m.elevation_rmse_cm.unwrap() - 1.0).abs() < 1e-4, "{:?}", m.elevation_rmse_cm);
        assert!((m.elevation_p95_cm.unwrap() - 1.0).abs() < 1e-4);
        assert_eq!(m.elevation_cells_scored, 67 * 34);
        let b = &m.objects[0];
        assert!(b.marked && b.must_be_marked && b.height_cm == 10.0, "{b:?}");
        assert!(m.all_required_objects_marked);
        // One false obstacle among the open-floor cells.
        let rate = m.false_obstacle_rate_open_floor.unwrap();
        assert!((rate - 1.0 / m.open_floor_cells as f64).abs() < 1e-12, "{rate} of {}", m.open_floor_cells);
        // Without the rim the box is missed.
        let mut e = export(&world, 0.0);
        e.obstacle.iter_mut().for_each(|o| *o = (*o).min(0));
        let m = score(&s, &world, &empty, &TruthLog::default(), &e, RunCounts::default());
        assert!(!m.objects[0].marked && !m.all_required_objects_marked);
        assert_eq!(m.false_obstacle_rate_open_floor, Some(0.0));
    }
}
