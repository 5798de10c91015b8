mod common;
use common::steady::{LOOP_SCANS, Steady};
use tilt3d_config::RobotConfig;
use tilt3d_mapper::Mapper;
#[test]
fn stats() {
    let mut m = Mapper::new(&RobotConfig::default()).unwrap();
    let mut s = Steady::new(&m.config().mount);
    for _ in 0..2 * LOOP_SCANS { s.step(&mut m); }
    let mut acc = [0u64; 10];
    let mut used = 0u64;
    for _ in 0..LOOP_SCANS {
        let g = s.step(&mut m).unwrap();
        let c = m.counters();
        used = c.beams_used;
        let v = [g.touched_cells, g.changed_cells, g.replaced_cells, g.medians_changed, g.smoothed_cells, g.obstacle_cells_set, g.deferred_cells, g.backlog_done, g.backlog_overflow, g.chunks_allocated];
        for (a, b) in acc.iter_mut().zip(v) { *a += u64::from(b); }
    }
    let names = ["touched","changed","replaced","medians_changed","smoothed","obst_set","deferred","backlog_done","overflow","chunks"];
    for (n, a) in names.iter().zip(acc) { eprintln!("{n}: {:.1}", a as f64 / LOOP_SCANS as f64); }
    eprintln!("used total {used}");
    let v = m.front_strip_verdict();
    eprintln!("verdict known {} unknown {} obst {} worst {}", v.known_cells, v.unknown_cells, v.obstacle_cells, v.worst_gradient_cm);
}
