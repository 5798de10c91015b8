//! What machine a result came from: cores, CPU model, kernel and load. A
//! latency number without it cannot be compared (docs/iceoryx2-notes.md §2.2:
//! cross-core wake-ups on this kind of VM vary ~8× with load).

use serde::Serialize;

/// The machine a bench ran on, as written into every JSON result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MachineInfo {
    /// Online CPUs (sysconf), not the affinity mask of this process.
    pub nproc: usize,
    /// `model name` of the first processor in /proc/cpuinfo.
    pub cpu_model: String,
    /// /proc/sys/kernel/osrelease.
    pub kernel: String,
    /// 1, 5 and 15 minute load averages when the bench started: other
    /// builds on a shared 2-core machine change every number here.
    pub loadavg: [f64; 3],
}

impl MachineInfo {
    /// Reads /proc; unreadable files give "unknown" / zeros, never an error.
    pub fn detect() -> Self {
        let read = |p: &str| std::fs::read_to_string(p).unwrap_or_default();
        // SAFETY: sysconf has no preconditions.
        let online = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
        let cpuinfo = read("/proc/cpuinfo");
        let nproc = if online > 0 { online as usize } else { count_processors(&cpuinfo) };
        Self {
            nproc,
            cpu_model: parse_cpu_model(&cpuinfo).unwrap_or_else(|| "unknown".to_string()),
            kernel: Some(read("/proc/sys/kernel/osrelease").trim().to_string())
                .filter(|k| !k.is_empty())
                .unwrap_or_else(|| "unknown".to_string()),
            loadavg: parse_loadavg(&read("/proc/loadavg")).unwrap_or([0.0; 3]),
        }
    }

    /// One line for the console.
    pub fn line(&self) -> String {
        format!(
            "machine: {} × {}, kernel {}, load {:.2} {:.2} {:.2}",
            self.nproc, self.cpu_model, self.kernel, self.loadavg[0], self.loadavg[1], self.loadavg[2]
        )
    }
}

/// The first `model name` of /proc/cpuinfo (x86). ARM kernels have no model
/// name per processor; their `Hardware` or `CPU part` lines stand in.
pub fn parse_cpu_model(cpuinfo: &str) -> Option<String> {
    let value_of = |key: &str| {
        cpuinfo.lines().find_map(|l| {
            let (k, v) = l.split_once(':')?;
            (k.trim() == key).then(|| v.trim().to_string()).filter(|v| !v.is_empty())
        })
    };
    value_of("model name")
        .or_else(|| value_of("Hardware"))
        .or_else(|| value_of("CPU part").map(|p| format!("CPU part {p}")))
}

/// Number of `processor` entries in /proc/cpuinfo.
pub fn count_processors(cpuinfo: &str) -> usize {
    cpuinfo.lines().filter(|l| l.split_once(':').is_some_and(|(k, _)| k.trim() == "processor")).count()
}

/// The three load averages of /proc/loadavg.
pub fn parse_loadavg(text: &str) -> Option<[f64; 3]> {
    let mut it = text.split_whitespace().map(str::parse::<f64>);
    let mut out = [0.0; 3];
    for slot in &mut out {
        *slot = it.next()?.ok()?;
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const X86: &str = "processor\t: 0\nvendor_id\t: GenuineIntel\nmodel name\t: Intel(R) Xeon(R) Processor\nflags\t\t: fpu vme\n\n\
                       processor\t: 1\nvendor_id\t: GenuineIntel\nmodel name\t: Intel(R) Xeon(R) Processor\n";

    #[test]
    fn x86_model_name_and_processor_count() {
        assert_eq!(parse_cpu_model(X86).as_deref(), Some("Intel(R) Xeon(R) Processor"));
        assert_eq!(count_processors(X86), 2);
    }

    #[test]
    fn arm_cpuinfo_falls_back_to_hardware_or_part() {
        let rpi = "processor\t: 0\nBogoMIPS\t: 108.00\nCPU part\t: 0xd08\n\nHardware\t: BCM2835\n";
        assert_eq!(parse_cpu_model(rpi).as_deref(), Some("BCM2835"));
        let bare = "processor\t: 0\nCPU part\t: 0xd0b\n";
        assert_eq!(parse_cpu_model(bare).as_deref(), Some("CPU part 0xd0b"));
        assert_eq!(parse_cpu_model("processor: 0\n"), None);
        // "model name" must be the key, not a substring of another key
        assert_eq!(parse_cpu_model("my model name x: y\n"), None);
    }

    #[test]
    fn loadavg_parses_and_rejects_garbage() {
        assert_eq!(parse_loadavg("0.52 1.10 0.98 2/311 12345\n"), Some([0.52, 1.10, 0.98]));
        assert_eq!(parse_loadavg("0.52 1.10"), None);
        assert_eq!(parse_loadavg("a b c"), None);
    }

    #[test]
    fn detect_reads_this_machine() {
        let m = MachineInfo::detect();
        assert!(m.nproc >= 1);
        assert!(!m.kernel.is_empty());
        assert!(m.line().contains(&m.kernel));
    }
}
