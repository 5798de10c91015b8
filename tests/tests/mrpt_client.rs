//! A third-party LMS2xx driver against the virtual LMS291: MRPT's
//! `CSickLaserSerial` (Debian `mrpt-apps`, tools `rawlog-grabber` and
//! `rawlog-edit`), written by nobody here, must initialise the device and
//! receive every scan the line can carry, intact.
//!
//! The device is started with its fixed test pattern (`TestPattern`: beam j
//! of scan s is 1000 + (7919·j + 104729·s) mod 6000 mm), so every range
//! MRPT reports can be checked against what the device was given, and the
//! scan numbers tell whether any scan went missing in between.
//!
//! `tests/run-all.sh` installs `mrpt-apps`; without it this test fails,
//! naming the package.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use tilt3d_sim_devices::lms291::TestPattern;
use tilt3d_tests::{ChildGuard, bin};

/// Continuous mode must last at least this long (the 20 s).
const STREAM_S: f64 = 22.0;
const BAUD: u32 = 38_400;
/// Bytes of a 361-value B0 telegram (cm).
const TELEGRAM_BYTES: f64 = 732.0;
/// A complete interlaced 0.5° scan is ready every two mirror revolutions.
const SCAN_PERIOD_S: f64 = 2.0 / 75.0;

fn tool(name: &str) -> PathBuf {
    let p = Path::new("/usr/bin").join(name);
    assert!(
        p.exists(),
        "{} is missing: install the Debian package mrpt-apps (tests/run-all.sh does, as root)",
        p.display()
    );
    p
}

/// The grabber's configuration, keys as MRPT 2.5.8's CSickLaserSerial reads them.
fn grabber_ini(dir: &Path, port: &Path) -> PathBuf {
    let ini = dir.join("lms291.ini");
    let text = format!(
        "[global]\n\
         rawlog_prefix = {prefix}\n\
         time_between_launches = 300\n\
         SF_max_time_span = 0.005\n\
         use_sensoryframes = 0\n\
         GRABBER_PERIOD_MS = 1000\n\
         rawlog_GZ_compress_level = 1\n\
         \n\
         [LASER1]\n\
         driver = CSickLaserSerial\n\
         ; at least the scans the line delivers per second (4.7 at 38 400 baud),\n\
         ; or the client itself leaves its receive buffer to overrun\n\
         process_rate = 75\n\
         sensorLabel = LASER1\n\
         pose_x = 0\npose_y = 0\npose_z = 0\npose_yaw = 0\npose_pitch = 0\npose_roll = 0\n\
         mm_mode = 0\n\
         COM_port_LIN = {port}\n\
         COM_baudRate = {BAUD}\n\
         nTries_connect = 1\n\
         FOV = 180\n\
         resolution = 50\n",
        prefix = dir.join("grab").display(),
        port = port.display(),
    );
    std::fs::write(&ini, text).expect("write the grabber's ini");
    ini
}

/// One exported scan: the timestamp, 361 ranges (m) and their validity flags.
struct Row {
    time_s: f64,
    ranges_m: Vec<f64>,
    valid: Vec<bool>,
}

fn read_export(path: &Path) -> Vec<Row> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .filter(|l| !l.starts_with('%') && !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|t| t.parse().expect("a number")).collect();
            assert_eq!(v.len(), 1 + 2 * 361, "one timestamp, 361 ranges, 361 flags per row");
            Row { time_s: v[0], ranges_m: v[1..362].to_vec(), valid: v[362..].iter().map(|&f| f != 0.0).collect() }
        })
        .collect()
}

/// The test-pattern scan number whose 361 ranges `row` carries, to the cm.
fn pattern_scan(row: &Row, from: u64) -> Option<u64> {
    let want = |s: u64, j: usize| (TestPattern::range_mm(s, j) / 10.0).round() / 100.0;
    (from..from + 100_000).find(|&s| (0..361).all(|j| (want(s, j) - row.ranges_m[j]).abs() < 0.0051))
}

