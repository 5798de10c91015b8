//! Files survive what a robot's disk sees: a power cut (SIGKILL) at any
//! moment of a write, a full disk, a read-only one.
//!
//! - Power cut: a child process rewrites a 2 MB checkpoint-like file and a
//!   three-file export set in a loop through `tilt3d-files` (the code every
//!   tool writes with); it is killed at random moments 200 times, and after
//!   each kill the file and the set must each be one complete generation.
//! - Full and read-only disks (a small tmpfs this test mounts; needs root,
//!   as CI has): `tilt3d-sim offline` and the mapper fail with a non-zero
//!   exit naming what they could not write, and leave the previous outputs
//!   as they were.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use tilt3d_tests::{ChildGuard, TestGroup, bin, read_log};

const WORDS: usize = 256 * 1024; // 2 MiB of u64
const CHILD_DIR: &str = "TILT3D_POWER_CUT_DIR";

/// One generation's checkpoint image: every word is the generation.
fn image(generation: u64) -> Vec<u8> {
    std::iter::repeat_n(generation.to_le_bytes(), WORDS).flatten().collect()
}

/// The generation a checkpoint file holds, if it is one whole image.
fn generation_of(bytes: &[u8]) -> Result<u64, String> {
    if bytes.len() != WORDS * 8 {
        return Err(format!("{} bytes, a whole image has {}", bytes.len(), WORDS * 8));
    }
    let first = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes"));
    match bytes.chunks_exact(8).position(|w| u64::from_le_bytes(w.try_into().expect("8")) != first) {
        None => Ok(first),
        Some(i) => Err(format!("word {i} differs from generation {first}: mixed or torn")),
    }
}

/// The generation an export set holds, if its three files agree.
fn export_generation(dir: &Path) -> Result<Option<u64>, String> {
    if !dir.exists() {
        return Ok(None);
    }
    let meta = std::fs::read_to_string(dir.join("meta.json")).map_err(|e| format!("meta.json: {e}"))?;
    let g: u64 = meta.trim().parse().map_err(|_| format!("meta.json {meta:?}"))?;
    let e = tilt3d_mapper::npy::read::<f32>(&dir.join("elevation.npy")).map_err(|e| e.to_string())?;
    let o = tilt3d_mapper::npy::read::<u32>(&dir.join("obstacle.npy")).map_err(|e| e.to_string())?;
    if e.data.iter().any(|&v| v != g as f32) || o.data.iter().any(|&v| u64::from(v) != g) {
        return Err(format!("the export's files disagree with meta.json's generation {g}"));
    }
    Ok(Some(g))
}

/// The child half: rewrites both forever, each generation one higher.
#[test]
#[ignore = "run by power_cuts_never_leave_a_torn_or_mixed_file"]
fn power_cut_child() {
    let Some(dir) = std::env::var_os(CHILD_DIR).map(PathBuf::from) else { return };
    let ckpt = dir.join("map.ckpt");
    let export = dir.join("map");
    let mut g = std::fs::read(&ckpt).ok().and_then(|b| generation_of(&b).ok()).unwrap_or(0) + 1;
    let file = tilt3d_files::AtomicFile::new(&ckpt);
    loop {
        file.write(&image(g)).expect("checkpoint write");
        let staged = tilt3d_files::StagedDir::begin(&export).expect("staging");
        tilt3d_mapper::npy::write(&staged.path().join("elevation.npy"), &[512, 512], &vec![g as f32; 512 * 512])
            .expect("elevation");
        tilt3d_mapper::npy::write(&staged.path().join("obstacle.npy"), &[512, 512], &vec![g as u32; 512 * 512])
            .expect("obstacle");
        tilt3d_files::write_atomic(&staged.path().join("meta.json"), g.to_string().as_bytes()).expect("meta");
        staged.commit().expect("commit");
        g += 1;
    }
}

#[test]
fn power_cuts_never_leave_a_torn_or_mixed_file() {
    let dir = tempfile::Builder::new().prefix("tilt3d-power-cut-").tempdir().expect("tempdir");
    let me = std::env::current_exe().expect("test binary");
    // A deterministic spread of kill moments, 1–80 ms after the start.
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    let mut last_seen = 0u64;
    let mut torn_temporaries = 0;
    for round in 0..200 {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        let wait_ms = 1 + state % 80;
        let mut child = ChildGuard::spawn(
            "writer",
            Command::new(&me)
                .args(["--ignored", "--exact", "power_cut_child", "--nocapture", "--test-threads=1"])
                .env(CHILD_DIR, dir.path())
                .stdout(std::process::Stdio::null())
                .stderr(std::process::Stdio::null()),
        );
        std::thread::sleep(Duration::from_millis(wait_ms));
        child.signal(9);
        let _ = child.wait_timeout(Duration::from_secs(10));
        let ckpt = dir.path().join("map.ckpt");
        if ckpt.exists() {
            let g = generation_of(&std::fs::read(&ckpt).expect("read"))
                .unwrap_or_else(|e| panic!("round {round}, killed after {wait_ms} ms: checkpoint {e}"));
            assert!(g >= last_seen, "round {round}: generation went back from {last_seen} to {g}");
            last_seen = g;
        }
        export_generation(&dir.path().join("map"))
            .unwrap_or_else(|e| panic!("round {round}, killed after {wait_ms} ms: export {e}"));
        torn_temporaries += usize::from(dir.path().join("map.ckpt.tmp").exists());
    }
    assert!(last_seen > 0, "the writer completed at least one checkpoint in 200 runs");
    // Kills landed mid-write too (a temporary left behind), so the test saw the hard case.
    assert!(torn_temporaries > 0, "no kill landed inside a write: the test proved nothing");
}

