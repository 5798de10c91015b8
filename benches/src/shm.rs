//! The shared memory a bench's own iceoryx2 groups leave behind.

/// Prefix of every iceoryx2 group the bench creates (`t3dbench_<pid>_`).
pub const RUN_PREFIX: &str = "t3dbench_";

/// Removes what a per-run iceoryx2 group leaves in /dev/shm once all its
/// nodes are gone: the global management segment (named per prefix and
/// version) outlives the nodes by design. Only touches names with the
/// bench's own `prefix` (which carries this process's id).
pub fn remove_run_shm(prefix: &str) {
    if !prefix.starts_with(RUN_PREFIX) || prefix.len() <= RUN_PREFIX.len() {
        return;
    }
    let Ok(dir) = std::fs::read_dir("/dev/shm") else { return };
    for e in dir.flatten() {
        if e.file_name().to_str().is_some_and(|n| n.starts_with(prefix)) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}
