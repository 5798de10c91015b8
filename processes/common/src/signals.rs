//! SIGUSR1 as "do it now" requests (e.g. the mapper writes its map export).
//! SIGINT/SIGTERM are iceoryx2's (see the crate docs).

use std::sync::atomic::{AtomicBool, Ordering};

static USR1: AtomicBool = AtomicBool::new(false);

extern "C" fn on_usr1(_: libc::c_int) {
    USR1.store(true, Ordering::SeqCst);
}

/// Installs the SIGUSR1 handler (async-signal-safe: it only sets a flag).
pub fn install_usr1() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGUSR1, on_usr1 as *const () as libc::sighandler_t);
    }
}

/// True once per SIGUSR1 received since the last call.
pub fn take_usr1() -> bool {
    USR1.swap(false, Ordering::SeqCst)
}

static TERM: AtomicBool = AtomicBool::new(false);

extern "C" fn on_term(_: libc::c_int) {
    TERM.store(true, Ordering::SeqCst);
}

/// For processes without an iceoryx2 node (the simulator): SIGINT and
/// SIGTERM set a flag that [`termination_requested`] reads.
pub fn install_termination() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_term as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_term as *const () as libc::sighandler_t);
    }
}

pub fn termination_requested() -> bool {
    TERM.load(Ordering::SeqCst)
}
