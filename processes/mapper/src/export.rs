//! The map export directory of docs/interfaces.md (`elevation.npy`,
//! `obstacle.npy`, `meta.json`), with its reader for tests and tools; the
//! per-beam decision files are [`crate::beam_log`]'s.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::MapperError;
use crate::flatness::PlanarPose;
use crate::grid::ElevationGrid;
use crate::npy;

/// `meta.json` of a map export, keys exactly as docs/interfaces.md lists them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapMeta {
    pub m0: i64,
    pub n0: i64,
    pub cell_m: f64,
    pub height_step_m: f64,
    pub frame: String,
    pub stamp_ns: u64,
    /// [x_m, y_m, heading_deg]
    pub robot: [f64; 3],
}

/// A map export read back.
#[derive(Debug, Clone, PartialEq)]
pub struct MapExport {
    pub meta: MapMeta,
    pub rows: usize,
    pub cols: usize,
    /// Row-major (M, N), metres, NaN unknown.
    pub elevation_m: Vec<f32>,
    /// Row-major (M, N), −1 unknown, 0 free, 1..9 obstacle.
    pub obstacle: Vec<i8>,
}

impl MapExport {
    /// Elevation of grid cell (m, n), if inside the export and known.
    pub fn elevation_at(&self, m: i64, n: i64) -> Option<f32> {
        let (a, b) = (m - self.meta.m0, n - self.meta.n0);
        if a < 0 || b < 0 || a as usize >= self.rows || b as usize >= self.cols {
            return None;
        }
        let v = self.elevation_m[a as usize * self.cols + b as usize];
        (!v.is_nan()).then_some(v)
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> MapperError + '_ {
    move |e| MapperError::Io { path: path.to_path_buf(), source: e }
}

/// Writes the map export of `grid` into `dir` (created if missing): the
/// bounding box of every cell with a known height or obstacle memory. Each
/// file is written atomically; a caller that replaces a whole export at once
/// writes into a `tilt3d_files::StagedDir`.
pub fn write_map_export(
    grid: &ElevationGrid,
    dir: &Path,
    stamp_ns: u64,
    robot: &PlanarPose,
) -> Result<(), MapperError> {
    tilt3d_files::ensure_dir(dir)?;
    let (m0, n0, rows, cols) = grid.known_extent_cells().unwrap_or((0, 0, 0, 0));
    let mut elevation = vec![f32::NAN; rows * cols];
    let mut obstacle = vec![tilt3d_shared_types::OBSTACLE_UNKNOWN; rows * cols];
    let zero_blind = grid.smoothing.blind_area == tilt3d_config::BlindAreaPolicy::Zero;
    grid.for_rect(m0, n0, rows, cols, |a, b0, c, l0, len| {
        let i0 = a * cols + b0;
        for (e, &z) in elevation[i0..i0 + len].iter_mut().zip(&c.smooth[l0..l0 + len]) {
            *e = if z.is_nan() && zero_blind { 0.0 } else { z };
        }
        obstacle[i0..i0 + len].copy_from_slice(&c.obstacle[l0..l0 + len]);
    });
    npy::write(&dir.join("elevation.npy"), &[rows, cols], &elevation)?;
    npy::write(&dir.join("obstacle.npy"), &[rows, cols], &obstacle)?;
    let meta = MapMeta {
        m0: i64::from(m0),
        n0: i64::from(n0),
        cell_m: grid.cell_m(),
        height_step_m: grid.config().height_step_m,
        frame: "world".to_string(),
        stamp_ns,
        robot: [robot.x_m, robot.y_m, robot.heading_deg],
    };
    let text = serde_json::to_string_pretty(&meta)
        .map_err(|e| MapperError::Json { path: dir.join("meta.json"), message: e.to_string() })?;
    tilt3d_files::write_atomic(&dir.join("meta.json"), text.as_bytes())?;
    tracing::info!(dir = %dir.display(), rows, cols, m0, n0, "map export written");
    Ok(())
}

/// The most cells an export read back may have (a 16 384² grid): a larger
/// shape is a damaged or forged file, refused before anything is drawn.
pub const MAX_EXPORT_CELLS: usize = 1 << 28;

/// Reads a map export directory back, checking the arrays agree and the
/// metadata is physical (cell size and height step as the mapper accepts
/// them, the robot within the world).
pub fn read_map_export(dir: &Path) -> Result<MapExport, MapperError> {
    let p = dir.join("meta.json");
    let text = std::fs::read_to_string(&p).map_err(io(&p))?;
    let meta: MapMeta =
        serde_json::from_str(&text).map_err(|e| MapperError::Json { path: p.clone(), message: e.to_string() })?;
    let bad = |e: tilt3d_config::limits::OutOfRange| MapperError::Export { path: p.clone(), message: e.to_string() };
    use tilt3d_config::limits::{CELL_M, HEIGHT_STEP_M, WORLD_LIMIT_M, check_in, check_world_xy};
    check_in("cell_m", meta.cell_m, CELL_M.0, CELL_M.1).map_err(bad)?;
    check_in("height_step_m", meta.height_step_m, HEIGHT_STEP_M.0, HEIGHT_STEP_M.1).map_err(bad)?;
    check_world_xy("robot", meta.robot[0], meta.robot[1]).map_err(bad)?;
    check_in("robot heading_deg", meta.robot[2], -1e6, 1e6).map_err(bad)?;
    let origin_limit = WORLD_LIMIT_M / CELL_M.0;
    check_in("m0", meta.m0 as f64, -origin_limit, origin_limit).map_err(bad)?;
    check_in("n0", meta.n0 as f64, -origin_limit, origin_limit).map_err(bad)?;
    let e = npy::read::<f32>(&dir.join("elevation.npy"))?;
    let o = npy::read::<i8>(&dir.join("obstacle.npy"))?;
    if e.shape.len() != 2 || e.shape != o.shape {
        return Err(MapperError::Export {
            path: dir.to_path_buf(),
            message: format!("elevation shape {:?} vs obstacle shape {:?}", e.shape, o.shape),
        });
    }
    if e.data.len() > MAX_EXPORT_CELLS {
        return Err(MapperError::Export {
            path: dir.to_path_buf(),
            message: format!("shape {:?} has more than {MAX_EXPORT_CELLS} cells", e.shape),
        });
    }
    Ok(MapExport { meta, rows: e.shape[0], cols: e.shape[1], elevation_m: e.data, obstacle: o.data })
}

/// The export paths of a run directory (for tools).
pub fn export_files(dir: &Path) -> [PathBuf; 3] {
    [dir.join("elevation.npy"), dir.join("obstacle.npy"), dir.join("meta.json")]
}
