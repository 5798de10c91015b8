//! Versioned checkpoint of the sparse grid: the stored layers (cell height,
//! observation count, obstacle memory, pending lower height) of every chunk
//! that holds any; the derived layers (median, Eq. 12 sums, smoothed
//! heights, the masks of where rays are walked) are rebuilt on load, so a
//! checkpoint cannot carry inconsistent sums.
//!
//! Layout (little-endian):
//! `b"T3DMAPCK"`, version u32 (= 2), cell_m f64, height_step_m f64,
//! chunk_side u32, chunk_count u32, then per chunk cm i32, cn i32,
//! side² × f32 heights (NaN unknown), side² × u8 counts, side² × i8 memory,
//! then the pending heights, sparse (few cells have one): count u32 and
//! count × (cell index u32, height f32); finally an FNV-1a 64 checksum of
//! everything before it.
//!
//! Why the pending heights: a cell keeps the top of what stood there until a
//! ray proves free space below it, and then drops to the lower height seen
//! meanwhile (grid.rs module doc). Without them a restarted mapper would
//! keep an obstacle that left before the restart until its cell is observed
//! again. Version 1 files (no pending layer) still load, with none pending.

use std::path::Path;

use crate::grid::ElevationGrid;

const MAGIC: &[u8; 8] = b"T3DMAPCK";
pub const CHECKPOINT_VERSION: u32 = 2;
/// The oldest version this build reads (1: no pending layer).
const OLDEST_VERSION: u32 = 1;
const HEADER_BYTES: usize = 8 + 4 + 8 + 8 + 4 + 4;

/// Why a checkpoint could not be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CheckpointError {
    #[error("not a tilt3d map checkpoint (bad magic)")]
    BadMagic,
    #[error("checkpoint version {found} is not supported (this build reads {CHECKPOINT_VERSION})")]
    Version { found: u32 },
    #[error("checkpoint truncated: {got} bytes, at least {expected} needed")]
    Truncated { expected: usize, got: usize },
    #[error("checkpoint corrupt: checksum {found:#018x}, computed {computed:#018x}")]
    Checksum { found: u64, computed: u64 },
    #[error("checkpoint made with {what} = {found}, this mapper uses {expected}")]
    Mismatch { what: &'static str, found: String, expected: String },
    #[error("checkpoint has {extra} bytes after its last chunk")]
    TrailingBytes { extra: usize },
    #[error("checkpoint chunk {chunk:?}: bad pending entry (cell {cell}, height {height})")]
    BadPending { chunk: (i32, i32), cell: usize, height: f32 },
}

fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x100_0000_01b3);
    }
    h
}

/// The checkpoint image of `grid`.
pub fn encode(grid: &ElevationGrid) -> Vec<u8> {
    let mut out = Vec::new();
    encode_into(grid, &mut out);
    out
}

/// Appends the checkpoint image of `grid` to `out` (a buffer kept between
/// checkpoints grows with the map instead of being allocated each time).
pub fn encode_into(grid: &ElevationGrid, out: &mut Vec<u8>) {
    let side = grid.chunk_side() as usize;
    let cells = side * side;
    let chunks: Vec<_> = grid
        .stored_chunks()
        .iter()
        .filter(|c| c.est.iter().any(|v| !v.is_nan()) || c.obstacle.iter().any(|&o| o >= 0))
        .collect();
    let start = out.len();
    out.reserve(HEADER_BYTES + chunks.len() * (12 + cells * 6) + 8);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&CHECKPOINT_VERSION.to_le_bytes());
    out.extend_from_slice(&grid.cell_m().to_le_bytes());
    out.extend_from_slice(&grid.config().height_step_m.to_le_bytes());
    out.extend_from_slice(&(side as u32).to_le_bytes());
    out.extend_from_slice(&(chunks.len() as u32).to_le_bytes());
    for c in chunks {
        out.extend_from_slice(&c.cm.to_le_bytes());
        out.extend_from_slice(&c.cn.to_le_bytes());
        for v in c.est.iter() {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&c.n_obs);
        out.extend_from_slice(bytemuck::cast_slice(&c.obstacle));
        let pending = || c.pending.iter().enumerate().filter(|(_, p)| !p.is_nan());
        out.extend_from_slice(&(pending().count() as u32).to_le_bytes());
        for (l, p) in pending() {
            out.extend_from_slice(&(l as u32).to_le_bytes());
            out.extend_from_slice(&p.to_le_bytes());
        }
    }
    let sum = fnv1a(&out[start..]);
    out.extend_from_slice(&sum.to_le_bytes());
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}

