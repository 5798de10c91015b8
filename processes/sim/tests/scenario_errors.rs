//! A malformed scenario of each kind gives a clear error naming the bad key
//! (or value) and its line (docs/interfaces.md: typos must not pass silently).

use tilt3d_sim::{Scenario, ScenarioError};

const GOOD: &str = include_str!("../scenarios/obstacle-course.toml");

fn error_of(text: &str) -> String {
    match Scenario::from_toml_str(text, "bad.toml") {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e.to_string(),
    }
}

/// The 1-based line of the first line of `text` that starts with `prefix`.
fn line_of(text: &str, prefix: &str) -> usize {
    text.lines().position(|l| l.trim_start().starts_with(prefix)).expect("prefix present") + 1
}

#[test]
fn the_bundled_file_is_good() {
    Scenario::from_toml_str(GOOD, "good.toml").unwrap();
}

#[test]
fn unknown_key_is_named_with_its_line() {
    let text = GOOD.replace("speed_mps = 0.25", "speed_mps = 0.25\nspeeed_mps = 0.3");
    let err = error_of(&text);
    let line = line_of(&text, "speeed_mps");
    assert!(err.contains("speeed_mps") && err.contains(&format!("line {line}")), "{err}");
    assert!(err.contains("bad.toml"), "{err}");
}

#[test]
fn unknown_key_inside_a_turntable_segment_is_named_with_its_line() {
    let text = GOOD.replace("pitch_deg = -45.0", "pitch_deg = -45.0\npich_deg = 3.0");
    let err = error_of(&text);
    let line = line_of(&text, "pich_deg");
    assert!(err.contains("turntable[0].pich_deg") && err.contains(&format!("line {line}")), "{err}");
}

#[test]
fn unknown_section_is_named() {
    let err = error_of(&format!("{GOOD}\n[[boxx]]\ncenter = [1.0, 1.0]\n"));
    assert!(err.contains("boxx"), "{err}");
}

#[test]
fn wrong_type_is_named_with_its_line() {
    let text = GOOD.replacen("duration_s = 32.0", "duration_s = \"thirty-two\"", 1);
    let err = error_of(&text);
    assert!(err.contains("duration_s") && err.contains("thirty-two"), "{err}");
    assert!(err.contains(&format!("line {}", line_of(&text, "duration_s"))), "{err}");

    let text = GOOD.replace("pitch_deg = -45.0", "pitch_deg = \"down\"");
    let err = error_of(&text);
    assert!(
        err.contains("turntable[0].pitch_deg") && err.contains(&format!("line {}", line_of(&text, "pitch_deg"))),
        "{err}"
    );

    let text = GOOD.replace("size = [0.30, 0.30, 0.03]", "size = [0.30, 0.30]");
    let err = error_of(&text);
    assert!(
        err.contains("length 3") && err.contains(&format!("line {}", line_of(&text, "size = [0.30, 0.30]"))),
        "{err}"
    );
}

#[test]
fn missing_required_key_is_named() {
    let err = error_of(&GOOD.replace("duration_s = 32.0\n", ""));
    assert!(err.contains("missing field `duration_s`"), "{err}");
    // Inside an entry: a cylinder without its radius.
    let err = error_of(&GOOD.replace("radius_m = 0.055\n", ""));
    assert!(err.contains("missing field `radius_m`"), "{err}");
    // A turntable segment without its pitch.
    let err = error_of(&GOOD.replace("pitch_deg = -45.0\n", ""));
    assert!(err.contains("turntable[0]") && err.contains("missing field `pitch_deg`"), "{err}");
}

#[test]
fn limit_violation_names_the_dotted_key_and_line() {
    let text = GOOD.replace("pitch_deg = -45.0", "pitch_deg = -60.0");
    let err = error_of(&text);
    let line = line_of(&text, "pitch_deg");
    assert!(err.contains(&format!("turntable[0].pitch_deg (line {line})")), "{err}");
    assert!(err.contains("-60") && err.contains("[-50, 15]"), "{err}");

    // Several at once, each with its key.
    let text = format!(
        "{}\n[[turntable]]\nkind = \"sweep\"\npitch_deg = 0.0\npan_min_deg = -170.0\npan_max_deg = 10.0\nduration_s = 1.0\n",
        GOOD.replace("gyro_drift_dps = 0.01", "gyro_drift_dps = -1.0")
    );
    let err = error_of(&text);
    assert!(err.contains(&format!("turntable[1].pan_min_deg (line {})", line_of(&text, "pan_min_deg"))), "{err}");
    assert!(err.contains(&format!("robot.noise.gyro_drift_dps (line {})", line_of(&text, "gyro_drift_dps"))), "{err}");
    assert!(matches!(Scenario::from_toml_str(&text, "x"), Err(ScenarioError::Invalid { .. })));
}

#[test]
fn speeds_above_the_maxima_are_clamped_not_refused() {
    let text = "name = \"n\"\nduration_s = 5.0\n[[turntable]]\nkind = \"nod\"\npan_deg = 0.0\npitch_min_deg = -40.0\n\
                pitch_max_deg = 0.0\nduration_s = 5.0\nspeed_dps = 50.0\n";
    let s = Scenario::from_toml_str(text, "t").unwrap();
    assert_eq!(s.turntable[0].clamped_speed_dps(&s.turntable_limits()), 8.0);
    let notes = s.clamp_notes();
    assert!(notes.len() == 1 && notes[0].contains("turntable[0].speed_dps"), "{notes:?}");
}

#[test]
fn unknown_bundled_name_lists_the_bundled_ones() {
    let err = Scenario::resolve("no-such-scenario").unwrap_err().to_string();
    assert!(err.contains("no-such-scenario") && err.contains("obstacle-course"), "{err}");
}
