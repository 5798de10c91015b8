//! Real-time settings (`[realtime]` in the robot config, on by default): CPU
//! affinity, SCHED_FIFO (or SCHED_RR) and locked memory. Not having the permission is one
//! warning, not a failure: the process runs at SCHED_OTHER, just without the
//! guarantee.

use tilt3d_config::{RealtimeConfig, RealtimePolicy};

/// What [`apply`] managed to set.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct RealtimeOutcome {
    pub pinned_to: Vec<usize>,
    pub fifo_priority: Option<i32>,
    pub memory_locked: bool,
}

/// The sched(7) policy constant of `p`.
pub fn sched_policy(p: RealtimePolicy) -> libc::c_int {
    match p {
        RealtimePolicy::Fifo => libc::SCHED_FIFO,
        RealtimePolicy::Rr => libc::SCHED_RR,
    }
}

/// Puts the calling thread back at SCHED_OTHER (a thread inherits its
/// creator's real-time policy): for work that may block on the disk, such as
/// fsync, which must never hold up the real-time threads of its process.
/// Where it cannot (it always may lower its own policy on Linux) the thread
/// keeps its creator's settings, with a warning.
pub fn demote_this_thread(what: &str) {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: valid sched_param; pid 0 is the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
    if rc != 0 {
        tracing::warn!(thread = what, error = %std::io::Error::last_os_error(), "could not put the thread at SCHED_OTHER");
    }
}

/// Applies the settings for `role` to the calling thread; every thread it
/// creates afterwards inherits them.
pub fn apply(role: &str, cfg: &RealtimeConfig) -> RealtimeOutcome {
    let mut out = RealtimeOutcome::default();
    if !cfg.enabled {
        return out;
    }
    // What could not be set, said once: a process without the permission
    // (no root, no CAP_SYS_NICE, no rtprio limit) logs one line, not three.
    let mut refused: Vec<String> = Vec::new();
    if let Some(cpus) = cfg.cpus.get(role).filter(|c| !c.is_empty()) {
        // SAFETY: cpu_set_t is plain data; CPU_SET indexes within it.
        let rc = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            for &c in cpus {
                libc::CPU_SET(c, &mut set);
            }
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if rc == 0 {
            out.pinned_to = cpus.clone();
        } else {
            refused.push(format!("CPU pinning {cpus:?} ({})", std::io::Error::last_os_error()));
        }
    }
    if let Some(&prio) = cfg.fifo_priority.get(role) {
        let param = libc::sched_param { sched_priority: prio };
        // SAFETY: valid sched_param for the calling process.
        let rc = unsafe { libc::sched_setscheduler(0, sched_policy(cfg.policy), &param) };
        if rc == 0 {
            out.fifo_priority = Some(prio);
        } else {
            refused.push(format!("{} {prio} ({})", cfg.policy.sched_name(), std::io::Error::last_os_error()));
        }
    }
    if cfg.lock_memory {
        // SAFETY: plain syscall.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if rc == 0 {
            out.memory_locked = true;
        } else {
            refused.push(format!("mlockall ({})", std::io::Error::last_os_error()));
        }
    }
    if !refused.is_empty() {
        tracing::warn!(
            role,
            "real-time settings not permitted, running without them: {} \
             (needs root, CAP_SYS_NICE or LimitRTPRIO/LimitMEMLOCK as in deploy/systemd; \
             `[realtime] enabled = false` silences this)",
            refused.join(", ")
        );
    }
    tracing::info!(role, ?out, "real-time settings applied");
    out
}
