//! The dead-reckoning state file: a [`ReckonerSnapshot`] that a restarted
//! process resumes from (`pose.state_path`, rewritten every
//! `pose.state_period_ms`; see [`crate::dead_reckoning`], "Across a restart").
//!
//! Text, one `key = value` per line, so that an operator can read where the
//! robot thinks it is:
//!
//! ```text
//! # tilt3d-pose dead-reckoning state … (comment lines start with '#')
//! format = tilt3d-pose-state/1
//! stamp_ns = 5000000000
//! …
//! crc16 = 1A2B
//! ```
//!
//! Every key of [`KEYS`] appears exactly once; numbers are written in Rust's
//! shortest round-trip form, so a resumed pose is bit-identical to the saved
//! one. The last line is the CRC-16/CCITT (the base link's,
//! [`crc16_ccitt`]) of every byte before it: a torn or edited file is
//! refused as a whole rather than resumed from half-right numbers.
//!
//! Writes go to `<path>.tmp` and are renamed over `path`, so a process
//! killed mid-write leaves the previous state. The data is not fsync'd: the
//! file must survive a killed *process* (the page cache outlives it); after
//! a power loss the base has restarted too, and a torn file is refused and
//! logged like any corrupt one.

use std::fmt::Write as _;
use std::io::{self, Read};
use std::path::{Path, PathBuf};

use tilt3d_turntable::serial_line::crc16_ccitt;

use crate::dead_reckoning::{Anchor, ReckonerSnapshot};

/// The `format` line's value this build writes and reads.
pub const STATE_FORMAT: &str = "tilt3d-pose-state/1";

/// A state file is a few hundred bytes; anything far larger is not one.
const MAX_STATE_BYTES: u64 = 16 * 1024;

/// The data keys, in the order they are written.
pub const KEYS: [&str; 18] = [
    "format",
    "stamp_ns",
    "pose_seq",
    "x_m",
    "y_m",
    "z_m",
    "heading_deg",
    "roll_deg",
    "speed_mps",
    "yaw_rate_dps",
    "path_m",
    "elapsed_s",
    "sigma_cross_m",
    "device_seq",
    "device_time_us",
    "device_distance_m",
    "device_gyro_deg",
    "device_pitch_deg",
];

/// What is wrong with a state file's content.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StateProblem {
    #[error("empty")]
    Empty,
    #[error("not a tilt3d pose state file ({0})")]
    NotAStateFile(String),
    #[error("format {found:?} is not supported (this build reads {STATE_FORMAT})")]
    UnsupportedFormat { found: String },
    #[error("truncated: no crc16 line at the end")]
    Truncated,
    #[error("corrupt: crc16 {found:04X} does not match the content's {computed:04X}")]
    Checksum { found: u16, computed: u16 },
    #[error("line {line}: {reason}")]
    Line { line: usize, reason: String },
    #[error("key {0} is missing")]
    Missing(&'static str),
}

