//! `points.ply`: the beams' world points coloured by the DAF's decision,
//! for CloudCompare, Open3D, MeshLab (PLY 1.0, binary little-endian).
//!
//! One vertex per beam the DAF judged and that has a point inside the map's
//! range and height band: accepted (decision 0, used for the map) in [`ACCEPTED_RGB`],
//! rejected by the DAF (decision 2, Eq. 11) in [`REJECTED_RGB`]. Per vertex:
//! `float x, y, z` (world frame, metres), `uchar red, green, blue`, and
//! `uchar decision` (the `beams_decision.npy` code) for tools that filter.

use std::path::Path;

use crate::ReplayError;

pub const ACCEPTED_RGB: [u8; 3] = [30, 200, 60];
pub const REJECTED_RGB: [u8; 3] = [230, 30, 30];

/// Bytes per vertex: 3 × f32 + 4 × u8.
pub const VERTEX_BYTES: usize = 16;

/// One vertex.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlyPoint {
    pub xyz_m: [f32; 3],
    /// `beams_decision.npy` code: 0 accepted, 2 DAF-rejected.
    pub decision: u8,
}

impl PlyPoint {
    pub fn rgb(&self) -> [u8; 3] {
        if self.decision == 0 { ACCEPTED_RGB } else { REJECTED_RGB }
    }
}

const PROPERTIES: [(&str, &str); 7] = [
    ("float", "x"),
    ("float", "y"),
    ("float", "z"),
    ("uchar", "red"),
    ("uchar", "green"),
    ("uchar", "blue"),
    ("uchar", "decision"),
];

/// The PLY file as bytes.
pub fn to_bytes(points: &[PlyPoint]) -> Vec<u8> {
    let accepted = points.iter().filter(|p| p.decision == 0).count();
    let mut out = Vec::with_capacity(512 + points.len() * VERTEX_BYTES);
    let mut header = String::from("ply\nformat binary_little_endian 1.0\n");
    header.push_str("comment tilt3d-replay: world frame x forward, y left, z up, metres\n");
    header.push_str(&format!(
        "comment green = accepted by the DAF ({accepted}), red = rejected by the DAF ({})\n",
        points.len() - accepted
    ));
    header.push_str(&format!("element vertex {}\n", points.len()));
    for (ty, name) in PROPERTIES {
        header.push_str(&format!("property {ty} {name}\n"));
    }
    header.push_str("end_header\n");
    out.extend_from_slice(header.as_bytes());
    for p in points {
        for v in p.xyz_m {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&p.rgb());
        out.push(p.decision);
    }
    out
}

/// Writes the PLY file.
pub fn write(path: &Path, points: &[PlyPoint]) -> Result<(), ReplayError> {
    Ok(tilt3d_files::write_atomic(path, &to_bytes(points))?)
}

/// A parsed PLY header.
#[derive(Debug, Clone, PartialEq)]
pub struct PlyHeader {
    pub format: String,
    pub vertex_count: usize,
    /// (type, name) of the vertex properties, in order.
    pub properties: Vec<(String, String)>,
    /// Bytes up to and including `end_header\n`.
    pub header_bytes: usize,
}

/// Parses the header of a PLY file (any file with a vertex element; the
/// message says what is wrong).
pub fn parse_header(bytes: &[u8]) -> Result<PlyHeader, String> {
    const END: &[u8] = b"end_header\n";
    let end = bytes.windows(END.len()).position(|w| w == END).ok_or("no `end_header` line")? + END.len();
    let text = std::str::from_utf8(&bytes[..end]).map_err(|_| "header is not ASCII")?;
    let mut lines = text.lines();
    if lines.next() != Some("ply") {
        return Err("first line is not `ply`".into());
    }
    let (mut format, mut vertex_count, mut properties) = (None, None, Vec::new());
    let mut in_vertex = false;
    for line in lines {
        let t: Vec<&str> = line.split_ascii_whitespace().collect();
        match t.as_slice() {
            ["format", f, "1.0"] => format = Some(f.to_string()),
            ["comment", ..] | ["end_header"] => {}
            ["element", "vertex", n] => {
                vertex_count = Some(n.parse::<usize>().map_err(|_| format!("bad vertex count {n:?}"))?);
                in_vertex = true;
            }
            ["element", ..] => in_vertex = false,
            ["property", ty, name] if in_vertex => properties.push((ty.to_string(), name.to_string())),
            ["property", ..] => {}
            _ => return Err(format!("unexpected header line {line:?}")),
        }
    }
    Ok(PlyHeader {
        format: format.ok_or("no `format` line")?,
        vertex_count: vertex_count.ok_or("no vertex element")?,
        properties,
        header_bytes: end,
    })
}

/// Reads a PLY file written by [`write`] back (header checked against this
/// module's layout).
pub fn read(path: &Path) -> Result<(PlyHeader, Vec<PlyPoint>), ReplayError> {
    let bytes = std::fs::read(path).map_err(|e| ReplayError::Io { path: path.to_path_buf(), source: e })?;
    let bad = |message: String| ReplayError::Input { origin: path.display().to_string(), message };
    let h = parse_header(&bytes).map_err(bad)?;
    let expected: Vec<(String, String)> = PROPERTIES.iter().map(|(t, n)| (t.to_string(), n.to_string())).collect();
    if h.format != "binary_little_endian" || h.properties != expected {
        return Err(bad(format!("not this tool's layout: {} {:?}", h.format, h.properties)));
    }
    let body = &bytes[h.header_bytes..];
    if body.len() != h.vertex_count * VERTEX_BYTES {
        return Err(bad(format!(
            "{} vertices need {} bytes after the header, found {}",
            h.vertex_count,
            h.vertex_count * VERTEX_BYTES,
            body.len()
        )));
    }
    let f = |b: &[u8]| f32::from_le_bytes(b.try_into().expect("4 bytes"));
    let points = body
        .chunks_exact(VERTEX_BYTES)
        .map(|v| PlyPoint { xyz_m: [f(&v[0..4]), f(&v[4..8]), f(&v[8..12])], decision: v[15] })
        .collect();
    Ok((h, points))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_layout() {
        let pts =
            [PlyPoint { xyz_m: [1.0, -2.5, 0.25], decision: 0 }, PlyPoint { xyz_m: [3.0, 0.0, -0.5], decision: 2 }];
        let bytes = to_bytes(&pts);
        let h = parse_header(&bytes).unwrap();
        assert_eq!(h.vertex_count, 2);
        assert_eq!(h.format, "binary_little_endian");
        assert_eq!(bytes.len(), h.header_bytes + 2 * VERTEX_BYTES);
        // Vertex 1: x = 3.0 little-endian, then red.
        let v1 = &bytes[h.header_bytes + VERTEX_BYTES..];
        assert_eq!(&v1[0..4], &3.0f32.to_le_bytes());
        assert_eq!(&v1[12..16], &[230, 30, 30, 2]);
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.ply");
        write(&p, &pts).unwrap();
        let (_, back) = read(&p).unwrap();
        assert_eq!(back, pts);
        // A truncated body is an error naming the file.
        std::fs::write(&p, &bytes[..bytes.len() - 3]).unwrap();
        let e = read(&p).unwrap_err().to_string();
        assert!(e.contains("x.ply") && e.contains("bytes after the header"), "{e}");
        assert!(parse_header(b"ply\nformat ascii 1.0\n").is_err());
    }
}
