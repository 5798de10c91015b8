//! Where a bench's result goes, and how it is written.

use std::path::{Path, PathBuf};

/// Where a result goes without `--json`: `<target>/tilt3d-bench/<bench>-<unix time>.json`,
/// beside the build (the binary is `<target>/<profile>/tilt3d-bench`), never in the source tree.
pub fn default_json_path(bench: &str) -> PathBuf {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let base = std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().and_then(|d| d.parent()).map(|d| d.join("tilt3d-bench")))
        .unwrap_or_else(|| std::env::temp_dir().join("tilt3d-bench"));
    base.join(format!("{bench}-{secs}.json"))
}

/// Writes `value` as pretty JSON to `path` atomically (temp + fsync +
/// rename), creating its directory: a reader never sees half a result.
pub fn write_json(path: &Path, value: &impl serde::Serialize) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        tilt3d_files::ensure_dir(dir)?;
    }
    let text = serde_json::to_string_pretty(value)? + "\n";
    tilt3d_files::write_atomic(path, text.as_bytes())?;
    Ok(())
}
