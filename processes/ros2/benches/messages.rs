//! What one ROS 2 message costs the bridge: `cargo bench -p tilt3d-ros2`.
//! A tile of the obstacle course's kind (floor, a ramp, a block, unknown
//! edges) through the costmap (traversability + CDR) and the elevation
//! layer; a 361-beam scan as a LaserScan; a pose as /tf.

use bytemuck::Zeroable;
use criterion::{Criterion, criterion_group, criterion_main};
use tilt3d_common::clock::StampClock;
use tilt3d_config::RobotConfig;
use tilt3d_ros2::layers::{CostmapEncoder, ElevationEncoder, TfEncoder, TileEncoder};
use tilt3d_ros2::msgs;
use tilt3d_shared_types::{
    ELEVATION_UNKNOWN, GridTile, PoseStamped, RangeUnit, ScanPacket, TILE_CELLS, TurntableState,
};

fn tile() -> Box<GridTile> {
    let mut t: Box<GridTile> = Box::new(GridTile::zeroed());
    for a in 0..TILE_CELLS {
        for b in 0..TILE_CELLS {
            let i = a * TILE_CELLS + b;
            let (x, y) = (a as f64 * 0.03, b as f64 * 0.03);
            let z = if a < 10 || b > 90 {
                f64::NAN
            } else if (1.0..1.6).contains(&x) && (0.2..0.8).contains(&y) {
                0.10
            } else if x > 2.0 {
                (x - 2.0) * 0.17
            } else {
                0.004 * ((x * 37.0).sin() + (y * 23.0).cos())
            };
            t.elevation_steps[i] = if z.is_nan() { ELEVATION_UNKNOWN } else { (z / 0.02).floor() as i16 };
            t.obstacle[i] = if z.is_nan() { -1 } else { i8::from(z == 0.10) };
        }
    }
    t
}

fn bench(c: &mut Criterion) {
    let cfg = RobotConfig::default();
    let clock = StampClock::IDENTITY;
    let t = tile();
    let mut buf = Vec::new();
    let mut costmap = CostmapEncoder::new(&cfg);
    c.bench_function("costmap_100x100", |b| b.iter(|| costmap.encode(&mut buf, &t, &clock)));
    let mut elevation = ElevationEncoder::new(&cfg);
    c.bench_function("elevation_100x100", |b| b.iter(|| elevation.encode(&mut buf, &t, &clock)));
    let mut s = ScanPacket::zeroed();
    s.start_angle_cdeg = -9000;
    s.resolution_cdeg = 50;
    s.value_count = 361;
    s.unit = RangeUnit::Centimetre as u8;
    for (j, r) in s.ranges[..361].iter_mut().enumerate() {
        *r = 100 + (j as u16 % 400);
    }
    c.bench_function("laser_scan_361", |b| b.iter(|| msgs::laser_scan(&mut buf, &s, &clock, "laser")));
    let tf = TfEncoder::new(&cfg);
    let p = PoseStamped { x_m: 1.0, heading_deg: 30.0, pitch_deg: 2.0, roll_deg: 1.0, ..PoseStamped::zeroed() };
    let st = TurntableState { pan_deg: 10.0, pitch_deg: -45.0, ..TurntableState::zeroed() };
    c.bench_function("tf_4_frames", |b| b.iter(|| tf.encode(&mut buf, &p, Some(&st), &clock)));
}

criterion_group!(benches, bench);
criterion_main!(benches);
