//! The operating-system side of a latency run: the CPU hog, the processes
//! of the launched group and their scheduling.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use serde::Serialize;
use tilt3d_config::RealtimePolicy;

/// `comm` and parent pid of a /proc/<pid>/stat line. `comm` may contain
/// spaces and parentheses, so it ends at the *last* `)`.
pub fn parse_stat(text: &str) -> Option<(String, u32)> {
    let open = text.find('(')?;
    let close = text.rfind(')')?;
    let comm = text.get(open + 1..close)?.to_string();
    let mut rest = text.get(close + 1..)?.split_whitespace();
    let _state = rest.next()?;
    let ppid = rest.next()?.parse().ok()?;
    Some((comm, ppid))
}

/// User + system CPU time of a /proc/<pid>/stat line, in clock ticks
/// (fields 14 and 15 of proc(5), counted after the `)` that ends `comm`).
pub fn parse_cpu_ticks(text: &str) -> Option<u64> {
    let close = text.rfind(')')?;
    let mut rest = text.get(close + 1..)?.split_whitespace().skip(11);
    let utime: u64 = rest.next()?.parse().ok()?;
    let stime: u64 = rest.next()?.parse().ok()?;
    Some(utime + stime)
}

/// CPU time `pid` has used so far (all its threads), ns.
pub fn cpu_time_ns(pid: u32) -> Option<u64> {
    let ticks = parse_cpu_ticks(&std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?)?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    (hz > 0).then(|| ticks * 1_000_000_000 / hz as u64)
}

/// CPU use of one process over the measurement.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CpuUse {
    pub name: String,
    pub pid: u32,
    /// CPU time over wall time, in % of one core.
    pub percent_of_one_core: f64,
}

/// CPU times of the children of `parent` at one instant: (pid, name, ns).
pub fn cpu_snapshot(parent: u32) -> Vec<(u32, String, u64)> {
    children_of(parent).into_iter().filter_map(|(pid, name)| Some((pid, name.clone(), cpu_time_ns(pid)?))).collect()
}

/// Per-process CPU use between two snapshots `wall_ns` apart; a process
/// not in both (restarted) is left out.
pub fn cpu_use(before: &[(u32, String, u64)], after: &[(u32, String, u64)], wall_ns: u64) -> Vec<CpuUse> {
    after
        .iter()
        .filter_map(|(pid, name, t1)| {
            let (_, _, t0) = before.iter().find(|(p, n, _)| p == pid && n == name)?;
            Some(CpuUse {
                name: name.clone(),
                pid: *pid,
                percent_of_one_core: t1.saturating_sub(*t0) as f64 / wall_ns.max(1) as f64 * 100.0,
            })
        })
        .collect()
}

/// The machine's steal time so far, clock ticks: field 8 of the aggregate
/// `cpu` line of /proc/stat (proc(5)): time a virtual CPU was ready to run
/// while the hypervisor ran something else.
pub fn parse_steal_ticks(proc_stat: &str) -> Option<u64> {
    let line = proc_stat.lines().next()?;
    let mut fields = line.split_whitespace();
    (fields.next()? == "cpu").then_some(())?;
    fields.nth(7)?.parse().ok()
}

fn clock_ticks_per_s() -> Option<u64> {
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    (hz > 0).then_some(hz as u64)
}

/// Steal time of the run's virtual CPUs, sampled on the bench's 250 ms tick,
/// to tell a missed deadline that the hypervisor caused from one the group
/// did. Samples are kept in a buffer allocated up front.
pub struct StealLog {
    /// (CLOCK_MONOTONIC ns, steal ns summed over all CPUs).
    samples: Vec<(u64, u64)>,
    hz: u64,
}

/// What the steal log says about a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StealSummary {
    /// Steal over the measurement, summed over the CPUs, ms.
    pub total_ms: f64,
    /// Of all the CPUs' time over the measurement, %.
    pub percent_of_cpu_time: f64,
    /// Largest steal within one second of the measurement, ms.
    pub max_in_1s_ms: f64,
    /// Median steal within one second, ms.
    pub median_in_1s_ms: f64,
    /// Seconds of the measurement with any steal at all, % (what a missed
    /// deadline's second is to be compared with).
    pub seconds_with_steal_percent: f64,
    /// Per missed deadline: steal in the second up to its detection, ms.
    pub in_1s_before_each_miss_ms: Vec<f64>,
    /// Tail samples (scan i+1 received → tile published over 1 ms) the
    /// bench recorded, and those of them with at least their own latency
    /// of steal in the second up to them: the host's share of the tail, by
    /// the rule the missed deadlines are named with.
    pub tail_samples: usize,
    pub tail_samples_with_steal: usize,
    /// Steal in each whole second of the measurement, in order, ms (to set
    /// the `mapper_tile_tail` against).
    pub per_second_ms: Vec<f64>,
}