/// Why the state file cannot be read or written.
#[derive(Debug, thiserror::Error)]
pub enum StateFileError {
    #[error("cannot read pose state {path}: {source}")]
    Read { path: PathBuf, source: io::Error },
    #[error("pose state: {0}")]
    Write(#[from] tilt3d_files::FileError),
    #[error("pose state {path} is unusable: {problem}")]
    Invalid { path: PathBuf, problem: StateProblem },
}

/// Writes `snap` as state-file text into `out` (cleared first).
pub fn encode_into(snap: &ReckonerSnapshot, out: &mut String) {
    out.clear();
    let a = &snap.anchor;
    // fmt::Write into a String cannot fail.
    let _ = write!(
        out,
        "# tilt3d-pose dead-reckoning state: the last pose and the base readings it came from.\n\
         # Rewritten while tilt3d-pose runs; a restarted tilt3d-pose continues from it.\n\
         # Start over from --start with `tilt3d-pose --fresh` (or delete this file).\n\
         format = {STATE_FORMAT}\n\
         stamp_ns = {}\npose_seq = {}\n\
         x_m = {}\ny_m = {}\nz_m = {}\nheading_deg = {}\nroll_deg = {}\n\
         speed_mps = {}\nyaw_rate_dps = {}\npath_m = {}\nelapsed_s = {}\nsigma_cross_m = {}\n\
         device_seq = {}\ndevice_time_us = {}\ndevice_distance_m = {}\ndevice_gyro_deg = {}\ndevice_pitch_deg = {}\n",
        snap.stamp_ns,
        snap.pose_seq,
        snap.x_m,
        snap.y_m,
        snap.z_m,
        snap.heading_deg,
        snap.roll_deg,
        snap.speed_mps,
        snap.yaw_rate_dps,
        snap.path_m,
        snap.elapsed_s,
        snap.sigma_cross_m,
        a.seq,
        a.device_time_us,
        a.distance_m,
        a.gyro_deg,
        a.pitch_deg,
    );
    let crc = crc16_ccitt(out.as_bytes());
    let _ = writeln!(out, "crc16 = {crc:04X}");
}

/// The state-file text of `snap`.
pub fn encode(snap: &ReckonerSnapshot) -> String {
    let mut s = String::with_capacity(1024);
    encode_into(snap, &mut s);
    s
}

/// The parsed values, by position in [`KEYS`].
struct Values<'a> {
    text: [Option<(usize, &'a str)>; KEYS.len()],
}

impl<'a> Values<'a> {
    fn get(&self, key: &'static str) -> Result<(usize, &'a str), StateProblem> {
        let i = KEYS.iter().position(|k| *k == key).expect("a key of KEYS");
        self.text[i].ok_or(StateProblem::Missing(key))
    }

    fn num<T: std::str::FromStr>(&self, key: &'static str) -> Result<T, StateProblem> {
        let (line, v) = self.get(key)?;
        v.parse().map_err(|_| StateProblem::Line { line, reason: format!("{key} = {v:?} is not a number of its type") })
    }

    fn finite(&self, key: &'static str) -> Result<f64, StateProblem> {
        let x: f64 = self.num(key)?;
        if x.is_finite() {
            Ok(x)
        } else {
            let (line, v) = self.get(key)?;
            Err(StateProblem::Line { line, reason: format!("{key} = {v} is not finite") })
        }
    }
}

/// Parses state-file text.
pub fn decode(text: &[u8]) -> Result<ReckonerSnapshot, StateProblem> {
    if text.is_empty() {
        return Err(StateProblem::Empty);
    }
    let Ok(text) = std::str::from_utf8(text) else {
        return Err(StateProblem::NotAStateFile("not UTF-8 text".into()));
    };
    // The format line first: another file's content should be named as
    // such, not as a checksum failure.
    let first = text.split_inclusive('\n').find(|l| !l.trim().is_empty() && !l.trim_start().starts_with('#'));
    // Cut inside the format line, or inside this writer's header comment.
    if first.is_some_and(|l| !l.ends_with('\n')) || (first.is_none() && text.starts_with("# tilt3d-pose")) {
        return Err(StateProblem::Truncated);
    }
    let format = first.map(str::trim);
    match format.and_then(|l| l.strip_prefix("format")).map(|r| r.trim_start().strip_prefix('=')) {
        Some(Some(v)) if v.trim() == STATE_FORMAT => {}
        Some(Some(v)) if v.trim().starts_with("tilt3d-pose-state/") => {
            return Err(StateProblem::UnsupportedFormat { found: v.trim().to_string() });
        }
        _ => return Err(StateProblem::NotAStateFile("no `format = tilt3d-pose-state/…` line first".into())),
    }
    // The checksum line is the last one and ends in a newline.
    let body_end = text.trim_end_matches('\n').rfind('\n').map_or(0, |i| i + 1);
    let last = &text[body_end..];
    let Some(crc_text) = last.strip_prefix("crc16 = ").filter(|_| last.ends_with('\n')) else {
        return Err(StateProblem::Truncated);
    };
    let found = u16::from_str_radix(crc_text.trim_end(), 16).map_err(|_| StateProblem::Truncated)?;
    let computed = crc16_ccitt(&text.as_bytes()[..body_end]);
    if found != computed {
        return Err(StateProblem::Checksum { found, computed });
    }

    let mut values = Values { text: [None; KEYS.len()] };
    for (i, raw) in text[..body_end].lines().enumerate() {
        let line = i + 1;
        let l = raw.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let Some((k, v)) = l.split_once('=') else {
            return Err(StateProblem::Line { line, reason: format!("{l:?} is not `key = value`") });
        };
        let (k, v) = (k.trim(), v.trim());
        let Some(slot) = KEYS.iter().position(|key| *key == k) else {
            return Err(StateProblem::Line { line, reason: format!("unknown key {k:?}") });
        };
        if values.text[slot].is_some() {
            return Err(StateProblem::Line { line, reason: format!("key {k} appears twice") });
        }
        values.text[slot] = Some((line, v));
    }
    Ok(ReckonerSnapshot {
        stamp_ns: values.num("stamp_ns")?,
        pose_seq: values.num("pose_seq")?,
        x_m: values.finite("x_m")?,
        y_m: values.finite("y_m")?,
        z_m: values.finite("z_m")?,
        heading_deg: values.finite("heading_deg")?,
        roll_deg: values.finite("roll_deg")?,
        speed_mps: values.finite("speed_mps")?,
        yaw_rate_dps: values.finite("yaw_rate_dps")?,
        path_m: values.finite("path_m")?,
        elapsed_s: values.finite("elapsed_s")?,
        sigma_cross_m: values.finite("sigma_cross_m")?,
        anchor: Anchor {
            seq: values.num("device_seq")?,
            device_time_us: values.num("device_time_us")?,
            distance_m: values.finite("device_distance_m")?,
            gyro_deg: values.finite("device_gyro_deg")?,
            pitch_deg: values.finite("device_pitch_deg")?,
        },
    })
}

/// Reads the state file; `Ok(None)` when there is none.
pub fn load(path: &Path) -> Result<Option<ReckonerSnapshot>, StateFileError> {
    let read_err = |source| StateFileError::Read { path: path.to_path_buf(), source };
    let file = match std::fs::File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(read_err(e)),
    };
    let mut bytes = Vec::new();
    file.take(MAX_STATE_BYTES + 1).read_to_end(&mut bytes).map_err(read_err)?;
    if bytes.len() as u64 > MAX_STATE_BYTES {
        let problem = StateProblem::NotAStateFile(format!("larger than {MAX_STATE_BYTES} bytes"));
        return Err(StateFileError::Invalid { path: path.to_path_buf(), problem });
    }
    decode(&bytes).map(Some).map_err(|problem| StateFileError::Invalid { path: path.to_path_buf(), problem })
}

/// Rewrites the state file atomically (tilt3d-files: temp, fsync, rename,
/// directory fsync, so a power cut leaves the previous state); keeps its
/// buffers between writes.
#[derive(Debug)]
pub struct StateWriter {
    file: tilt3d_files::AtomicFile,
    text: String,
}

impl StateWriter {
    pub fn new(path: &Path) -> Self {
        Self { file: tilt3d_files::AtomicFile::new(path), text: String::with_capacity(1024) }
    }

