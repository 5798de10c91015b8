//! Starts child processes, prefixes their logs, restarts those that die
//! with exponential backoff, and stops them in order.

use std::ffi::OsString;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::plan::RestartPolicy;

/// One process the supervisor runs.
#[derive(Debug, Clone)]
pub struct ProcessSpec {
    /// Log prefix and key, e.g. `scanner`.
    pub name: String,
    pub program: PathBuf,
    pub args: Vec<OsString>,
    /// Restart when it exits while the group is running.
    pub restart: bool,
}

/// Delay before the next restart: doubles per consecutive death, starts over
/// after a healthy run.
pub fn next_backoff(previous: Option<Duration>, uptime: Duration, policy: &RestartPolicy) -> Duration {
    let min = Duration::from_millis(policy.min_backoff_ms);
    let max = Duration::from_millis(policy.max_backoff_ms);
    if uptime.as_secs_f64() >= policy.healthy_after_s {
        return min;
    }
    match previous {
        None => min,
        Some(p) => (p * 2).clamp(min, max),
    }
}

/// Something that happened to a child.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SupervisorEvent {
    Started { name: String, pid: u32 },
    Exited { name: String, status: String, restart_in_ms: Option<u64> },
    StartFailed { name: String, error: String },
}

struct Supervised {
    spec: ProcessSpec,
    child: Option<Child>,
    started_at: Instant,
    backoff: Option<Duration>,
    restart_at: Option<Instant>,
    restarts: u32,
}

/// The running group of children.
pub struct Supervisor {
    procs: Vec<Supervised>,
    policy: RestartPolicy,
    log_dir: PathBuf,
    console: Arc<Mutex<()>>,
    running: bool,
}

fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("killed by signal {s}"),
        _ => "unknown status".to_string(),
    }
}

impl Supervisor {
    pub fn new(policy: RestartPolicy, log_dir: &Path) -> Self {
        Self {
            procs: Vec::new(),
            policy,
            log_dir: log_dir.to_path_buf(),
            console: Arc::new(Mutex::new(())),
            running: true,
        }
    }

    /// Adds and starts a process.
    pub fn add(&mut self, spec: ProcessSpec) -> SupervisorEvent {
        self.procs.push(Supervised {
            spec,
            child: None,
            started_at: Instant::now(),
            backoff: None,
            restart_at: None,
            restarts: 0,
        });
        let i = self.procs.len() - 1;
        self.start(i)
    }

    fn start(&mut self, i: usize) -> SupervisorEvent {
        let log_dir = self.log_dir.clone();
        let console = self.console.clone();
        let p = &mut self.procs[i];
        let name = p.spec.name.clone();
        let mut cmd = Command::new(&p.spec.program);
        cmd.args(&p.spec.args).stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped());
        // An error exit of a child is one line in the log, not a backtrace.
        if std::env::var_os("RUST_LIB_BACKTRACE").is_none() {
            cmd.env("RUST_LIB_BACKTRACE", "0");
        }
        match cmd.spawn() {
            Ok(mut child) => {
                let pid = child.id();
                let log_path = log_dir.join(format!("{name}.log"));
                let log = std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(&log_path)
                    .ok()
                    .map(|f| Arc::new(Mutex::new(f)));
                if let Some(out) = child.stdout.take() {
                    forward_lines(&name, out, console.clone(), log.clone());
                }
                if let Some(err) = child.stderr.take() {
                    forward_lines(&name, err, console, log);
                }
                p.child = Some(child);
                p.started_at = Instant::now();
                p.restart_at = None;
                SupervisorEvent::Started { name, pid }
            }
            Err(e) => {
                let delay = next_backoff(p.backoff, Duration::ZERO, &self.policy);
                p.backoff = Some(delay);
                p.restart_at = Some(Instant::now() + delay);
                SupervisorEvent::StartFailed { name, error: format!("{}: {e}", p.spec.program.display()) }
            }
        }
    }

    /// Reaps exited children, schedules and performs restarts. Call
    /// periodically (the launcher does, on its status tick).
    pub fn poll(&mut self) -> Vec<SupervisorEvent> {
        let mut events = Vec::new();
        for i in 0..self.procs.len() {
            let policy = self.policy;
            let running = self.running;
            let p = &mut self.procs[i];
            if let Some(child) = p.child.as_mut()
                && let Ok(Some(status)) = child.try_wait()
            {
                p.child = None;
                let restart_in = if running && p.spec.restart {
                    let delay = next_backoff(p.backoff, p.started_at.elapsed(), &policy);
                    p.backoff = Some(delay);
                    p.restart_at = Some(Instant::now() + delay);
                    Some(delay.as_millis() as u64)
                } else {
                    None
                };
                events.push(SupervisorEvent::Exited {
                    name: p.spec.name.clone(),
                    status: describe(status),
                    restart_in_ms: restart_in,
                });
            }
            if running
                && p.child.is_none()
                && let Some(at) = p.restart_at
                && Instant::now() >= at
            {
                p.restarts += 1;
                events.push(self.start(i));
            }
        }
        events
    }

    /// The pid of a running child.
    pub fn pid(&self, name: &str) -> Option<u32> {
        self.procs.iter().find(|p| p.spec.name == name).and_then(|p| p.child.as_ref()).map(Child::id)
    }

    /// How often each process was restarted.
    pub fn restarts(&self) -> Vec<(String, u32)> {
        self.procs.iter().map(|p| (p.spec.name.clone(), p.restarts)).collect()
    }

    /// True if `name` is running now.
    pub fn is_running(&self, name: &str) -> bool {
        self.pid(name).is_some()
    }

    /// Stops the processes in `order` (others after), each with SIGTERM and
    /// up to `grace` to exit before SIGKILL. No restarts from here on.
    pub fn shutdown(&mut self, order: &[&str], grace: Duration) -> Vec<SupervisorEvent> {
        self.running = false;
        let mut events = Vec::new();
        let mut idx: Vec<usize> =
            order.iter().filter_map(|n| self.procs.iter().position(|p| p.spec.name == *n)).collect();
        for i in 0..self.procs.len() {
            if !idx.contains(&i) {
                idx.push(i);
            }
        }
        for i in idx {
            let p = &mut self.procs[i];
            let Some(mut child) = p.child.take() else { continue };
            // SAFETY: kill(2) on our own child's pid.
            unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
            let start = Instant::now();
            let status = loop {
                match child.try_wait() {
                    Ok(Some(st)) => break Some(st),
                    Ok(None) if start.elapsed() < grace => std::thread::sleep(Duration::from_millis(20)),
                    _ => break None,
                }
            };
            let status = match status {
                Some(st) => describe(st),
                None => {
                    let _ = child.kill();
                    let _ = child.wait();
                    format!("did not stop within {} ms: killed", grace.as_millis())
                }
            };
            events.push(SupervisorEvent::Exited { name: p.spec.name.clone(), status, restart_in_ms: None });
        }
        events
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        for p in &mut self.procs {
            if let Some(mut c) = p.child.take() {
                let _ = c.kill();
                let _ = c.wait();
            }
        }
    }
}

