//! Missing, truncated and garbled inputs: a clear error naming the file (and
//! line), from the library and from the binary, never a panic.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

use tilt3d_config::RobotConfig;
use tilt3d_replay::carmen::{self, CarmenOptions};
use tilt3d_replay::tdtk::{self, TdtkOptions};

fn data(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/data").join(rel)
}

fn tdtk_err(base: &Path, out: &Path) -> String {
    tdtk::replay_3dtk(base, out, &RobotConfig::default(), &TdtkOptions::default(), &mut |_| {}).unwrap_err().to_string()
}

fn carmen_err(log: &Path, out: &Path) -> String {
    carmen::replay_carmen(log, out, &RobotConfig::default(), &CarmenOptions::default(), &mut |_| {})
        .unwrap_err()
        .to_string()
}

/// A copy of a 3DTK scan in `dir`: the ranges' first `lines` lines, then
/// `tail`; the frames file as given.
fn fake_3dtk(dir: &Path, lines: usize, tail: &str, frames: Option<&str>) -> PathBuf {
    let text = std::fs::read_to_string(data("3dtk-tilting-lms/scan000_ranges_cm.txt")).unwrap();
    let mut f = std::fs::File::create(dir.join("scan000_ranges_cm.txt")).unwrap();
    for l in text.lines().take(lines) {
        writeln!(f, "{l}").unwrap();
    }
    f.write_all(tail.as_bytes()).unwrap();
    if let Some(fr) = frames {
        std::fs::write(dir.join("scan000.frames"), fr).unwrap();
    }
    dir.join("scan000")
}

#[test]
fn tdtk_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let e = tdtk_err(&dir.path().join("scan042"), &out);
    assert!(e.contains("scan042_ranges_cm.txt") && e.contains("no such file"), "{e}");
    // No pose file at all.
    let base = fake_3dtk(dir.path(), 20, "", None);
    let e = tdtk_err(&base, &out);
    assert!(e.contains("scan000.frames") && e.contains("scan000.pose"), "{e}");
    let id = "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1 2\n";
    // Truncated ranges: the last line stops half way (line 3 after the
    // two comment lines and one slice).
    let text = std::fs::read_to_string(data("3dtk-tilting-lms/scan000_ranges_cm.txt")).unwrap();
    let third = text.lines().nth(3).unwrap();
    let base = fake_3dtk(dir.path(), 3, &third[..third.len() / 2], Some(id));
    let e = tdtk_err(&base, &out);
    assert!(e.contains("scan000_ranges_cm.txt line 4") && e.contains("expected tilt + 360"), "{e}");
    // Garbled range.
    let base = fake_3dtk(dir.path(), 4, &third.replacen(' ', " x", 2), Some(id));
    let e = tdtk_err(&base, &out);
    assert!(e.contains("line 5") && e.contains("not a number"), "{e}");
    // Garbled frames: a non-rigid matrix on line 2.
    let base = fake_3dtk(dir.path(), 10, "", Some(&format!("{id}1 0 0 0 0 3 0 0 0 0 1 0 0 0 0 1 2\n")));
    let e = tdtk_err(&base, &out);
    assert!(e.contains("scan000.frames line 2") && e.contains("rigid"), "{e}");
    // Truncated .pose (used when there is no .frames).
    std::fs::remove_file(dir.path().join("scan000.frames")).unwrap();
    std::fs::write(dir.path().join("scan000.pose"), "0 0 0\n").unwrap();
    let e = tdtk_err(&base, &out);
    assert!(e.contains("scan000.pose line 1") && e.contains("truncated"), "{e}");
    // And with a complete .pose the same files replay.
    std::fs::write(dir.path().join("scan000.pose"), "0 0 0\n0 0 0\n").unwrap();
    tdtk::replay_3dtk(&base, &out, &RobotConfig::default(), &TdtkOptions::default(), &mut |_| {}).unwrap();
}

