//! The full per-scan path (docs/system.md §10) for a 361-beam scan: state pushes
//! and per-beam interpolation, DAF, Eq. 1–7 transforms, grid update, median
//! and Gaussian of the touched cells, gradient, obstacle memory, plus the
//! front-strip verdict: a robot driving back and forth at ≤ 0.24 m/s with
//! the scanner at −45° over a floor with boxes (σ = 1 cm range noise, 0.1 %
//! pulse noise). Target: median ≤ 50 µs, the same within 10 % whether the map
//! holds only the working area ("1 m²") or chunks spread over a 1 km × 1 km
//! extent ("1 km²"), and in degraded mode. `nodding_1m2` is the same drive
//! with the table nodding between −10° and −40° (the bundled obstacle
//! course's kind of motion): each scan lands on cells the last one did not,
//! so it changes some 200 cells and refreshes some 4 000 gradients, where
//! the still table's scans mostly re-see settled cells. `edge_aware_1m2` is the same
//! path with `[filter] kind = "edge-aware"` instead of the DAF: the filter's
//! cost is its difference to `explored_1m2` in the same run. That
//! difference also holds what the filters' different decisions cost
//! downstream (a beam kept is a beam mapped), so `filter_stage` times the
//! filter stage alone on the same three scans: the DAF's Eq. 10–11 test of
//! every beam against the edge-aware filter's `prepare` and `judge`.
//! `local_tile` fills the 100 × 100 tile published every cycle.

#[path = "../tests/common/mod.rs"]
mod common;

use std::hint::black_box;

use bytemuck::Zeroable;
use common::steady::{LOOP_SCANS, Nodding, Steady};
use criterion::{Criterion, criterion_group, criterion_main};
use tilt3d_config::{EdgeFilterConfig, FilterKind, RobotConfig};
use tilt3d_mapper::Mapper;
use tilt3d_mapper::daf::judge_beam;
use tilt3d_mapper::edge_filter::EdgeAwareFilter;
use tilt3d_shared_types::GridTile;

/// Three consecutive 361-beam scans (cm): a floor whose range grows along
/// the scan, a box edge at beams 150–200, ±1 cm noise, a pulse every 97
/// beams, no echo every 50th.
fn filter_scans() -> [Vec<f32>; 3] {
    let mut seed = 12345u32;
    let mut noise = move || {
        seed = seed.wrapping_mul(1_103_515_245).wrapping_add(12_345);
        (seed >> 16) as f32 / 65_536.0 * 2.0 - 1.0
    };
    let mut scan = |shift: f32| -> Vec<f32> {
        (0..361)
            .map(|j| {
                let jf = j as f32 + shift;
                if j % 50 == 49 {
                    f32::NAN
                } else if j % 97 == 13 {
                    120.0
                } else if (150..200).contains(&j) {
                    250.0 + 0.1 * jf + noise()
                } else {
                    300.0 + 0.5 * jf + noise()
                }
            })
            .collect()
    };
    [scan(0.0), scan(0.3), scan(0.6)]
}

fn filter_stage(c: &mut Criterion) {
    let [prev, cur, next] = filter_scans();
    let mut g = c.benchmark_group("filter_stage");
    g.bench_function("daf", |b| {
        b.iter(|| {
            let mut rejected = 0u32;
            for j in 0..cur.len() {
                let v = judge_beam(Some(&prev), &cur, Some(&next), j, 8.0);
                rejected += u32::from(v == tilt3d_mapper::daf::DafVerdict::Reject);
            }
            black_box(rejected)
        })
    });
    let mut edge = EdgeAwareFilter::new(&EdgeFilterConfig::default(), 401);
    g.bench_function("edge_aware", |b| {
        b.iter(|| {
            edge.prepare(&cur, 0.5);
            let mut rejected = 0u32;
            for j in 0..cur.len() {
                if !cur[j].is_nan() {
                    let why = edge.judge(Some(&prev), &cur, Some(&next), j, false, 8.0);
                    rejected += u32::from(why != tilt3d_mapper::edge_filter::RejectReason::None);
                }
            }
            black_box(rejected)
        })
    });
    g.bench_function("edge_aware_prepare_only", |b| {
        b.iter(|| {
            edge.prepare(&cur, 0.5);
            black_box(&edge);
        })
    });
    g.finish();
}

/// A mapper warmed up on two loops of the drive; `nodding`: the table nods
/// ([`Nodding`]) instead of holding −45°.
fn warmed_with(spread_km: bool, filter: FilterKind, nodding: bool) -> (Mapper, Steady) {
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
    let mount = m.config().mount;
    let mut s = if nodding { Steady::with_motion(&mount, &Nodding) } else { Steady::new(&mount) };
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
    // (name, 1 km² spread, degraded, filter, nodding table)
    let cases = [
        ("explored_1m2", false, false, FilterKind::Daf, false),
        ("explored_1km2", true, false, FilterKind::Daf, false),
        ("degraded_1m2", false, true, FilterKind::Daf, false),
        ("edge_aware_1m2", false, false, FilterKind::EdgeAware, false),
        ("nodding_1m2", false, false, FilterKind::Daf, true),
    ];
    for &(name, spread, degraded, filter, nodding) in &cases {
        if degraded {
            continue;
        }
        let (mut m, mut s) = warmed_with(spread, filter, nodding);
        if let Some(us) = cpu_per_scan_us(&mut m, &mut s) {
            eprintln!("{name}: {us:.1} µs CPU per scan (mean of 1000, {} chunks)", m.grid().chunk_count());
        }
    }
    let mut g = c.benchmark_group("per_scan");
    g.sample_size(60);
    for &(name, spread, degraded, filter, nodding) in &cases {
        let (mut m, mut s) = warmed_with(spread, filter, nodding);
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

/// The 100 × 100 local tile the mapper publishes every cycle (Eq. 8
/// quantisation of each cell), on the nodding drive's map.
fn local_tile(c: &mut Criterion) {
    let (m, _) = warmed_with(false, FilterKind::Daf, true);
    let mut tile: Box<GridTile> = Box::new(GridTile::zeroed());
    c.bench_function("local_tile", |b| {
        b.iter(|| {
            m.fill_local_tile(&mut tile);
            black_box(&tile);
        })
    });
}

criterion_group!(benches, per_scan, filter_stage, local_tile);
criterion_main!(benches);
