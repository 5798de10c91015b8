//! tilt3d-replay: real scanner logs through the same DAF (Eq. 9–11) and
//! mapping core (Eq. 1–8, 12–14) as the robot, via [`tilt3d_mapper::Mapper`].
//!
//! Two kinds of log:
//! - [`tdtk`]: a 3DTK nodding-LMS sweep (`scanNNN_ranges_cm.txt`, placed in
//!   the world by `scanNNN.frames` or `scanNNN.pose`); the tilt slices are
//!   the DAF's scan index i, the beams its j;
//! - [`carmen`]: a 2-D CARMEN log (FLASER lines, gzip or plain), mapped as
//!   a horizontal scan plane at the scanner's height at each logged pose;
//! - [`mcap`]: a tilt3d MCAP recording of the live group (raw scans, poses,
//!   turntable states), re-run deterministically and compared with the
//!   map tiles the live mapper published.
//!
//! Both write into one output directory (docs/interfaces.md):
//! - the map export `elevation.npy`, `obstacle.npy`, `meta.json` (world
//!   frame: x forward, y left, z up; 3DTK's left-handed frame is converted);
//! - the beam decisions `beams_seq.npy`, `beams_range_cm.npy`,
//!   `beams_decision.npy` (one row per scan, as wide as the log's scans:
//!   360 for 3DTK, 361 for the csail log);
//! - `robot_path.npy` (float32 (K, 3): x_m, y_m, heading_deg of each scan's
//!   pose, which tilt3d-render draws);
//! - `map.png` (tilt3d-render);
//! - `points.ply`: the world points of the beams the DAF accepted (green)
//!   and rejected (red), binary little-endian, see [`ply`];
//! - `replay.json`: what was replayed, the settings the replay imposed on
//!   the configuration, the mapper's counters.

use std::path::{Path, PathBuf};

use nalgebra::Matrix3;
use tilt3d_mapper::datasets::DatasetError;
use tilt3d_mapper::frames::RigidTransform;
use tilt3d_mapper::{BeamDecision, BeamLog, Mapper, MapperCounters, MapperError, ScanReport};
use tilt3d_shared_types::{PoseStamped, ScanPacket, TurntableState};

pub mod carmen;
pub mod mcap;
pub mod ply;
pub mod rosbag;
pub mod tdtk;

