//! The per-scan path allocates nothing in steady state (STANDARDS: hot path,
//! no allocation): a counting global allocator around 400 scans of a robot
//! driving over ground it has already mapped, with the strip verdict and the
//! local tile each cycle; with the table still and with it nodding (every
//! scan then changes cells and refreshes thousands of gradients).

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use bytemuck::Zeroable;
use common::steady::{LOOP_SCANS, Nodding, Steady};
use tilt3d_config::RobotConfig;
use tilt3d_mapper::Mapper;
use tilt3d_shared_types::GridTile;

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn steady_state_scans_do_not_allocate() {
    let m = Mapper::new(&RobotConfig::default()).unwrap();
    let steady = Steady::new(&m.config().mount);
    count_allocations(m, steady, "table still");
    let m = Mapper::new(&RobotConfig::default()).unwrap();
    let steady = Steady::with_motion(&m.config().mount, &Nodding);
    count_allocations(m, steady, "table nodding");
}

fn count_allocations(mut m: Mapper, mut steady: Steady, what: &str) {
    let mut tile: Box<GridTile> = Box::new(GridTile::zeroed());
    // Warm-up: two loops map the ground (chunks allocate here) and fill the
    // histories' rings.
    for _ in 0..2 * LOOP_SCANS {
        steady.step(&mut m);
    }
    let chunks = m.grid().chunk_count();
    let before = m.counters().scans_processed;
    ALLOCS.store(0, Ordering::SeqCst);
    COUNTING.store(true, Ordering::SeqCst);
    let mut verdicts = 0u32;
    for _ in 0..2 * LOOP_SCANS {
        steady.step(&mut m);
        let v = m.front_strip_verdict();
        verdicts += u32::from(v.known_cells > 0);
        m.fill_local_tile(&mut tile);
    }
    COUNTING.store(false, Ordering::SeqCst);
    let n = ALLOCS.load(Ordering::SeqCst);
    assert_eq!(m.counters().scans_processed - before, 2 * LOOP_SCANS);
    assert_eq!(m.grid().chunk_count(), chunks, "{what}: steady state, no new ground");
    assert!(verdicts > 0);
    assert!(m.counters().beams_used > 100_000);
    assert_eq!(n, 0, "{what}: {n} allocations in {} steady-state scans", 2 * LOOP_SCANS);
}