fn f64_at(b: &[u8], at: usize) -> f64 {
    f64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

/// Restores a checkpoint into an empty `grid` built with the same cell size,
/// height step and chunk side.
pub fn decode_into(bytes: &[u8], grid: &mut ElevationGrid) -> Result<(), CheckpointError> {
    if bytes.len() < 8 || &bytes[..8] != MAGIC {
        return Err(if bytes.len() < 8 && MAGIC.starts_with(bytes) {
            CheckpointError::Truncated { expected: HEADER_BYTES + 8, got: bytes.len() }
        } else {
            CheckpointError::BadMagic
        });
    }
    if bytes.len() < 12 {
        return Err(CheckpointError::Truncated { expected: HEADER_BYTES + 8, got: bytes.len() });
    }
    let version = u32_at(bytes, 8);
    if !(OLDEST_VERSION..=CHECKPOINT_VERSION).contains(&version) {
        return Err(CheckpointError::Version { found: version });
    }
    let has_pending = version >= 2;
    if bytes.len() < HEADER_BYTES + 8 {
        return Err(CheckpointError::Truncated { expected: HEADER_BYTES + 8, got: bytes.len() });
    }
    let side = u32_at(bytes, 28) as usize;
    let count = u32_at(bytes, 32) as usize;
    let cells = side.saturating_mul(side);
    let dense = 8usize.saturating_add(cells.saturating_mul(6));
    // Walk the chunks to where the checksum must be (the pending lists make
    // them of different lengths), bounds-checked before the checksum is.
    let mut end = HEADER_BYTES;
    for _ in 0..count {
        end = end.saturating_add(dense);
        if has_pending {
            let Some(n) = bytes.get(end..end + 4) else {
                return Err(CheckpointError::Truncated { expected: end + 4 + 8, got: bytes.len() });
            };
            let n = u32::from_le_bytes(n.try_into().expect("4 bytes")) as usize;
            end = end.saturating_add(4).saturating_add(n.saturating_mul(8));
        }
        if end.saturating_add(8) > bytes.len() {
            return Err(CheckpointError::Truncated { expected: end.saturating_add(8), got: bytes.len() });
        }
    }
    let expected = end + 8;
    if bytes.len() > expected {
        return Err(CheckpointError::TrailingBytes { extra: bytes.len() - expected });
    }
    let body = &bytes[..end];
    let found = u64::from_le_bytes(bytes[end..expected].try_into().expect("8 bytes"));
    let computed = fnv1a(body);
    if found != computed {
        return Err(CheckpointError::Checksum { found, computed });
    }
    let cell_m = f64_at(bytes, 12);
    let step_m = f64_at(bytes, 20);
    if cell_m != grid.cell_m() {
        return Err(CheckpointError::Mismatch {
            what: "grid.cell_m",
            found: cell_m.to_string(),
            expected: grid.cell_m().to_string(),
        });
    }
    if step_m != grid.config().height_step_m {
        return Err(CheckpointError::Mismatch {
            what: "grid.height_step_m",
            found: step_m.to_string(),
            expected: grid.config().height_step_m.to_string(),
        });
    }
    if side != grid.chunk_side() as usize {
        return Err(CheckpointError::Mismatch {
            what: "grid.chunk_cells",
            found: side.to_string(),
            expected: grid.chunk_side().to_string(),
        });
    }
    let mut at = HEADER_BYTES;
    let mut est = vec![0f32; cells];
    let mut pending = vec![f32::NAN; cells];
    let read_f32s = |at: usize, out: &mut [f32]| {
        for (k, v) in out.iter_mut().enumerate() {
            *v = f32::from_le_bytes(bytes[at + 4 * k..at + 4 * k + 4].try_into().expect("4 bytes"));
        }
    };
    for _ in 0..count {
        let cm = u32_at(bytes, at) as i32;
        let cn = u32_at(bytes, at + 4) as i32;
        at += 8;
        read_f32s(at, &mut est);
        at += 4 * cells;
        let n_obs = &bytes[at..at + cells];
        at += cells;
        let obstacle: &[i8] = bytemuck::cast_slice(&bytes[at..at + cells]);
        at += cells;
        pending.fill(f32::NAN);
        if has_pending {
            let n = u32_at(bytes, at) as usize;
            at += 4;
            for _ in 0..n {
                let l = u32_at(bytes, at) as usize;
                let h = f32::from_le_bytes(bytes[at + 4..at + 8].try_into().expect("4 bytes"));
                at += 8;
                match pending.get_mut(l) {
                    Some(p) if h.is_finite() => *p = h,
                    _ => return Err(CheckpointError::BadPending { chunk: (cm, cn), cell: l, height: h }),
                }
            }
        }
        grid.restore_chunk(cm, cn, &est, n_obs, obstacle, &pending);
    }
    grid.rebuild_derived();
    Ok(())
}

/// Writes `grid`'s checkpoint to `path` atomically (tilt3d-files).
pub fn save(grid: &ElevationGrid, path: &Path) -> Result<(), tilt3d_files::FileError> {
    let bytes = encode(grid);
    tilt3d_files::write_atomic(path, &bytes)?;
    tracing::info!(path = %path.display(), bytes = bytes.len(), chunks = grid.chunk_count(), "map checkpoint written");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use tilt3d_config::{FlatnessConfig, GridConfig, SmoothingConfig};

    fn grid() -> ElevationGrid {
        ElevationGrid::new(&GridConfig::default(), &SmoothingConfig::default(), &FlatnessConfig::default(), 401)
    }

    #[test]
    fn a_version_1_file_loads_with_nothing_pending() {
        let mut g = grid();
        let mut st = crate::grid::GridScanStats::default();
        g.begin_scan();
        for k in 0..50 {
            g.add_point(f64::from(k) * 0.03, 0.0, 0.01 * f64::from(k % 7), &mut st);
        }
        g.end_scan(None, &mut st);
        let v2 = encode(&g);
        // The same map written by version 1: no pending layer per chunk.
        let cells = (g.chunk_side() * g.chunk_side()) as usize;
        let count = u32_at(&v2, 32) as usize;
        let mut v1 = v2[..HEADER_BYTES].to_vec();
        v1[8..12].copy_from_slice(&1u32.to_le_bytes());
        let mut at = HEADER_BYTES;
        for _ in 0..count {
            v1.extend_from_slice(&v2[at..at + 8 + 6 * cells]);
            at += 8 + 6 * cells;
            at += 4 + 8 * u32_at(&v2, at) as usize;
        }
        let sum = fnv1a(&v1);
        v1.extend_from_slice(&sum.to_le_bytes());
        let mut back = grid();
        decode_into(&v1, &mut back).unwrap();
        for k in 0..50 {
            assert_eq!(back.raw_m(k, 0), g.raw_m(k, 0), "cell {k}");
        }
        // And it is what this build writes back, now as version 2.
        assert_eq!(encode(&back), v2);
    }

    /// A grid with one pending height, and its checkpoint.
    fn with_pending() -> (ElevationGrid, Vec<u8>) {
        let mut g = grid();
        let mut st = crate::grid::GridScanStats::default();
        for z in [0.3, 0.0] {
            g.begin_scan();
            g.add_point(0.015, 0.015, z, &mut st);
            g.end_scan(None, &mut st);
        }
        assert_eq!(st.lowering_deferred, 1);
        let bytes = encode(&g);
        (g, bytes)
    }

    /// `bytes` with its checksum recomputed.
    fn resealed(mut bytes: Vec<u8>) -> Vec<u8> {
        let end = bytes.len() - 8;
        let sum = fnv1a(&bytes[..end]);
        bytes[end..].copy_from_slice(&sum.to_le_bytes());
        bytes
    }

    #[test]
    fn pending_heights_are_stored_sparse_and_bad_entries_are_refused() {
        let (g, bytes) = with_pending();
        let cells = (g.chunk_side() * g.chunk_side()) as usize;
        // One chunk: dense layers, then 1 pending entry of 8 bytes.
        assert_eq!(u32_at(&bytes, 32), 1);
        let list = HEADER_BYTES + 8 + 6 * cells;
        assert_eq!(bytes.len(), list + 4 + 8 + 8);
        assert_eq!(u32_at(&bytes, list), 1);
        let mut back = grid();
        decode_into(&bytes, &mut back).unwrap();
        assert_eq!(encode(&back), bytes, "the pending height came back");
        // A cell index past the chunk, and a NaN height: named errors.
        let mut bad = bytes.clone();
        bad[list + 4..list + 8].copy_from_slice(&(cells as u32).to_le_bytes());
        let e = decode_into(&resealed(bad), &mut grid()).unwrap_err();
        assert!(matches!(e, CheckpointError::BadPending { cell, .. } if cell == cells), "{e}");
        let mut bad = bytes.clone();
        bad[list + 8..list + 12].copy_from_slice(&f32::NAN.to_le_bytes());
        assert!(matches!(decode_into(&resealed(bad), &mut grid()), Err(CheckpointError::BadPending { .. })));
        // A pending count that runs past the file: truncated, not a panic.
        let mut bad = bytes.clone();
        bad[list..list + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(decode_into(&bad, &mut grid()), Err(CheckpointError::Truncated { .. })));
        for cut in [list + 2, list + 6, bytes.len() - 1] {
            let e = decode_into(&bytes[..cut], &mut grid()).unwrap_err();
            assert!(matches!(e, CheckpointError::Truncated { .. }), "cut at {cut}: {e}");
        }
    }
}