#[test]
fn carmen_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let e = carmen_err(&dir.path().join("none.log.gz"), &out);
    assert!(e.contains("none.log.gz") && e.contains("No such file"), "{e}");
    // A gzip file cut short: the decompressor fails on some line.
    let gz = std::fs::read(data("carmen-lms/csail-corrected.log.gz")).unwrap();
    let cut = dir.path().join("cut.log.gz");
    std::fs::write(&cut, &gz[..gz.len() / 3]).unwrap();
    let e = carmen_err(&cut, &out);
    assert!(e.contains("cut.log.gz line ") && e.contains("truncated or corrupt"), "{e}");
    // Not gzip, not text.
    let junk = dir.path().join("junk.log");
    std::fs::write(&junk, [0x00, 0xff, 0xfe, b'\n']).unwrap();
    let e = carmen_err(&junk, &out);
    assert!(e.contains("junk.log line 1") && e.contains("UTF-8"), "{e}");
    // A plain-text log with a garbled FLASER line 2.
    let mut line = String::from("FLASER 361");
    for _ in 0..361 {
        line.push_str(" 3.5");
    }
    line.push_str(" 0 0 0 0 0 0 1 h 1\n");
    let plain = dir.path().join("plain.log");
    std::fs::write(&plain, format!("{line}{}", line.replacen(" 3.5", " 3.5e", 10))).unwrap();
    let e = carmen_err(&plain, &out);
    assert!(e.contains("plain.log line 2") && e.contains("range 0 \"3.5e\""), "{e}");
    // Bad options are named too.
    let opts = CarmenOptions { scan_period_s: 0.0, ..CarmenOptions::default() };
    let e = carmen::replay_carmen(&plain, &out, &RobotConfig::default(), &opts, &mut |_| {}).unwrap_err().to_string();
    assert!(e.contains("scan period"), "{e}");
}

#[test]
fn the_binary_reports_errors_without_panicking() {
    let dir = tempfile::tempdir().unwrap();
    let gz = std::fs::read(data("carmen-lms/csail-corrected.log.gz")).unwrap();
    let cut = dir.path().join("cut.log.gz");
    std::fs::write(&cut, &gz[..gz.len() / 2]).unwrap();
    let bin = env!("CARGO_BIN_EXE_tilt3d-replay");
    let outdir = dir.path().join("o");
    let missing = dir.path().join("scan9");
    let cases: [Vec<&std::ffi::OsStr>; 3] = [
        vec!["--carmen".as_ref(), cut.as_os_str(), "--out".as_ref(), outdir.as_os_str()],
        vec!["--3dtk".as_ref(), missing.as_os_str(), "--out".as_ref(), outdir.as_os_str()],
        vec!["--out".as_ref(), outdir.as_os_str()],
    ];
    let expect = ["cut.log.gz line ", "scan9_ranges_cm.txt", "required"];
    for (args, want) in cases.iter().zip(expect) {
        let o = Command::new(bin).args(args).arg("--quiet").output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(err.contains(want) && !err.contains("panicked"), "{args:?}: {err}");
    }
    // And a good run through the binary writes every output file.
    let o = Command::new(bin)
        .args(["--carmen".as_ref(), data("carmen-lms/csail-corrected.log.gz").as_os_str()])
        .args(["--out".as_ref(), outdir.as_os_str(), "--max-scans".as_ref(), "5".as_ref(), "--quiet".as_ref()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "elevation.npy",
        "obstacle.npy",
        "meta.json",
        "beams_seq.npy",
        "beams_range_cm.npy",
        "beams_decision.npy",
        tilt3d_replay::PATH_FILE,
        tilt3d_replay::PNG_FILE,
        tilt3d_replay::PLY_FILE,
        tilt3d_replay::SUMMARY_FILE,
    ] {
        assert!(outdir.join(f).is_file(), "{f} missing");
    }
}
