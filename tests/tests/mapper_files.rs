//! The mapper process and the files it owns: a checkpoint it cannot use is
//! kept (set aside or refused), never overwritten; an export or checkpoint it
//! cannot write makes it exit non-zero, saying what is missing.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use tilt3d_tests::{ChildGuard, TestGroup, bin, read_log};

/// A group config whose mapper writes into `dir`, checkpointing every 0.2 s.
fn config(g: &TestGroup, dir: &Path, extra_mapper: &str) -> PathBuf {
    g.write_config(&format!(
        "[mapper]\ncheckpoint_path = {:?}\nexport_dir = {:?}\ncheckpoint_period_s = 0.2\n{extra_mapper}\n",
        dir.join("map.ckpt").display().to_string(),
        dir.join("map").display().to_string(),
    ))
}

fn rejected_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .expect("read dir")
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("map.ckpt.rejected-")))
        .collect();
    v.sort();
    v
}

/// The unusable checkpoints of the issue: empty, bad magic, truncated.
fn bad_checkpoints(good: &[u8]) -> Vec<(&'static str, Vec<u8>)> {
    let mut flipped = good.to_vec();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0xFF;
    vec![
        ("zero-length", Vec::new()),
        ("bad magic", b"NOTACKPT and some more bytes than a header has, surely".to_vec()),
        ("truncated", good[..good.len() * 2 / 3].to_vec()),
        ("bad checksum", flipped),
    ]
}

/// A checkpoint of an empty map as the mapper itself writes it.
fn good_checkpoint(g: &TestGroup, dir: &Path) -> Vec<u8> {
    let cfg = config(g, dir, "");
    let log = dir.join("first.log");
    let mut m = ChildGuard::spawn_logged("mapper", Command::new(bin("tilt3d-mapper")).arg("--config").arg(&cfg), &log);
    let ckpt = dir.join("map.ckpt");
    for _ in 0..100 {
        if ckpt.exists() {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    m.signal(15);
    assert!(m.wait_timeout(Duration::from_secs(10)).is_some_and(|s| s.success()), "{}", read_log(&log));
    std::fs::read(&ckpt).expect("the mapper wrote a checkpoint")
}

#[test]
fn an_unusable_checkpoint_is_set_aside_and_never_overwritten() {
    let g = TestGroup::new("ckpt-aside");
    let dir = g.dir.path().join("files");
    std::fs::create_dir_all(&dir).unwrap();
    let good = good_checkpoint(&g, &dir);
    for (what, bytes) in bad_checkpoints(&good) {
        for p in rejected_files(&dir) {
            std::fs::remove_file(p).unwrap();
        }
        std::fs::write(dir.join("map.ckpt"), &bytes).unwrap();
        let cfg = config(&g, &dir, "");
        let log = dir.join("aside.log");
        let mut m =
            ChildGuard::spawn_logged("mapper", Command::new(bin("tilt3d-mapper")).arg("--config").arg(&cfg), &log);
        // Long enough for several periodic checkpoints, then a power cut.
        std::thread::sleep(Duration::from_millis(1500));
        m.signal(9);
        let _ = m.wait_timeout(Duration::from_secs(5));
        let kept = rejected_files(&dir);
        assert_eq!(kept.len(), 1, "{what}: one file set aside; log:\n{}", read_log(&log));
        assert_eq!(std::fs::read(&kept[0]).unwrap(), bytes, "{what}: the set-aside file keeps its bytes");
        let text = read_log(&log);
        assert!(text.contains("set aside") && text.contains(&*kept[0].to_string_lossy()), "{what}: {text}");
    }
}

#[test]
fn a_refused_checkpoint_stops_the_mapper_and_stays_as_it_was() {
    let g = TestGroup::new("ckpt-refuse");
    let dir = g.dir.path().join("files");
    std::fs::create_dir_all(&dir).unwrap();
    let bytes = b"NOTACKPT this is somebody's map, damaged".to_vec();
    std::fs::write(dir.join("map.ckpt"), &bytes).unwrap();
    let cfg = config(&g, &dir, "on_incompatible_checkpoint = \"refuse\"");
    let out = Command::new(bin("tilt3d-mapper")).arg("--config").arg(&cfg).output().expect("run the mapper");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "refused: exit non-zero");
    assert!(err.contains("map.ckpt") && err.contains("set-aside"), "the error names the file and the choice: {err}");
    assert!(!err.contains("stack backtrace"), "a user error is no stack trace: {err}");
    assert_eq!(std::fs::read(dir.join("map.ckpt")).unwrap(), bytes);
    assert!(rejected_files(&dir).is_empty());
}

#[test]
fn a_checkpoint_from_another_grid_is_not_loaded_into_this_one() {
    let g = TestGroup::new("ckpt-grid");
    let dir = g.dir.path().join("files");
    std::fs::create_dir_all(&dir).unwrap();
    let good = good_checkpoint(&g, &dir);
    std::fs::write(dir.join("map.ckpt"), &good).unwrap();
    // Same file, a config whose grid has another cell size.
    let cfg = g.write_config(&format!(
        "[mapper]\ncheckpoint_path = {:?}\nexport_dir = {:?}\non_incompatible_checkpoint = \"refuse\"\n\n[grid]\ncell_m = 0.05\n",
        dir.join("map.ckpt").display().to_string(),
        dir.join("map").display().to_string(),
    ));
    let out = Command::new(bin("tilt3d-mapper")).arg("--config").arg(&cfg).output().expect("run the mapper");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("map.ckpt"), "{err}");
    assert_eq!(std::fs::read(dir.join("map.ckpt")).unwrap(), good);
}

#[test]
fn a_mapper_that_cannot_write_its_export_exits_non_zero_naming_it() {
    let g = TestGroup::new("export-fail");
    let dir = g.dir.path().join("files");
    std::fs::create_dir_all(&dir).unwrap();
    // The export directory's place is taken by a file: nothing can be written there.
    std::fs::write(dir.join("map"), b"not a directory").unwrap();
    let cfg = config(&g, &dir, "");
    let log = dir.join("fail.log");
    let mut m = ChildGuard::spawn_logged("mapper", Command::new(bin("tilt3d-mapper")).arg("--config").arg(&cfg), &log);
    std::thread::sleep(Duration::from_millis(800));
    m.signal(15);
    let st = m.wait_timeout(Duration::from_secs(10)).expect("the mapper stops");
    let text = read_log(&log);
    assert!(!st.success(), "exit non-zero after failing to write the export: {text}");
    assert!(text.contains("export") && text.contains("not a directory"), "{text}");
    assert_eq!(std::fs::read(dir.join("map")).unwrap(), b"not a directory", "the file in the way is untouched");
}

#[test]
fn empty_output_paths_are_config_errors() {
    let g = TestGroup::new("empty-paths");
    for key in ["checkpoint_path", "export_dir"] {
        let cfg = g.write_config(&format!("[mapper]\n{key} = \"\"\n"));
        let out = Command::new(bin("tilt3d-mapper")).arg("--config").arg(&cfg).output().expect("run the mapper");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{key}: {err}");
        assert!(err.contains(key), "{key}: the error names the key: {err}");
    }
}
