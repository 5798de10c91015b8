//! Simulator throughput: one scan of the error model (361 beams with spot
//! sampling), and a whole offline run of the bundled rotating-table scenario
//! (30 s simulated: the requirement is well under a second).

use std::sync::Arc;

use criterion::{Criterion, criterion_group, criterion_main};
use tilt3d_config::RobotConfig;
use tilt3d_sim::Scenario;
use tilt3d_sim::motion::{BaseMotion, IdealTurntable};
use tilt3d_sim::offline::{OfflineOptions, run_offline};
use tilt3d_sim::sensor::SimScanner;
use tilt3d_sim::world::World;
use tilt3d_sim_devices::{Echo, RangeSource, ScanTiming};

fn one_scan(c: &mut Criterion) {
    let s = Scenario::bundled("obstacle-course").unwrap();
    let world = Arc::new(World::from_scenario(&s));
    let base = Arc::new(BaseMotion::from_scenario(&s, 0));
    let table = Arc::new(IdealTurntable::from_scenario(&s, 0));
    let mut scanner = SimScanner::new(world, base, table, s.mount, s.scanner, s.seed, 0);
    let mut echoes = vec![Echo::OutOfRange; 361];
    let mut k = 0u64;
    c.bench_function("measure one 361-beam scan (obstacle-course)", |b| {
        b.iter(|| {
            let first = 5_000_000_000 + (k % 500) * 26_666_667;
            k += 1;
            let t = ScanTiming {
                first_beam_stamp_ns: first,
                last_beam_stamp_ns: first + 19_962_963,
                start_angle_deg: -90.0,
                resolution_deg: 0.5,
                field_of_view_deg: 180,
                interlace: 2,
                value_count: 361,
            };
            scanner.measure(&t, &mut echoes);
        })
    });
}

fn offline_run(c: &mut Criterion) {
    let s = Scenario::bundled("rotating-table").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let opts = OfflineOptions { out_dir: dir.path().to_path_buf(), robot: RobotConfig::default(), write_png: true };
    let mut g = c.benchmark_group("offline");
    g.sample_size(10);
    g.bench_function("rotating-table, 30 s simulated, all outputs", |b| b.iter(|| run_offline(&s, &opts).unwrap()));
    g.finish();
}

criterion_group!(benches, one_scan, offline_run);
criterion_main!(benches);