/// A tmpfs of `size` mounted at a fresh directory, unmounted on drop.
struct SmallDisk {
    dir: tempfile::TempDir,
}

impl SmallDisk {
    fn mount(size: &str) -> Self {
        let dir = tempfile::Builder::new().prefix("tilt3d-disk-").tempdir().expect("tempdir");
        let st = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(dir.path())
            .status()
            .expect("run mount");
        assert!(st.success(), "mounting a tmpfs needs root (CI runs as root)");
        Self { dir }
    }

    fn path(&self) -> &Path {
        self.dir.path()
    }

    fn remount_read_only(&self) {
        let st = Command::new("mount").args(["-o", "remount,ro"]).arg(self.path()).status().expect("remount");
        assert!(st.success());
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(self.dir.path()).status();
    }
}

fn short_scenario(dir: &Path) -> PathBuf {
    let text =
        std::fs::read_to_string(tilt3d_tests::workspace_root().join("processes/sim/scenarios/obstacle-course.toml"))
            .expect("scenario");
    let p = dir.join("short.toml");
    std::fs::write(&p, text.replace("duration_s = 32.0", "duration_s = 4.0")).expect("write");
    p
}

#[test]
fn a_full_or_read_only_disk_fails_the_simulator_loudly_and_keeps_the_old_outputs() {
    let work = tempfile::tempdir().expect("tempdir");
    let scenario = short_scenario(work.path());
    let disk = SmallDisk::mount("256k");
    let out = disk.path().join("out");
    // A first run that fits (no PNG, small map) sets the previous outputs.
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("metrics.json"), b"{\"previous\": true}").unwrap();
    let run = Command::new(bin("tilt3d-sim"))
        .args(["offline"])
        .arg(&scenario)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run the simulator");
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success(), "a full disk is an error: {err}");
    assert!(err.contains("error:") && (err.contains("No space left") || err.contains("space")), "{err}");
    assert_eq!(std::fs::read(out.join("metrics.json")).unwrap(), b"{\"previous\": true}", "the old outputs stay");
    let stray: Vec<_> = std::fs::read_dir(disk.path()).unwrap().filter_map(Result::ok).map(|e| e.file_name()).collect();
    assert_eq!(stray, vec![std::ffi::OsString::from("out")], "no staging directory left behind");

    disk.remount_read_only();
    let run = Command::new(bin("tilt3d-sim")).args(["offline"]).arg(&scenario).arg("--out").arg(&out).output().unwrap();
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success() && err.contains("Read-only"), "{err}");
    assert_eq!(std::fs::read(out.join("metrics.json")).unwrap(), b"{\"previous\": true}");
}

#[test]
fn a_mapper_on_a_full_disk_exits_non_zero_and_keeps_its_last_checkpoint() {
    let g = TestGroup::new("full-disk");
    let disk = SmallDisk::mount("64k");
    let ckpt = disk.path().join("map.ckpt");
    let cfg = g.write_config(&format!(
        "[mapper]\ncheckpoint_path = {:?}\nexport_dir = {:?}\ncheckpoint_period_s = 0.2\n",
        ckpt.display().to_string(),
        disk.path().join("map").display().to_string(),
    ));
    // Fill the disk, keeping room for the checkpoint of an empty map only.
    let log = g.dir.path().join("mapper.log");
    let mut m = ChildGuard::spawn_logged("mapper", Command::new(bin("tilt3d-mapper")).arg("--config").arg(&cfg), &log);
    for _ in 0..100 {
        if ckpt.exists() {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let good = std::fs::read(&ckpt).expect("a first checkpoint fits");
    let mut filler = 0;
    while std::fs::write(disk.path().join(format!("fill{filler}")), vec![0u8; 4096]).is_ok() {
        filler += 1;
    }
    std::thread::sleep(Duration::from_millis(600));
    m.signal(15);
    let st = m.wait_timeout(Duration::from_secs(10)).expect("the mapper stops");
    let text = read_log(&log);
    assert!(!st.success(), "nothing could be written at exit: non-zero: {text}");
    assert!(text.contains("No space left"), "{text}");
    assert_eq!(std::fs::read(&ckpt).unwrap(), good, "the last good checkpoint is intact");
}
