//! Helpers for the integration tests: an isolated iceoryx2 group per test,
//! paths to the workspace's binaries and data, child processes that are
//! always reaped.

use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::sync::atomic::{AtomicU32, Ordering};
use tilt3d_shared_types::{ELEVATION_UNKNOWN, GridTile, TILE_CELLS};

use tilt3d_config::IpcConfig;

/// An iceoryx2 group of its own: a fresh root path and prefix so that
/// parallel tests and CI runs never see each other's services or stale
/// segments. The root directory is removed on drop.
pub struct TestGroup {
    pub dir: tempfile::TempDir,
    pub ipc: IpcConfig,
}

impl TestGroup {
    pub fn new(tag: &str) -> Self {
        static N: AtomicU32 = AtomicU32::new(0);
        let dir = tempfile::Builder::new().prefix(&format!("tilt3d-{tag}-")).tempdir().expect("tempdir");
        let n = N.fetch_add(1, Ordering::Relaxed);
        let nanos =
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.subsec_nanos()).unwrap_or(0);
        let ipc = IpcConfig {
            root_path: dir.path().join("iox2"),
            prefix: format!("t{}_{}_{:x}_", std::process::id(), n, nanos),
            ..IpcConfig::default()
        };
        std::fs::create_dir_all(&ipc.root_path).expect("root path");
        Self { dir, ipc }
    }

    /// A robot config file for this group in the temp dir, with `extra`
    /// TOML appended (sections other than `[ipc]`).
    pub fn write_config(&self, extra: &str) -> PathBuf {
        let path = self.dir.path().join("robot.toml");
        let text = format!(
            "[ipc]\nroot_path = {:?}\nprefix = {:?}\n\n{extra}\n",
            self.ipc.root_path.display().to_string(),
            self.ipc.prefix
        );
        std::fs::write(&path, text).expect("write config");
        path
    }
}

/// The workspace root (this crate lives in `<root>/tests`).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("workspace root").to_path_buf()
}

/// The real SICK data vendored in `tests/data` (its README: provenance, licences).
pub fn test_data() -> PathBuf {
    workspace_root().join("tests").join("data")
}

/// A launch file in `dir` for the bundled obstacle course shortened to
/// `duration_s` scenario seconds (written beside it), the sim robot config,
/// output under `dir/out`, with `extra` TOML appended (e.g. a `[viz]`
/// section). The run directory is `dir/out/obstacle-course`.
pub fn short_course_launch_plan(dir: &Path, duration_s: f64, extra: &str) -> PathBuf {
    let root = workspace_root();
    let text = std::fs::read_to_string(root.join("processes/sim/scenarios/obstacle-course.toml"))
        .expect("the bundled obstacle course");
    let short = text.replace("duration_s = 32.0", &format!("duration_s = {duration_s:.1}"));
    assert_ne!(short, text, "the bundled scenario changed: fix short_course_launch_plan's edit");
    let scenario = dir.join("short-course.toml");
    std::fs::write(&scenario, short).expect("write the scenario");
    let plan = dir.join("launch.toml");
    std::fs::write(
        &plan,
        format!(
            "scenario = {:?}\nrobot_config = {:?}\nout_dir = {:?}\nextra_time_s = 1.5\nstart_delay_s = 2.0\n\
             status_period_ms = 500\n{extra}\n",
            scenario.display().to_string(),
            root.join("deploy/sim/robot-sim.toml").display().to_string(),
            dir.join("out").display().to_string(),
        ),
    )
    .expect("write the launch file");
    plan
}

/// The directory of the binaries built in the same profile as this test.
fn bin_dir() -> PathBuf {
    // <target>/<profile>/deps/<test-binary>
    let exe = std::env::current_exe().expect("current_exe");
    exe.parent().and_then(Path::parent).expect("target profile dir").to_path_buf()
}

/// Path of the workspace binary `name`, built in this test's profile. The
/// README's test command builds every binary first; a missing one is a
/// clear failure, not a silent skip.
pub fn bin(name: &str) -> PathBuf {
    let p = bin_dir().join(name);
    assert!(
        p.exists(),
        "binary {} is missing: run the README's test command (it builds all binaries first): \
         cargo build --release --workspace --bins && cargo test --release --workspace",
        p.display()
    );
    p
}