impl StealLog {
    /// A log for up to `seconds` of 250 ms samples; `None` when /proc/stat
    /// has no steal field (not Linux, or too old a kernel).
    pub fn new(seconds: f64) -> Option<Self> {
        let hz = clock_ticks_per_s()?;
        parse_steal_ticks(&std::fs::read_to_string("/proc/stat").ok()?)?;
        let capacity = (seconds.max(1.0) * 4.0) as usize + 64;
        Some(Self { samples: Vec::with_capacity(capacity), hz })
    }

    /// Takes a sample now (dropped once the buffer is full).
    pub fn sample(&mut self, now_ns: u64) {
        if self.samples.len() == self.samples.capacity() {
            return;
        }
        if let Some(t) = std::fs::read_to_string("/proc/stat").ok().as_deref().and_then(parse_steal_ticks) {
            self.samples.push((now_ns, t * 1_000_000_000 / self.hz));
        }
    }

    /// Steal between the last sample at or before `from_ns` and the first at
    /// or after `to_ns`, ns; `None` when the samples do not cover the span.
    fn steal_ns(&self, from_ns: u64, to_ns: u64) -> Option<u64> {
        let a = self.samples.iter().rev().find(|(t, _)| *t <= from_ns)?;
        let b = self.samples.iter().find(|(t, _)| *t >= to_ns)?;
        Some(b.1.saturating_sub(a.1))
    }

    /// The summary over [`from_ns`, `to_ns`] on `cpus` CPUs, with the steal
    /// before each of `miss_times_ns` and how much of the `tail` (stamp,
    /// latency ns) had as much steal in the second up to it.
    pub fn summary(
        &self,
        from_ns: u64,
        to_ns: u64,
        cpus: usize,
        miss_times_ns: &[u64],
        tail: &[(u64, u64)],
    ) -> StealSummary {
        const S: u64 = 1_000_000_000;
        let ms = |ns: u64| ns as f64 / 1e6;
        let total = self.steal_ns(from_ns, to_ns).unwrap_or(0);
        let in_order: Vec<u64> =
            (from_ns..=to_ns.saturating_sub(S)).step_by(S as usize).filter_map(|t| self.steal_ns(t, t + S)).collect();
        let mut per_s = in_order.clone();
        per_s.sort_unstable();
        StealSummary {
            total_ms: ms(total),
            percent_of_cpu_time: total as f64 / (to_ns.saturating_sub(from_ns).max(1) as f64 * cpus.max(1) as f64)
                * 100.0,
            max_in_1s_ms: per_s.last().map_or(0.0, |&v| ms(v)),
            median_in_1s_ms: per_s.get(per_s.len() / 2).map_or(0.0, |&v| ms(v)),
            seconds_with_steal_percent: per_s.iter().filter(|&&v| v > 0).count() as f64 / per_s.len().max(1) as f64
                * 100.0,
            in_1s_before_each_miss_ms: miss_times_ns
                .iter()
                .map(|&t| self.steal_ns(t.saturating_sub(S), t).map_or(f64::NAN, ms))
                .collect(),
            tail_samples: tail.len(),
            tail_samples_with_steal: tail
                .iter()
                .filter(|&&(t, latency)| self.steal_ns(t.saturating_sub(S), t).is_some_and(|st| st >= latency))
                .count(),
            per_second_ms: in_order.iter().map(|&v| ms(v)).collect(),
        }
    }
}

/// The program name of a /proc/<pid>/cmdline (NUL-separated argv): the file
/// name of argv[0]. `comm` is cut at 15 bytes ("tilt3d-turntabl"), this is not.
pub fn program_name(cmdline: &[u8]) -> Option<String> {
    let argv0 = cmdline.split(|&b| b == 0).next().filter(|a| !a.is_empty())?;
    let argv0 = std::str::from_utf8(argv0).ok()?;
    Path::new(argv0).file_name().and_then(|n| n.to_str()).map(str::to_string)
}

