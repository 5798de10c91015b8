//! TEMPORARY (perf work): hashes every observable result bit-for-bit.
mod common;
use bytemuck::Zeroable;
use common::steady::{LOOP_SCANS, Steady};
use common::{Drive, Noise, Runner};
use tilt3d_config::{BlindAreaPolicy, RobotConfig};
use tilt3d_mapper::flatness::judge_strip;
use tilt3d_mapper::{ElevationGrid, GridScanStats, Mapper, PlanarPose, ScanReport};
use tilt3d_shared_types::GridTile;

struct H(u64);
impl H {
    fn u(&mut self, v: u64) { self.0 = (self.0 ^ v).wrapping_mul(0x100_0000_01b3).rotate_left(7); }
    fn f(&mut self, v: f32) { self.u(u64::from(v.to_bits())) }
    fn stats(&mut self, g: &GridScanStats) {
        for v in [g.touched_cells, g.changed_cells, g.replaced_cells, g.medians_changed, g.smoothed_cells, g.obstacle_cells_set, g.deferred_cells, g.backlog_done, g.backlog_overflow, g.chunks_allocated] { self.u(u64::from(v)); }
    }
    fn report(&mut self, r: &ScanReport) {
        self.u(r.seq); self.u(r.value_count as u64);
        for j in 0..r.value_count { self.u(u64::from(r.decisions[j])); for k in 0..3 { self.f(r.points_world_m[j][k]); } self.f(r.height_error_cm[j]); self.f(r.delta_cm[j]); }
        let c = r.counts;
        for v in [c.used, c.no_echo, c.daf_rejected, c.unused, c.state_missing, c.beyond_range, c.outside_band, c.bad_attitude, r.forgotten_cells] { self.u(u64::from(v)); }
        self.stats(&r.grid);
        self.u(format!("{:?}", r.touched_bbox).len() as u64);
        if let Some((a, b, c, d)) = r.touched_bbox { for v in [a, b, c, d] { self.u(v as u64); } }
    }
    fn verdict(&mut self, m: &Mapper) {
        let v = m.front_strip_verdict();
        self.f(v.worst_gradient_cm); self.u(u64::from(v.obstacle_cells)); self.u(u64::from(v.unknown_cells)); self.u(u64::from(v.known_cells)); self.u(u64::from(v.state));
    }
    fn grid(&mut self, g: &ElevationGrid) {
        let Some((m0, n0, rows, cols)) = g.extent_cells() else { return };
        for m in m0 - 2..m0 + rows as i32 + 2 {
            for n in n0 - 2..n0 + cols as i32 + 2 {
                self.u(g.smoothed_m(m, n).map_or(1 << 40, |v| u64::from(v.to_bits())));
                self.u(g.raw_m(m, n).map_or(1 << 40, |v| u64::from(v.to_bits())));
                self.u(g.gradient_m(m, n).map_or(1 << 40, |v| u64::from(v.to_bits())));
                self.u(g.obstacle(m, n) as u64);
            }
        }
    }
}

fn strips(h: &mut H, g: &ElevationGrid, cfg: &RobotConfig) {
    for k in 0..40 {
        let p = PlanarPose { x_m: -1.0 + 0.1 * k as f64, y_m: 0.05 * k as f64 - 1.0, heading_deg: k as f64 * 37.0 - 180.0 };
        let (s, sum) = judge_strip(g, &cfg.flatness, &p);
        h.u(s as u64); h.u(u64::from(sum.obstacle_cells)); h.u(u64::from(sum.unknown_cells)); h.u(u64::from(sum.known_cells)); h.f(sum.worst_gradient_cm);
    }
}

fn steady_run(cfg: &RobotConfig, degrade: bool, spread: bool) -> u64 {
    let mut h = H(0xcbf2_9ce4_8422_2325);
    let mut m = Mapper::new(cfg).unwrap();
    if spread { for a in -3..=3 { for b in -3..=3 { m.grid_mut().ensure_chunk(a * 1666, b * 1666); } } }
    let mut s = Steady::new(&m.config().mount);
    let mut tile: Box<GridTile> = Box::new(GridTile::zeroed());
    for k in 0..3 * LOOP_SCANS {
        if degrade { m.set_degraded((k / 37) % 2 == 1); }
        if let Some(g) = s.step(&mut m) { h.stats(&g); }
        h.verdict(&m);
        if k % 7 == 0 {
            if m.fill_local_tile(&mut tile) { for v in tile.elevation_steps.iter() { h.u(*v as u64); } for v in tile.obstacle.iter() { h.u(*v as u64); } }
        }
        h.u(u64::from(m.forget(k * 40_000_000)));
    }
    if let Some(r) = m.flush() { h.report(&r.clone()); }
    h.grid(m.grid());
    strips(&mut h, m.grid(), cfg);
    let c = *m.counters();
    for v in [c.scans_processed, c.beams_used, c.beams_no_echo, c.beams_daf_rejected, c.beams_unused, c.beams_state_missing, c.forget_events, c.forgotten_cells, c.backlog_overflow] { h.u(v); }
    h.0
}