/// A child process killed and reaped when dropped, so a failing test leaves
/// nothing running.
pub struct ChildGuard {
    pub child: Child,
    pub name: String,
}

impl ChildGuard {
    pub fn spawn(name: &str, cmd: &mut Command) -> Self {
        let child = cmd.spawn().unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        Self { child, name: name.to_string() }
    }

    /// Spawns with stderr (where the processes log) going to the file `log`,
    /// for asserting on the logs and printing them when a test fails.
    pub fn spawn_logged(name: &str, cmd: &mut Command, log: &Path) -> Self {
        let file = std::fs::File::create(log).unwrap_or_else(|e| panic!("cannot create {}: {e}", log.display()));
        Self::spawn(name, cmd.stderr(file))
    }

    pub fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    /// Sends `sig` (e.g. libc SIGTERM = 15, SIGKILL = 9).
    pub fn signal(&self, sig: i32) {
        // SAFETY-free: kill(2) through the command line keeps this crate free of libc.
        let _ = Command::new("kill").arg(format!("-{sig}")).arg(self.pid().to_string()).status();
    }

    /// Waits up to `timeout` for the child to exit; returns its status.
    pub fn wait_timeout(&mut self, timeout: std::time::Duration) -> Option<std::process::ExitStatus> {
        let start = std::time::Instant::now();
        while start.elapsed() < timeout {
            if let Ok(Some(st)) = self.child.try_wait() {
                return Some(st);
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        None
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Everything `consumer` receives within `secs` (polled every 5 ms).
pub fn collect_for<T>(consumer: &tilt3d_common::ipc::Consumer<T>, secs: f64) -> Vec<T>
where
    T: std::fmt::Debug + iceoryx2::prelude::ZeroCopySend + Copy + 'static,
{
    let end = std::time::Instant::now() + std::time::Duration::from_secs_f64(secs);
    let mut out = Vec::new();
    while std::time::Instant::now() < end {
        consumer.drain(|s| out.push(*s)).expect("consumer drain");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    out
}

/// The text of a log written by [`ChildGuard::spawn_logged`] (empty when
/// there is none yet).
pub fn read_log(log: &Path) -> String {
    std::fs::read_to_string(log).unwrap_or_default()
}

/// The children of `ppid` as (pid, command name), from /proc.
pub fn children_of(ppid: u32) -> Vec<(u32, String)> {
    let mut out = Vec::new();
    let Ok(dir) = std::fs::read_dir("/proc") else { return out };
    for e in dir.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else { continue };
        // pid (comm) state ppid ...; comm may contain spaces: split at the last ')'.
        let Some(close) = stat.rfind(')') else { continue };
        let comm = stat[stat.find('(').map_or(0, |i| i + 1)..close].to_string();
        let ppid_of = stat[close + 1..].split_whitespace().nth(1).and_then(|s| s.parse::<u32>().ok());
        if ppid_of == Some(ppid) {
            out.push((pid, comm));
        }
    }
    out
}

/// The window of a map export whose cell (0, 0) is grid cell (m0, n0), as
/// the mapper would have cut it into a [`GridTile`] (Eq. 8's height steps,
/// −1 / unknown outside the export).
pub fn tile_from_export(export: &tilt3d_mapper::MapExport, m0: i64, n0: i64, height_step_m: f64) -> Box<GridTile> {
    use bytemuck::Zeroable;
    let mut tile = Box::new(GridTile::zeroed());
    for a in 0..TILE_CELLS {
        for b in 0..TILE_CELLS {
            let (m, n) = (m0 + a as i64, n0 + b as i64);
            let (ea, eb) = (m - export.meta.m0, n - export.meta.n0);
            let inside = ea >= 0 && eb >= 0 && (ea as usize) < export.rows && (eb as usize) < export.cols;
            let i = a * TILE_CELLS + b;
            tile.obstacle[i] = if inside { export.obstacle[ea as usize * export.cols + eb as usize] } else { -1 };
            tile.elevation_steps[i] = export
                .elevation_at(m, n)
                .map_or(ELEVATION_UNKNOWN, |z| tilt3d_mapper::grid::height_steps(f64::from(z), height_step_m));
        }
    }
    tile
}