#[test]
fn mrpt_rawlog_grabber_gets_every_scan_the_line_carries_intact() {
    let grabber = tool("rawlog-grabber");
    let edit = tool("rawlog-edit");
    let dir = tempfile::Builder::new().prefix("tilt3d-mrpt-").tempdir().expect("tempdir");
    let port = dir.path().join("lms291.tty");

    let sim_log = dir.path().join("sim.log");
    let mut sim = ChildGuard::spawn(
        "tilt3d-sim",
        Command::new(bin("tilt3d-sim"))
            .args(["lms291", "--link"])
            .arg(&port)
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&sim_log).expect("sim log")),
    );
    let t0 = Instant::now();
    while !port.exists() {
        assert!(t0.elapsed() < Duration::from_secs(10), "the virtual LMS291 did not appear");
        std::thread::sleep(Duration::from_millis(20));
    }

    // rawlog-grabber runs until a key arrives on stdin: keep stdin open
    // (a closed one ends it at once) and send the key after the run.
    let ini = grabber_ini(dir.path(), &port);
    let grab_log = dir.path().join("grabber.log");
    let mut g = ChildGuard::spawn(
        "rawlog-grabber",
        Command::new(&grabber)
            .arg(&ini)
            .current_dir(dir.path())
            .stdin(Stdio::piped())
            .stdout(std::fs::File::create(&grab_log).expect("grabber log"))
            .stderr(Stdio::inherit()),
    );
    // Initialisation takes ~3 s (MRPT first probes at 38 400 while the device
    // is at 9 600), more on a loaded machine: the run is timed from the
    // device's switch to continuous mode, which it logs.
    let t0 = Instant::now();
    while !std::fs::read_to_string(&sim_log).unwrap_or_default().contains("continuous mode") {
        assert!(t0.elapsed() < Duration::from_secs(60), "MRPT never switched the device to continuous mode");
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_secs_f64(STREAM_S + 1.0));
    let _ = g.child.stdin.take().expect("stdin").write_all(b"x\n");
    // MRPT 2.5.8 may crash in its destructor after the rawlog is closed; the
    // rawlog, not its exit code, is what is judged.
    if g.wait_timeout(Duration::from_secs(20)).is_none() {
        g.signal(9);
    }
    sim.signal(2);
    let out = sim.child.wait_with_output_timeout();
    let grab_text = std::fs::read_to_string(&grab_log).unwrap_or_default();

    // Export the rawlog's scans (rawlog-edit joins a directory and a name
    // without '/': run it in the rawlog's own directory with a bare name).
    let rawlog = std::fs::read_dir(dir.path())
        .expect("read dir")
        .filter_map(Result::ok)
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|x| x == "rawlog"))
        .unwrap_or_else(|| panic!("rawlog-grabber wrote no rawlog; its output:\n{grab_text}"));
    let st = Command::new(&edit)
        .args(["--export-2d-scans-txt", "-i"])
        .arg(rawlog.file_name().expect("name"))
        .current_dir(dir.path())
        .output()
        .expect("run rawlog-edit");
    assert!(st.status.success(), "rawlog-edit failed: {}", String::from_utf8_lossy(&st.stderr));
    let export = std::fs::read_dir(dir.path())
        .expect("read dir")
        .filter_map(Result::ok)
        .map(|e| e.path())
        .find(|p| p.to_string_lossy().ends_with("_LASER1.txt"))
        .expect("rawlog-edit wrote the LASER1 scans");
    let rows = read_export(&export);

    // The device's own account: nothing lost on the line.
    let stats = out.lines().find(|l| l.starts_with("virtual LMS291:")).unwrap_or_else(|| {
        panic!(
            "the simulator printed no device stats; its log:\n{}",
            std::fs::read_to_string(&sim_log).unwrap_or_default()
        )
    });
    let overrun =
        number_before(stats, " lost to host overruns").unwrap_or_else(|| panic!("no overrun count in {stats:?}"));
    assert_eq!(overrun, 0, "bytes lost on the line: {stats}");

    assert!(rows.len() >= 2, "MRPT received {} scans; grabber output:\n{grab_text}", rows.len());
    // Every scan whole and equal to what the device measured, in order.
    let mut last: Option<u64> = None;
    let mut numbers = Vec::new();
    for (i, r) in rows.iter().enumerate() {
        assert!(r.valid.iter().all(|&v| v), "scan {i}: MRPT flags ranges invalid");
        let s = pattern_scan(r, last.map_or(0, |l| l + 1))
            .unwrap_or_else(|| panic!("scan {i}: its 361 ranges match no scan the device measured"));
        numbers.push(s);
        last = Some(s);
    }
    // The line carries one 732-byte telegram per ceil(190.6 ms / 26.7 ms)
    // mirror periods (the next complete scan after the line is free).
    let telegram_s = TELEGRAM_BYTES * 10.0 / f64::from(BAUD);
    let slot_s = (telegram_s / SCAN_PERIOD_S).ceil() * SCAN_PERIOD_S;
    let span_s = rows.last().expect("rows").time_s - rows[0].time_s;
    let allowed = (span_s / slot_s).floor() + 1.0;
    eprintln!(
        "MRPT: {} scans over {span_s:.1} s (line allows {allowed}), device scan numbers {}..{}; {stats}",
        rows.len(),
        numbers[0],
        numbers[numbers.len() - 1]
    );
    assert!(span_s >= 20.0, "continuous mode lasted only {span_s:.1} s");
    assert!(
        rows.len() as f64 >= 0.95 * allowed,
        "MRPT received {} scans where the line allows {allowed} in {span_s:.1} s",
        rows.len()
    );
}

/// The number written just before `marker` in `text`.
fn number_before(text: &str, marker: &str) -> Option<u64> {
    let head = &text[..text.find(marker)?];
    head.rsplit(|c: char| !c.is_ascii_digit()).next()?.parse().ok()
}

trait WaitOutput {
    fn wait_with_output_timeout(&mut self) -> String;
}

impl WaitOutput for std::process::Child {
    /// Waits (≤ 10 s) for the simulator to exit after SIGINT and returns its stdout.
    fn wait_with_output_timeout(&mut self) -> String {
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(10) {
            if let Ok(Some(_)) = self.try_wait() {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let mut s = String::new();
        if let Some(mut o) = self.stdout.take() {
            let _ = std::io::Read::read_to_string(&mut o, &mut s);
        }
        s
    }
}