/// Copies a child's output line by line to our stderr with a `[name]`
/// prefix and to its log file.
fn forward_lines(
    name: &str,
    stream: impl std::io::Read + Send + 'static,
    console: Arc<Mutex<()>>,
    log: Option<Arc<Mutex<std::fs::File>>>,
) {
    let prefix = format!("[{name:>9}] ");
    std::thread::spawn(move || {
        let reader = BufReader::new(stream);
        for line in reader.lines() {
            let Ok(line) = line else { break };
            if let Some(log) = &log
                && let Ok(mut f) = log.lock()
            {
                let _ = writeln!(f, "{line}");
            }
            let _guard = console.lock();
            let mut err = std::io::stderr().lock();
            let _ = writeln!(err, "\r\x1b[2K{prefix}{line}");
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    fn policy() -> RestartPolicy {
        RestartPolicy { min_backoff_ms: 100, max_backoff_ms: 1000, healthy_after_s: 5.0 }
    }

    #[test]
    fn backoff_doubles_and_caps() {
        let p = policy();
        let short = Duration::from_millis(50);
        let b1 = next_backoff(None, short, &p);
        let b2 = next_backoff(Some(b1), short, &p);
        let b3 = next_backoff(Some(b2), short, &p);
        assert_eq!((b1.as_millis(), b2.as_millis(), b3.as_millis()), (100, 200, 400));
        let mut b = b3;
        for _ in 0..10 {
            b = next_backoff(Some(b), short, &p);
        }
        assert_eq!(b.as_millis(), 1000);
    }

    #[test]
    fn backoff_resets_after_a_healthy_run() {
        let p = policy();
        assert_eq!(next_backoff(Some(Duration::from_millis(800)), Duration::from_secs(6), &p).as_millis(), 100);
    }

    #[test]
    fn a_dying_child_is_restarted_and_shutdown_stops_it() {
        let d = tempfile::tempdir().unwrap();
        let mut s =
            Supervisor::new(RestartPolicy { min_backoff_ms: 50, max_backoff_ms: 100, healthy_after_s: 60.0 }, d.path());
        let ev = s.add(ProcessSpec {
            name: "short".into(),
            program: "/bin/sh".into(),
            args: vec!["-c".into(), "echo hello; exit 3".into()],
            restart: true,
        });
        assert!(matches!(ev, SupervisorEvent::Started { .. }));
        let start = Instant::now();
        let mut exits = 0;
        let mut starts = 0;
        while start.elapsed() < Duration::from_secs(5) && starts < 2 {
            for e in s.poll() {
                match e {
                    SupervisorEvent::Exited { status, restart_in_ms, .. } => {
                        assert_eq!(status, "exit code 3");
                        assert!(restart_in_ms.is_some());
                        exits += 1;
                    }
                    SupervisorEvent::Started { .. } => starts += 1,
                    SupervisorEvent::StartFailed { error, .. } => panic!("{error}"),
                }
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        assert!(exits >= 2 && starts >= 2, "exits {exits} starts {starts}");
        s.shutdown(&[], Duration::from_millis(500));
        let log = std::fs::read_to_string(d.path().join("short.log")).unwrap();
        assert!(log.contains("hello"));
    }

    #[test]
    fn shutdown_escalates_to_sigkill() {
        let d = tempfile::tempdir().unwrap();
        let mut s = Supervisor::new(RestartPolicy::default(), d.path());
        s.add(ProcessSpec {
            name: "stubborn".into(),
            program: "/bin/sh".into(),
            args: vec!["-c".into(), "trap '' TERM; sleep 30".into()],
            restart: true,
        });
        std::thread::sleep(Duration::from_millis(100));
        let ev = s.shutdown(&["stubborn"], Duration::from_millis(200));
        assert!(matches!(&ev[0], SupervisorEvent::Exited { status, .. } if status.contains("killed")), "{ev:?}");
        assert!(!s.is_running("stubborn"));
    }
}