/// The children of `parent` as (pid, program name).
pub fn children_of(parent: u32) -> Vec<(u32, String)> {
    let mut out = Vec::new();
    let Ok(dir) = std::fs::read_dir("/proc") else { return out };
    for entry in dir.flatten() {
        let Some(pid) = entry.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else { continue };
        if let Some((comm, ppid)) =
            std::fs::read_to_string(entry.path().join("stat")).ok().as_deref().and_then(parse_stat)
            && ppid == parent
        {
            let name =
                std::fs::read(entry.path().join("cmdline")).ok().as_deref().and_then(program_name).unwrap_or(comm);
            out.push((pid, name));
        }
    }
    out.sort();
    out
}

/// The thread ids of `pid`.
fn threads_of(pid: u32) -> Vec<u32> {
    std::fs::read_dir(format!("/proc/{pid}/task"))
        .map(|d| d.flatten().filter_map(|e| e.file_name().to_str().and_then(|s| s.parse().ok())).collect())
        .unwrap_or_default()
}

/// How a process is scheduled.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ProcessScheduling {
    pub name: String,
    pub pid: u32,
    /// `SCHED_OTHER`, `SCHED_FIFO`, `SCHED_RR`, `SCHED_BATCH`, `SCHED_IDLE` or the number.
    pub policy: String,
    pub priority: i32,
    pub cpus: Vec<usize>,
    /// Who set SCHED_FIFO / the affinity: "process" ([realtime] in its
    /// config), "bench" (from outside, as systemd does), or "" (nobody).
    pub set_by: &'static str,
}

pub fn policy_name(policy: i32) -> String {
    match policy {
        libc::SCHED_OTHER => "SCHED_OTHER".into(),
        libc::SCHED_FIFO => "SCHED_FIFO".into(),
        libc::SCHED_RR => "SCHED_RR".into(),
        libc::SCHED_BATCH => "SCHED_BATCH".into(),
        libc::SCHED_IDLE => "SCHED_IDLE".into(),
        other => other.to_string(),
    }
}

/// Reads the scheduling of `pid` (its main thread).
pub fn scheduling_of(pid: u32, name: &str) -> Option<ProcessScheduling> {
    let p = pid as libc::pid_t;
    // SAFETY: plain syscalls on a pid; the out-parameters are valid and sized.
    unsafe {
        let policy = libc::sched_getscheduler(p);
        if policy < 0 {
            return None;
        }
        let mut param: libc::sched_param = std::mem::zeroed();
        libc::sched_getparam(p, &mut param);
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        let mut cpus = Vec::new();
        if libc::sched_getaffinity(p, std::mem::size_of::<libc::cpu_set_t>(), &mut set) == 0 {
            for c in 0..libc::CPU_SETSIZE as usize {
                if libc::CPU_ISSET(c, &set) {
                    cpus.push(c);
                }
            }
        }
        Some(ProcessScheduling {
            name: name.to_string(),
            pid,
            policy: policy_name(policy),
            priority: param.sched_priority,
            cpus,
            set_by: "",
        })
    }
}

/// Sets `policy` at `priority` and, when given, the CPUs on every thread of
/// `pid`, from outside, the way systemd's `CPUSchedulingPolicy=` and
/// `CPUAffinity=` do for a deployed unit.
pub fn set_realtime(pid: u32, policy: RealtimePolicy, priority: i32, cpus: Option<&[usize]>) -> Result<()> {
    let (policy_code, policy_name) = (tilt3d_common::realtime::sched_policy(policy), policy.sched_name());
    for tid in threads_of(pid) {
        let t = tid as libc::pid_t;
        // SAFETY: plain syscalls on a thread id with valid parameters.
        unsafe {
            if let Some(cpus) = cpus.filter(|c| !c.is_empty()) {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                for &c in cpus {
                    libc::CPU_SET(c, &mut set);
                }
                if libc::sched_setaffinity(t, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
                    bail!("sched_setaffinity({tid}, {cpus:?}): {}", std::io::Error::last_os_error());
                }
            }
            let param = libc::sched_param { sched_priority: priority };
            if libc::sched_setscheduler(t, policy_code, &param) != 0 {
                bail!("sched_setscheduler({tid}, {policy_name} {priority}): {}", std::io::Error::last_os_error());
            }
        }
    }
    Ok(())
}

