//! The driver's per-scan path does not allocate (standards: hot path, no
//! allocation): a counting allocator counts this thread's allocations while
//! the real driver reads 50 scans from the virtual LMS291 on a pty.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Duration;

use tilt3d_config::ScannerConfig;
use tilt3d_scanner::{Lms291Driver, ScanOutcome};
use tilt3d_shared_types::ScanPacket;
use tilt3d_sim_devices::lms291::{TestPattern, VirtualLms291, VirtualLmsConfig};

thread_local! {
    // Const-initialised and without a destructor: usable inside the allocator.
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

struct Counting;

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as ours.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same contract as ours.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

#[test]
fn fifty_scans_without_a_single_allocation() {
    let dir = tempfile::tempdir().unwrap();
    let dev =
        VirtualLms291::start(VirtualLmsConfig::new(dir.path().join("lms291")), Box::new(TestPattern::new())).unwrap();
    let cfg = ScannerConfig { device: dev.link_path().to_path_buf(), baud: 500_000, ..ScannerConfig::default() };
    let mut driver = Lms291Driver::new(cfg).unwrap();
    let mut packet = Box::new(ScanPacket::zeroed());
    // Initialisation and the first scans may allocate (port open, logs).
    let mut warm = 0;
    let t0 = std::time::Instant::now();
    while warm < 5 {
        assert!(t0.elapsed() < Duration::from_secs(10), "no scans: {:?}", driver.counters());
        if let Ok(ScanOutcome::Scan) = driver.next_scan(&mut packet) {
            warm += 1;
        }
    }
    let before = allocations();
    let mut scans = 0;
    while scans < 50 {
        match driver.next_scan(&mut packet) {
            Ok(ScanOutcome::Scan) => scans += 1,
            other => panic!("fault in the measured window: {other:?} {:?}", driver.counters()),
        }
    }
    let during = allocations() - before;
    assert_eq!(during, 0, "{during} allocations in 50 scans");
    assert_eq!(packet.value_count, 361);
}