/// Why a replay failed. Every variant names the file (and line) at fault.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error(transparent)]
    Config(#[from] tilt3d_config::ConfigError),
    #[error(transparent)]
    Mapper(#[from] MapperError),
    #[error(transparent)]
    Render(#[from] tilt3d_render::RenderError),
    #[error(transparent)]
    Viz(#[from] tilt3d_viz::VizError),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    File(#[from] tilt3d_files::FileError),
    #[error("{origin}: {message}")]
    Input { origin: String, message: String },
}

/// How far a replay got (for progress bars).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    pub scans_done: usize,
    pub scans_total: usize,
}

/// What a replay produced.
#[derive(Debug, Clone)]
pub struct ReplaySummary {
    pub source: PathBuf,
    pub out_dir: PathBuf,
    /// Scans fed to the mapper (tilt slices for 3DTK).
    pub scans: usize,
    pub counters: MapperCounters,
    /// PLY vertices: DAF-accepted (decision 0) and DAF-rejected (decision 2).
    pub ply_accepted: usize,
    pub ply_rejected: usize,
    /// Cells of the export: obstacle memory ≥ 1, free (0), unknown (−1).
    pub obstacle_cells: usize,
    pub free_cells: usize,
    pub unknown_cells: usize,
}

/// File names inside the output directory.
pub const PLY_FILE: &str = "points.ply";
pub const PNG_FILE: &str = "map.png";
pub const PATH_FILE: &str = "robot_path.npy";
pub const SUMMARY_FILE: &str = "replay.json";

/// Eq. 6–7 inverted: the heading θ, pitch α and tilt-sensor roll φ (all in
/// degrees) whose `Trans · Rot(z, θ) · Rot(y, −α) · Rot(x, φ′)` has the
/// rotation `r`, with φ′ = arcsin(sin φ / cos α) (Eq. 7). From the product:
/// r₂₀ = sin α, r₂₁ = cos α sin φ′, r₂₂ = cos α cos φ′,
/// r₁₀ = sin θ cos α, r₀₀ = cos θ cos α; and sin φ = sin φ′ cos α.
/// `None` at |α| ≈ 90° (heading and roll are not separable there).
pub fn eq6_angles_deg(r: &Matrix3<f64>) -> Option<(f64, f64, f64)> {
    let sin_pitch = r[(2, 0)].clamp(-1.0, 1.0);
    let pitch = sin_pitch.asin();
    let cos_pitch = pitch.cos();
    if cos_pitch < 1e-6 || !r.iter().all(|v| v.is_finite()) {
        return None;
    }
    let heading = r[(1, 0)].atan2(r[(0, 0)]);
    let roll_p = r[(2, 1)].atan2(r[(2, 2)]);
    let roll = (roll_p.sin() * cos_pitch).clamp(-1.0, 1.0).asin();
    Some((heading.to_degrees(), pitch.to_degrees(), roll.to_degrees()))
}

/// One scan as the replay feeds it: the states bracketing it, the packet,
/// and the scanner → world transform those states give (Eq. 2 ∘ Eq. 6; the
/// states are constant over a replayed scan).
#[derive(Debug, Clone)]
pub(crate) struct Step {
    pub turntable: [TurntableState; 2],
    pub pose: [PoseStamped; 2],
    pub scan: ScanPacket,
    pub scanner_to_world: RigidTransform,
}

/// Runs `steps` through `mapper`; `after` sees each report (one scan late)
/// with its step before the recorder does, and may update the map.
pub(crate) fn drive(
    mapper: &mut Mapper,
    steps: &[Step],
    origin: &str,
    seq_to_index: impl Fn(u64) -> usize,
    recorder: &mut Recorder,
    mut after: impl FnMut(&mut Mapper, &ScanReport, &Step),
    progress: &mut dyn FnMut(Progress),
) -> Result<(), ReplayError> {
    let total = steps.len();
    let mut handle = |mapper: &mut Mapper, report: ScanReport| -> Result<(), ReplayError> {
        let step = steps.get(seq_to_index(report.seq)).ok_or_else(|| ReplayError::Input {
            origin: origin.to_string(),
            message: format!("the mapper reported scan seq {} that was never fed", report.seq),
        })?;
        after(mapper, &report, step);
        recorder.record(&report)
    };
    for (k, step) in steps.iter().enumerate() {
        let push_err = |what: &str, e: tilt3d_mapper::PushError| ReplayError::Input {
            origin: origin.to_string(),
            message: format!("scan {k}: {what} sample refused: {e}"),
        };
        for t in &step.turntable {
            mapper.push_turntable(t).map_err(|e| push_err("turntable", e))?;
        }
        for p in &step.pose {
            mapper.push_pose(p).map_err(|e| push_err("pose", e))?;
        }
        if let Some(r) = mapper.process_scan(&step.scan) {
            let r = r.clone();
            handle(mapper, r)?;
        }
        progress(Progress { scans_done: k + 1, scans_total: total });
    }
    if let Some(r) = mapper.flush() {
        let r = r.clone();
        handle(mapper, r)?;
    }
    Ok(())
}

/// Collects what the output files need while the scans run.
pub(crate) struct Recorder {
    beams: BeamLog,
    ply: Vec<ply::PlyPoint>,
    path: Vec<f32>,
    accepted: usize,
    rejected: usize,
}

impl Recorder {
    pub fn new() -> Self {
        Self { beams: BeamLog::new(), ply: Vec::new(), path: Vec::new(), accepted: 0, rejected: 0 }
    }

    /// The robot path drawn on the PNG (x_m, y_m, heading_deg per entry).
    pub fn push_path(&mut self, x_m: f64, y_m: f64, heading_deg: f64) {
        self.path.extend([x_m as f32, y_m as f32, heading_deg as f32]);
    }

    /// Keeps a report's beams, and for the PLY its accepted points and the
    /// DAF-rejected ones the mapper placed (within the map's range and height
    /// band, `ScanReport::points_world_m`).
    pub(crate) fn record(&mut self, r: &ScanReport) -> Result<(), ReplayError> {
        self.beams.push(r)?;
        for (j, &d) in r.decisions().iter().enumerate() {
            let xyz_m = r.points_world_m[j];
            if !xyz_m.iter().all(|c| c.is_finite()) {
                continue;
            }
            if d == BeamDecision::Used as u8 {
                self.accepted += 1;
            } else if d == BeamDecision::DafRejected as u8 {
                self.rejected += 1;
            } else {
                continue;
            }
            self.ply.push(ply::PlyPoint { xyz_m, decision: d });
        }
        Ok(())
    }

    /// Writes every output file into `out` and summarises the run.
    pub fn finish(
        self,
        mapper: &Mapper,
        source: &Path,
        out: &Path,
        title: &str,
        stamp_ns: u64,
        mut info: serde_json::Value,
    ) -> Result<ReplaySummary, ReplayError> {
        // The whole set is replaced at once: a replay that fails half-way
        // leaves the previous outputs as they were.
        let staged = tilt3d_files::StagedDir::begin(out)?;
        let final_dir = out;
        let out = staged.path();
        mapper.export_map(out, stamp_ns)?;
        self.beams.write(out)?;
        let rows = self.path.len() / 3;
        tilt3d_mapper::npy::write(&out.join(PATH_FILE), &[rows, 3], &self.path).map_err(MapperError::from)?;
        ply::write(&out.join(PLY_FILE), &self.ply)?;
        tilt3d_render::render_export_dir(out, &out.join(PNG_FILE), Some(title))?;
        let export = tilt3d_mapper::read_map_export(out)?;
        let obstacle_cells = export.obstacle.iter().filter(|&&o| o >= 1).count();
        let free_cells = export.obstacle.iter().filter(|&&o| o == 0).count();
        let unknown_cells = export.obstacle.len() - obstacle_cells - free_cells;
        let c = *mapper.counters();
        let summary = ReplaySummary {
            source: source.to_path_buf(),
            out_dir: final_dir.to_path_buf(),
            scans: self.beams.rows(),
            counters: c,
            ply_accepted: self.accepted,
            ply_rejected: self.rejected,
            obstacle_cells,
            free_cells,
            unknown_cells,
        };
        info["source"] = serde_json::json!(source.display().to_string());
        info["scans"] = serde_json::json!(summary.scans);
        info["ply"] = serde_json::json!({ "accepted": self.accepted, "rejected": self.rejected });
        info["cells"] = serde_json::json!({ "obstacle": obstacle_cells, "free": free_cells, "unknown": unknown_cells });
        info["counters"] = serde_json::json!({
            "scans_processed": c.scans_processed,
            "seq_breaks": c.seq_breaks,
            "beams_used": c.beams_used,
            "beams_no_echo": c.beams_no_echo,
            "beams_daf_rejected": c.beams_daf_rejected,
            "beams_unused": c.beams_unused,
            "beams_state_missing": c.beams_state_missing,
            "forgotten_cells": c.forgotten_cells,
        });
        let p = out.join(SUMMARY_FILE);
        let text = serde_json::to_string_pretty(&info).expect("a JSON value serialises");
        tilt3d_files::write_atomic(&p, text.as_bytes())?;
        staged.commit()?;
        tracing::info!(
            out = %final_dir.display(),
            scans = summary.scans,
            accepted = self.accepted,
            rejected = self.rejected,
            obstacle_cells,
            free_cells,
            "replay written"
        );
        Ok(summary)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tilt3d_mapper::frames::{WorldPose, robot_to_world};

    #[test]
    fn eq6_angles_rebuild_the_rotation() {
        for &(h, p, r) in &[(30.0, 5.0, -3.0), (-170.0, -12.0, 8.0), (0.4, 0.7, -0.3), (95.0, 0.0, 0.0)] {
            let pose = WorldPose {
                x_m: 0.0,
                y_m: 0.0,
                z_m: 0.0,
                heading_rad: f64::to_radians(h),
                pitch_rad: f64::to_radians(p),
                roll_rad: f64::to_radians(r),
            };
            let t = robot_to_world(&pose).unwrap();
            let (h2, p2, r2) = eq6_angles_deg(&t.rotation).unwrap();
            assert!((h2 - h).abs() < 1e-9 && (p2 - p).abs() < 1e-9 && (r2 - r).abs() < 1e-9, "{h2} {p2} {r2}");
        }
        let looking_up = Matrix3::new(0.0, 0.0, -1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0);
        assert!(eq6_angles_deg(&looking_up).is_none());
    }
}
