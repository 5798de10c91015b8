//! Programs from a file: the `[[turntable]]` array of a scenario
//! (docs/interfaces.md) or of any TOML file, so that `tilt3d-turntable
//! --program scenario.toml` runs exactly the program the simulator runs.

use std::path::Path;

use tilt3d_config::{TurntableLimits, TurntableSegment};

use crate::motion::check_program;

/// A program file that cannot be used; the message names the file and the key.
#[derive(Debug, thiserror::Error)]
pub enum ProgramFileError {
    #[error("cannot read program file {path}: {message}")]
    Read { path: String, message: String },
    #[error("invalid program file {origin}: {message}")]
    Parse { origin: String, message: String },
    #[error("program file {origin} has no [[turntable]] array")]
    Missing { origin: String },
    #[error("program file {origin}: {message}")]
    Invalid { origin: String, message: String },
}

/// Parses the `[[turntable]]` segments of TOML `text` and checks them
/// against `limits`. Other tables of the file (a scenario's world) are
/// ignored; unknown keys inside a segment are errors.
pub fn parse_program(
    text: &str,
    origin: &str,
    limits: &TurntableLimits,
) -> Result<Vec<TurntableSegment>, ProgramFileError> {
    let parse = |message: String| ProgramFileError::Parse { origin: origin.to_string(), message };
    let doc: toml::Table = toml::from_str(text).map_err(|e| parse(e.to_string()))?;
    let Some(value) = doc.get("turntable") else {
        return Err(ProgramFileError::Missing { origin: origin.to_string() });
    };
    let segments: Vec<TurntableSegment> =
        value.clone().try_into().map_err(|e: toml::de::Error| parse(e.to_string()))?;
    check_program(&segments, limits)
        .map_err(|e| ProgramFileError::Invalid { origin: origin.to_string(), message: e.to_string() })?;
    Ok(segments)
}

/// Reads and parses a program file.
pub fn load_program(path: &Path, limits: &TurntableLimits) -> Result<Vec<TurntableSegment>, ProgramFileError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| ProgramFileError::Read { path: path.display().to_string(), message: e.to_string() })?;
    parse_program(&text, &path.display().to_string(), limits)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenarios() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../sim/scenarios")
    }

    #[test]
    fn reads_the_program_of_a_real_scenario() {
        let p = load_program(&scenarios().join("wall-corner.toml"), &TurntableLimits::default()).unwrap();
        assert_eq!(
            p,
            vec![TurntableSegment::Nod {
                pan_deg: 0.0,
                pitch_min_deg: -50.0,
                pitch_max_deg: 10.0,
                duration_s: 40.0,
                speed_dps: None
            }]
        );
    }

    #[test]
    fn errors_name_the_file_and_the_key() {
        let l = TurntableLimits::default();
        let e = parse_program(
            "[[turntable]]\nkind = \"hold\"\npan_deg = 0.0\npitch_deg = 0.0\nduration_s = 1.0\ntypo = 1\n",
            "p.toml",
            &l,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("p.toml") && e.contains("typo"), "{e}");
        let e = parse_program(
            "[[turntable]]\nkind = \"hold\"\npan_deg = 170.0\npitch_deg = 0.0\nduration_s = 1.0\n",
            "p.toml",
            &l,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("turntable[0].pan_deg"), "{e}");
        assert!(matches!(parse_program("name = \"x\"\n", "p.toml", &l), Err(ProgramFileError::Missing { .. })));
    }
}
