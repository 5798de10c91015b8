//! The full per-scan path (docs/system.md §10) for a 361-beam scan: state pushes
//! and per-beam interpolation, DAF, Eq. 1–7 transforms, grid update, median
//! and Gaussian of the touched cells, gradient, obstacle memory, plus the
//! front-strip verdict: a robot driving back and forth at ≤ 0.24 m/s with
//! the scanner at −45° over a floor with boxes (σ = 1 cm range noise, 0.1 %
//! pulse noise). Target: median ≤ 50 µs, the same within 10 % whether the map
//! holds only the working area ("1 m²") or chunks spread over a 1 km × 1 km
//! extent ("1 km²"), and in degraded mode. `edge_aware_1m2` is the same
//! path with `[filter] kind = "edge-aware"` instead of the DAF: the filter's
//! cost is its difference to `explored_1m2` in the same run.

#[path = "../tests/common/mod.rs"]
mod common;

use std::hint::black_box;

use common::steady::{LOOP_SCANS, Steady};
use criterion::{Criterion, criterion_group, criterion_main};
use tilt3d_config::{FilterKind, RobotConfig};
use tilt3d_mapper::Mapper;

fn warmed(spread_km: bool, filter: FilterKind) -> (Mapper, Steady) {
    let mut cfg = RobotConfig::default();
    cfg.filter.kind = filter;
    let mut m = Mapper::new(&cfg).unwrap();
    if spread_km {
        // 21 × 21 chunks on a 50 m lattice across 1 km × 1 km (each with a
        // few known cells), so the chunk index holds a large map's entries.
        let cells_per_50m = (50.0 / 0.03) as i32;
        for a in -10..=10 {
            for b in -10..=10 {
                m.grid_mut().ensure_chunk(a * cells_per_50m, b * cells_per_50m);
            }
        }
    }
    let mut s = Steady::new(&m.config().mount);
    for _ in 0..2 * LOOP_SCANS {
        s.step(&mut m);
    }
    (m, s)
}

/// This thread's CPU time, ns (`/proc/thread-self/schedstat`, first field):
/// on a shared, loaded machine wall-clock samples include time spent
/// descheduled; CPU time per scan does not.
fn thread_cpu_ns() -> Option<u64> {
    std::fs::read_to_string("/proc/thread-self/schedstat").ok()?.split_whitespace().next()?.parse().ok()
}

/// Mean CPU time per scan (with the strip verdict) over 1000 scans, µs.
fn cpu_per_scan_us(m: &mut Mapper, s: &mut Steady) -> Option<f64> {
    let t0 = thread_cpu_ns()?;
    for _ in 0..1000 {
        s.step(m);
        black_box(m.front_strip_verdict());
    }
    Some((thread_cpu_ns()? - t0) as f64 / 1000.0 / 1e3)
}

fn per_scan(c: &mut Criterion) {
    for (name, spread, filter) in [
        ("explored_1m2", false, FilterKind::Daf),
        ("explored_1km2", true, FilterKind::Daf),
        ("edge_aware_1m2", false, FilterKind::EdgeAware),
    ] {
        let (mut m, mut s) = warmed(spread, filter);
        if let Some(us) = cpu_per_scan_us(&mut m, &mut s) {
            eprintln!("{name}: {us:.1} µs CPU per scan (mean of 1000, {} chunks)", m.grid().chunk_count());
        }
    }
    let mut g = c.benchmark_group("per_scan");
    g.sample_size(60);
    for (name, spread, degraded, filter) in [
        ("explored_1m2", false, false, FilterKind::Daf),
        ("explored_1km2", true, false, FilterKind::Daf),
        ("degraded_1m2", false, true, FilterKind::Daf),
        ("edge_aware_1m2", false, false, FilterKind::EdgeAware),
    ] {
        let (mut m, mut s) = warmed(spread, filter);
        m.set_degraded(degraded);
        eprintln!("{name}: {} chunks ({} MB)", m.grid().chunk_count(), m.grid().chunk_bytes() / 1_000_000);
        g.bench_function(name, |b| {
            b.iter(|| {
                s.step(&mut m);
                black_box(m.front_strip_verdict());
            })
        });
    }
    g.finish();
}

criterion_group!(benches, per_scan);
criterion_main!(benches);