fn drive_run(cfg: &RobotConfig) -> u64 {
    let mut h = H(0xcbf2_9ce4_8422_2325);
    let mut m = Mapper::new(cfg).unwrap();
    let mut run = Runner::new(99);
    let scene = common::steady::scene();
    let d = Drive { x0_m: -0.5, y0_m: 0.2, heading_deg: 179.95, speed_mps: 0.2, pan_deg: -20.0, pan_rate_dps: 8.0, pitch_deg: -35.0 };
    let noise = Noise { sigma_cm: 1.0, pulse_rate: 0.002 };
    for _ in 0..150 {
        if let Some(r) = run.step(&mut m, &scene, &d, noise) { h.report(&r); }
        h.verdict(&m);
    }
    let d2 = Drive { x0_m: 0.5, y0_m: -0.3, heading_deg: 30.0, speed_mps: 0.1, pan_deg: 10.0, pan_rate_dps: -5.0, pitch_deg: -40.0 };
    for _ in 0..100 {
        if let Some(r) = run.step(&mut m, &scene, &d2, noise) { h.report(&r); }
        h.verdict(&m);
    }
    h.grid(m.grid());
    strips(&mut h, m.grid(), cfg);
    h.0
}

fn grid_random(cfg: &RobotConfig) -> u64 {
    let mut h = H(1);
    let mut g = ElevationGrid::new(&cfg.grid, &cfg.smoothing, &cfg.flatness, 401);
    let mut s = 777u64;
    let mut rnd = || { s ^= s << 13; s ^= s >> 7; s ^= s << 17; (s % 100_000) as f64 / 100_000.0 };
    for k in 0..60 {
        let mut st = GridScanStats::default();
        g.begin_scan();
        for _ in 0..400 {
            let x = (rnd() - 0.5) * 4.5;
            let y = (rnd() - 0.5) * 4.5;
            let z = if rnd() < 0.1 { 0.0 } else if rnd() < 0.05 { -0.0 } else { (rnd() * 0.2).min(if k % 2 == 0 { 0.5 } else { 0.1 }) };
            g.add_point(x, y, z, &mut st);
        }
        g.end_scan(None, &mut st);
        h.stats(&st);
    }
    h.grid(&g);
    strips(&mut h, &g, cfg);
    h.0
}

#[test]
fn golden() {
    let mut out = String::new();
    let def = RobotConfig::default();
    let mut zero = RobotConfig::default();
    zero.smoothing.blind_area = BlindAreaPolicy::Zero;
    let mut small = RobotConfig::default();
    small.grid.chunk_cells = 8;
    small.smoothing.propagate_epsilon_m = 0.0;
    let mut big = RobotConfig::default();
    big.smoothing.radius_cells = 4;
    big.smoothing.median_radius_cells = 2;
    let mut smallzero = small.clone();
    smallzero.smoothing.blind_area = BlindAreaPolicy::Zero;
    for (name, c) in [("def", &def), ("zero", &zero), ("small", &small), ("big", &big), ("smallzero", &smallzero)] {
        out += &format!("{name} steady {:016x}\n", steady_run(c, false, false));
        out += &format!("{name} degr {:016x}\n", steady_run(c, true, false));
        out += &format!("{name} spread {:016x}\n", steady_run(c, false, true));
        out += &format!("{name} drive {:016x}\n", drive_run(c));
        out += &format!("{name} random {:016x}\n", grid_random(c));
    }
    print!("{out}");
    let path = std::env::var("GOLDEN").unwrap_or("/tmp/golden.txt".into());
    if std::env::var("GOLDEN_WRITE").is_ok() {
        std::fs::write(&path, &out).unwrap();
    } else {
        let want = std::fs::read_to_string(&path).unwrap();
        assert_eq!(out, want);
    }
}
