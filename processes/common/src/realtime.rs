//! Opt-in real-time settings (`[realtime]` in the robot config): CPU
//! affinity, SCHED_FIFO and locked memory. Not having the permission is a
//! warning, not a failure: the process runs, just without the guarantee.

use tilt3d_config::RealtimeConfig;

/// What [`apply`] managed to set.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct RealtimeOutcome {
    pub pinned_to: Vec<usize>,
    pub fifo_priority: Option<i32>,
    pub memory_locked: bool,
}

/// Applies the settings for `role` to the calling thread; every thread it
/// creates afterwards inherits them.
pub fn apply(role: &str, cfg: &RealtimeConfig) -> RealtimeOutcome {
    let mut out = RealtimeOutcome::default();
    if !cfg.enabled {
        return out;
    }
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
            tracing::warn!(role, ?cpus, error = %std::io::Error::last_os_error(), "cannot pin to CPUs; running unpinned");
        }
    }
    if let Some(&prio) = cfg.fifo_priority.get(role) {
        let param = libc::sched_param { sched_priority: prio };
        // SAFETY: valid sched_param for the calling process.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        if rc == 0 {
            out.fifo_priority = Some(prio);
        } else {
            tracing::warn!(role, prio, error = %std::io::Error::last_os_error(),
                "SCHED_FIFO not permitted (needs CAP_SYS_NICE or an rtprio limit); running SCHED_OTHER");
        }
    }
    if cfg.lock_memory {
        // SAFETY: plain syscall.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if rc == 0 {
            out.memory_locked = true;
        } else {
            tracing::warn!(role, error = %std::io::Error::last_os_error(),
                "mlockall not permitted (raise LimitMEMLOCK); memory may page");
        }
    }
    tracing::info!(role, ?out, "real-time settings applied");
    out
}