/// `name` on PATH.
pub fn find_on_path(name: &str) -> Option<PathBuf> {
    std::env::var_os("PATH")
        .map(|p| std::env::split_paths(&p).map(|d| d.join(name)).find(|c| c.is_file()))
        .unwrap_or(None)
}

fn apt_get(args: &[&str]) -> bool {
    tracing::info!("running apt-get {}", args.join(" "));
    Command::new("apt-get")
        .args(args)
        .env("DEBIAN_FRONTEND", "noninteractive")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false)
}

/// stress-ng, installed with apt-get when missing (as root).
pub fn ensure_stress_ng() -> Result<PathBuf> {
    if let Some(p) = find_on_path("stress-ng") {
        return Ok(p);
    }
    // SAFETY: geteuid has no preconditions.
    let root = unsafe { libc::geteuid() } == 0;
    if root {
        tracing::warn!("stress-ng is not installed: installing it with apt-get");
        if !apt_get(&["install", "-y", "-q", "stress-ng"]) {
            let _ = apt_get(&["update", "-q"]);
            let _ = apt_get(&["install", "-y", "-q", "stress-ng"]);
        }
        if let Some(p) = find_on_path("stress-ng") {
            return Ok(p);
        }
    }
    bail!(
        "the hog and rt modes load both cores with stress-ng, which is not installed{}. \
         Install it (apt-get install stress-ng) or run --mode idle",
        if root {
            " and `apt-get install -y stress-ng` failed"
        } else {
            " (and this is not root, so the bench cannot install it)"
        }
    )
}

/// The CPU hog: `stress-ng --cpu <n>` at normal priority, ended by its own
/// `--timeout` even if the bench dies.
pub struct Hog {
    child: Child,
    pub command: String,
}

