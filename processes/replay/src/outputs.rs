//! What a replay writes (the output directory of the crate docs) and the
//! summary it returns.

use std::path::{Path, PathBuf};

use tilt3d_mapper::{BeamDecision, BeamLog, Mapper, MapperCounters, MapperError, ScanReport};

use crate::error::ReplayError;
use crate::ply;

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