    pub fn path(&self) -> &Path {
        self.file.path()
    }

    /// Writes `snap` to `<path>.tmp` and renames it over `path`.
    pub fn save(&mut self, snap: &ReckonerSnapshot) -> Result<(), StateFileError> {
        encode_into(snap, &mut self.text);
        Ok(self.file.write(self.text.as_bytes())?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn snap() -> ReckonerSnapshot {
        ReckonerSnapshot {
            pose_seq: 4321,
            stamp_ns: 12_345_678_901,
            x_m: 1.0 / 3.0,
            y_m: -2.5e-7,
            z_m: 0.125,
            heading_deg: -367.25,
            roll_deg: 0.5,
            speed_mps: 0.3,
            yaw_rate_dps: -1.5,
            path_m: 12.75,
            elapsed_s: 42.01,
            sigma_cross_m: 1e-3,
            anchor: Anchor {
                seq: u32::MAX,
                device_time_us: 987_654_321,
                distance_m: 12.7501,
                gyro_deg: -727.125,
                pitch_deg: 2.0,
            },
        }
    }

    fn problem(text: &[u8]) -> StateProblem {
        decode(text).unwrap_err()
    }

    /// The encoded text with `f` applied to its body and the crc16 recomputed.
    fn edited(f: impl Fn(&str) -> String) -> String {
        let text = encode(&snap());
        let body_end = text.trim_end_matches('\n').rfind('\n').unwrap() + 1;
        let body = f(&text[..body_end]);
        format!("{body}crc16 = {:04X}\n", crc16_ccitt(body.as_bytes()))
    }

    #[test]
    fn snapshot_round_trips_bit_exactly() {
        let text = encode(&snap());
        assert!(text.contains("\nformat = tilt3d-pose-state/1\n"), "{text}");
        assert!(text.contains("\ndevice_time_us = 987654321\n"), "{text}");
        assert_eq!(decode(text.as_bytes()).unwrap(), snap());
    }

    #[test]
    fn every_truncation_is_refused() {
        let text = encode(&snap());
        for n in 0..text.len() {
            let r = decode(&text.as_bytes()[..n]);
            assert!(r.is_err(), "{n} of {} bytes decoded: {r:?}", text.len());
        }
        assert_eq!(problem(b""), StateProblem::Empty);
        assert_eq!(problem(&text.as_bytes()[..text.len() - 1]), StateProblem::Truncated);
        let without_crc = &text[..text.rfind("crc16").unwrap()];
        assert_eq!(problem(without_crc.as_bytes()), StateProblem::Truncated);
    }

    #[test]
    fn a_flipped_digit_fails_the_checksum() {
        let text = encode(&snap()).replace("x_m = 0.333", "x_m = 0.334");
        assert!(matches!(problem(text.as_bytes()), StateProblem::Checksum { .. }));
    }

    #[test]
    fn other_files_and_formats_are_named() {
        assert!(matches!(problem(b"\x89PNG\r\n\x1a\n\xff\xfe"), StateProblem::NotAStateFile(_)));
        assert!(matches!(problem(b"[pose]\ndevice = \"/dev/ttyUSB2\"\n"), StateProblem::NotAStateFile(_)));
        let v2 = encode(&snap()).replace("tilt3d-pose-state/1", "tilt3d-pose-state/2");
        assert_eq!(problem(v2.as_bytes()), StateProblem::UnsupportedFormat { found: "tilt3d-pose-state/2".into() });
    }

    #[test]
    fn bad_values_name_key_and_line() {
        let nan = edited(|b| b.replace("z_m = 0.125", "z_m = NaN"));
        let StateProblem::Line { line, reason } = problem(nan.as_bytes()) else { panic!() };
        assert_eq!(line, 9);
        assert!(reason.contains("z_m = NaN is not finite"), "{reason}");
        let neg = edited(|b| b.replace("device_time_us = 987654321", "device_time_us = -5"));
        assert!(
            matches!(problem(neg.as_bytes()), StateProblem::Line { reason, .. } if reason.contains("device_time_us"))
        );
        let missing = edited(|b| b.replace("path_m = 12.75\n", ""));
        assert_eq!(problem(missing.as_bytes()), StateProblem::Missing("path_m"));
        let twice = edited(|b| format!("{b}x_m = 1\n"));
        assert!(matches!(problem(twice.as_bytes()), StateProblem::Line { reason, .. } if reason.contains("twice")));
        let unknown = edited(|b| format!("{b}colour = red\n"));
        assert!(matches!(problem(unknown.as_bytes()), StateProblem::Line { reason, .. } if reason.contains("colour")));
    }

    #[test]
    fn writer_replaces_the_file_and_leaves_no_temp() {
        let dir = std::env::temp_dir().join(format!("tilt3d-pose-state-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("pose.state");
        assert!(load(&path).unwrap().is_none(), "no file is no state, not an error");
        let mut w = StateWriter::new(&path);
        w.save(&snap()).unwrap();
        let mut later = snap();
        later.x_m = 2.0;
        w.save(&later).unwrap();
        assert_eq!(load(&path).unwrap(), Some(later));
        assert!(!dir.join("pose.state.tmp").exists());
        std::fs::write(&path, &encode(&snap()).as_bytes()[..100]).unwrap();
        let e = load(&path).unwrap_err();
        assert!(matches!(e, StateFileError::Invalid { problem: StateProblem::Truncated, .. }), "{e}");
        assert!(e.to_string().contains("pose.state"), "{e}");
        std::fs::write(&path, vec![b'#'; 20_000]).unwrap();
        assert!(matches!(load(&path), Err(StateFileError::Invalid { problem: StateProblem::NotAStateFile(_), .. })));
        let mut nowhere = StateWriter::new(&dir.join("missing-dir").join("pose.state"));
        assert!(matches!(nowhere.save(&snap()), Err(StateFileError::Write { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