impl Hog {
    pub fn start(stress_ng: &Path, cpus: usize, timeout: Duration) -> Result<Self> {
        let args = [
            "--cpu".to_string(),
            cpus.to_string(),
            "--timeout".into(),
            format!("{}s", timeout.as_secs().max(1)),
            "--quiet".into(),
        ];
        let child = Command::new(stress_ng)
            .args(&args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .spawn()
            .with_context(|| format!("starting {}", stress_ng.display()))?;
        Ok(Self { child, command: format!("stress-ng {}", args.join(" ")) })
    }

    /// Whether it still runs.
    pub fn running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// SIGTERM (stress-ng stops its workers), then SIGKILL after 5 s.
    pub fn stop(mut self) {
        stop_child(&mut self.child, libc::SIGTERM, Duration::from_secs(5));
    }
}

/// Sends `signal` to our child, waits up to `grace`, then kills it. Returns
/// whether it exited within the grace period.
pub fn stop_child(child: &mut Child, signal: i32, grace: Duration) -> bool {
    if let Ok(Some(_)) = child.try_wait() {
        return true;
    }
    // SAFETY: kill on the pid of a child we spawned and have not reaped.
    unsafe { libc::kill(child.id() as libc::pid_t, signal) };
    let start = Instant::now();
    while start.elapsed() < grace {
        if let Ok(Some(_)) = child.try_wait() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
    false
}

#[cfg(test)]
mod tests {
    #[test]
    fn steal_is_field_8_of_the_cpu_line() {
        let stat = "cpu  4705 356 584 3699176 23 23 0 1234 0 0\ncpu0 2000 100 200 1800000 10 10 0 600 0 0\n";
        assert_eq!(parse_steal_ticks(stat), Some(1234));
        assert_eq!(parse_steal_ticks("cpu0 1 2 3 4 5 6 7 8\n"), None, "not the aggregate line");
        assert_eq!(parse_steal_ticks("cpu  1 2 3 4 5 6 7\n"), None, "no steal field");
        assert!(parse_steal_ticks(&std::fs::read_to_string("/proc/stat").unwrap()).is_some());
    }

    #[test]
    fn steal_summary_windows_and_misses() {
        let s = 1_000_000_000u64;
        // 10 s at 4 samples/s; 50 ms of steal between 5.0 and 5.25 s only.
        let samples = (0..=40u64).map(|k| (k * s / 4, if k >= 21 { 50_000_000 } else { 0 })).collect();
        let log = StealLog { samples, hz: 100 };
        // Tail samples: 3 ms at 5.5 s (50 ms of steal in the second up to
        // it), 3 ms at 8 s (none), 60 ms at 5.9 s (more than the steal).
        let tail = [(5 * s + s / 2, 3_000_000), (8 * s, 3_000_000), (5 * s + 9 * s / 10, 60_000_000)];
        let sum = log.summary(0, 10 * s, 2, &[5 * s + s / 2, 8 * s], &tail);
        assert_eq!((sum.tail_samples, sum.tail_samples_with_steal), (3, 1));
        assert_eq!(sum.total_ms, 50.0);
        assert!((sum.percent_of_cpu_time - 0.25).abs() < 1e-9, "{}", sum.percent_of_cpu_time);
        assert_eq!((sum.max_in_1s_ms, sum.median_in_1s_ms), (50.0, 0.0));
        // 10 whole seconds in [0, 10 s]: [5 s, 6 s] is the one with steal.
        assert!((sum.seconds_with_steal_percent - 10.0).abs() < 1e-9, "{}", sum.seconds_with_steal_percent);
        assert_eq!(sum.in_1s_before_each_miss_ms, vec![50.0, 0.0]);
        assert_eq!(sum.per_second_ms.len(), 10);
        assert_eq!(sum.per_second_ms[5], 50.0);
        assert_eq!(sum.per_second_ms.iter().sum::<f64>(), 50.0);
    }

    use super::*;

    #[test]
    fn stat_lines_with_awkward_names() {
        assert_eq!(parse_stat("1234 (tilt3d-scanner) S 1200 1234 1200 0 -1"), Some(("tilt3d-scanner".into(), 1200)));
        assert_eq!(parse_stat("77 (a) b (c)) R 5 77 77"), Some(("a) b (c)".into(), 5)));
        assert_eq!(parse_stat("garbage"), None);
        assert_eq!(parse_stat("1 (x) S notanumber"), None);
    }

    #[test]
    fn cpu_ticks_are_fields_14_and_15() {
        // proc(5): pid (comm) state ppid pgrp session tty tpgid flags minflt
        // cminflt majflt cmajflt utime stime ...
        let line = "42 (tilt3d (x) y) S 1 42 42 0 -1 4194560 100 0 0 0 250 17 0 0 20 0 4 0";
        assert_eq!(parse_cpu_ticks(line), Some(267));
        assert_eq!(parse_cpu_ticks("42 (short) S 1"), None);
        let before = vec![(7, "tilt3d-mapper".to_string(), 1_000_000_000), (8, "tilt3d-pose".to_string(), 0)];
        let after = vec![(7, "tilt3d-mapper".to_string(), 1_500_000_000), (9, "tilt3d-pose".to_string(), 10)];
        let used = cpu_use(&before, &after, 10_000_000_000);
        assert_eq!(used.len(), 1, "the restarted pose process is left out");
        assert!((used[0].percent_of_one_core - 5.0).abs() < 1e-9);
    }

    #[test]
    fn this_process_uses_cpu_time() {
        let t0 = cpu_time_ns(std::process::id()).unwrap();
        let mut x = 0u64;
        let until = Instant::now() + Duration::from_millis(60);
        while Instant::now() < until {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
        }
        std::hint::black_box(x);
        assert!(cpu_time_ns(std::process::id()).unwrap() > t0);
    }

    #[test]
    fn program_name_from_cmdline() {
        assert_eq!(
            program_name(b"/work/target/release/tilt3d-turntable\0--config\0/r/robot.toml\0").as_deref(),
            Some("tilt3d-turntable")
        );
        assert_eq!(program_name(b"stress-ng\0--cpu\0").as_deref(), Some("stress-ng"));
        assert_eq!(program_name(b""), None);
        assert_eq!(program_name(b"\0x"), None);
    }

    #[test]
    fn this_process_is_found_and_read() {
        let me = std::process::id();
        let stat = std::fs::read_to_string(format!("/proc/{me}/stat")).unwrap();
        let (_, ppid) = parse_stat(&stat).unwrap();
        assert!(children_of(ppid).iter().any(|(p, _)| *p == me));
        let s = scheduling_of(me, "me").unwrap();
        assert_eq!(s.pid, me);
        assert!(!s.cpus.is_empty());
        assert!(s.policy.starts_with("SCHED_"), "{}", s.policy);
    }

    #[test]
    fn policy_names() {
        assert_eq!(policy_name(libc::SCHED_FIFO), "SCHED_FIFO");
        assert_eq!(policy_name(99), "99");
    }
}
