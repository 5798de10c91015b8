//! The Mapper end to end on synthetic scenes (tests/common).

mod common;

use bytemuck::Zeroable;
use common::{Drive, Motion, Noise, Runner, Scene, make_scan};
use proptest::prelude::*;
use tilt3d_config::RobotConfig;
use tilt3d_mapper::{BeamDecision, Mapper, PlanarPose};
use tilt3d_shared_types::{GridTile, NO_ECHO_MIN, PoseStamped, StripState};

fn still_at(pitch_deg: f64) -> Drive {
    Drive { x0_m: 0.0, y0_m: 0.0, heading_deg: 0.0, speed_mps: 0.0, pan_deg: 0.0, pan_rate_dps: 0.0, pitch_deg }
}

fn mapper() -> Mapper {
    Mapper::new(&RobotConfig::default()).unwrap()
}

#[test]
fn one_scan_delay_first_scan_and_flush() {
    let mut m = mapper();
    let mut run = Runner::new(1);
    let scene = Scene::default();
    let d = still_at(-45.0);
    assert!(run.step(&mut m, &scene, &d, Noise::default()).is_none(), "first scan: nothing to report yet");
    let r = run.step(&mut m, &scene, &d, Noise::default()).expect("second scan reports the first");
    assert_eq!(r.seq, 0);
    assert!(!r.had_prev_neighbour && r.had_next_neighbour);
    let r = run.step(&mut m, &scene, &d, Noise::default()).unwrap();
    assert_eq!(r.seq, 1);
    assert!(r.had_prev_neighbour && r.had_next_neighbour);
    run.push_states(&mut m, &d, run.t_ns);
    let last = m.flush().expect("flush reports the last scan").clone();
    assert_eq!(last.seq, 2);
    assert!(last.had_prev_neighbour && !last.had_next_neighbour);
    assert!(m.flush().is_none());
    assert_eq!(m.counters().scans_processed, 3);
}

#[test]
fn a_sequence_gap_is_never_bridged() {
    let mut m = mapper();
    let mut run = Runner::new(2);
    let scene = Scene::default();
    let d = still_at(-45.0);
    run.step(&mut m, &scene, &d, Noise::default());
    run.step(&mut m, &scene, &d, Noise::default()); // seq 1
    run.seq += 1; // seq 2 lost
    let r = run.step(&mut m, &scene, &d, Noise::default()).unwrap(); // feeds seq 3, reports 1
    assert_eq!(r.seq, 1);
    assert!(r.had_prev_neighbour && !r.had_next_neighbour, "1's successor 3 is not its neighbour");
    let r = run.step(&mut m, &scene, &d, Noise::default()).unwrap(); // reports 3
    assert_eq!(r.seq, 3);
    assert!(!r.had_prev_neighbour && r.had_next_neighbour, "3's predecessor 1 is not its neighbour");
    assert_eq!(m.counters().seq_breaks, 1);
}

#[test]
fn pitched_minus_45_floor_comes_out_at_z_zero_for_every_floor_beam() {
    let mut m = mapper();
    let mut run = Runner::new(3);
    let reports = run.run(&mut m, &Scene::default(), &still_at(-45.0), Noise::default(), 6);
    assert_eq!(reports.len(), 6);
    for r in &reports {
        let mut floor = 0;
        for j in 0..r.value_count {
            if r.ranges[j] >= NO_ECHO_MIN || r.ranges[j] > 800 {
                continue;
            }
            floor += 1;
            assert_eq!(r.decisions[j], BeamDecision::Used as u8, "scan {} beam {j}: range {}", r.seq, r.ranges[j]);
            // cm rounding of the range moves z by ≤ 0.5 cm · sin 45°.
            let z = r.points_world_m[j][2];
            assert!(z.abs() < 0.004, "beam {j}: z = {z}");
            // Eq. 5 per point: Δρ·|sin γ_p cos λ| + … ≤ the centre beam's value.
            assert!(r.height_error_cm[j] > 0.0 && r.height_error_cm[j] < 2.2, "{}", r.height_error_cm[j]);
            if j == 180 {
                assert!((r.height_error_cm[j] - 2.13).abs() < 0.01, "{}", r.height_error_cm[j]);
            }
        }
        assert!(floor > 300, "{floor}");
    }
    // Flat floor: where the scan line lies the map is flat (no obstacle).
    let line_x = reports[0].points_world_m[180][0];
    let v = m.front_strip_verdict_at(&PlanarPose { x_m: f64::from(line_x) - 0.45, y_m: 0.0, heading_deg: 0.0 });
    assert_eq!(v.obstacle_cells, 0, "{v:?}");
    assert!(v.known_cells > 50 && v.worst_gradient_cm < 1.0, "{v:?}");
}

#[test]
fn each_beam_uses_the_table_angle_of_its_own_time() {
    // Pan sweeping at 16 °/s, level scanner, a wall 5 m ahead: within one scan
    // the table turns 0.32° between beam 0 and the last beam: 2.8 cm at 5 m.
    let scene = Scene { boxes: vec![[5.0, 5.2, -20.0, 20.0, 3.0]] };
    let d = Drive { pan_rate_dps: 16.0, pitch_deg: 0.0, ..still_at(0.0) };
    let mut cfg = RobotConfig::default();
    cfg.daf.v_target_cmps = 0.0;
    let mut m = Mapper::new(&cfg).unwrap();
    let mut run = Runner::new(4);
    let reports = run.run(&mut m, &scene, &d, Noise::default(), 4);
    let mut checked = 0;
    for r in &reports {
        for j in 0..r.value_count {
            if r.decisions[j] != BeamDecision::Used as u8 {
                continue;
            }
            // Every used point lies on the wall face x = 5 m (to cm rounding).
            let x = r.points_world_m[j][0];
            assert!((x - 5.0).abs() < 0.01, "seq {} beam {j}: x = {x}", r.seq);
            checked += 1;
        }
    }
    assert!(checked > 150, "{checked}");
}

#[test]
fn an_isolated_spike_is_rejected_and_a_real_10cm_step_is_kept() {
    // Robot driving at 25 cm/s towards a 10 cm box, scanner at −45°.
    let scene = Scene { boxes: vec![[1.0, 1.6, -0.4, 0.4, 0.10]] };
    let d = Drive { speed_mps: 0.25, ..still_at(-45.0) };
    let mut m = mapper();
    let mut run = Runner::new(5);
    let mut reports = Vec::new();
    for k in 0..60 {
        let mut scan =
            make_scan(&scene, &m.config().mount.clone(), &d, run.seq, run.t_ns, Noise::default(), &mut run.rng);
        if k == 30 {
            scan.ranges[180] = 40; // pulse noise: 40 cm where the floor is ~85 cm
        }
        run.push_states(&mut m, &d, scan.host_receive_stamp_ns);
        run.seq += 1;
        run.t_ns += common::SCAN_PERIOD_NS;
        if let Some(r) = m.process_scan(&scan) {
            reports.push(r.clone());
        }
    }
    let spiked = reports.iter().find(|r| r.seq == 30).unwrap();
    assert_eq!(spiked.decisions[180], BeamDecision::DafRejected as u8);
    assert_eq!(spiked.decisions[179], BeamDecision::Used as u8);
    assert_eq!(spiked.decisions[181], BeamDecision::Used as u8);
    // The rejected spike is still placed (for the views of what the DAF
    // removed): 40 cm out along the same beam that hit the floor one scan
    // before, so 45 cm short of that floor point and 45·sin 45° cm above it
    // (the robot moved 1 cm in between). Nothing of it reached the grid.
    let before = reports.iter().find(|r| r.seq == 29).unwrap();
    assert_eq!(before.decisions[180], BeamDecision::Used as u8);
    let (spike, floor) = (spiked.points_world_m[180], before.points_world_m[180]);
    let gap_m = f64::from(before.ranges[180] - 40) / 100.0;
    let dist_m = spike.iter().zip(&floor).map(|(a, b)| f64::from(a - b).powi(2)).sum::<f64>().sqrt();
    assert!((dist_m - gap_m).abs() < 0.02, "spike {spike:?} floor {floor:?}: {dist_m} m apart, {gap_m} m expected");
    let rise_m = f64::from(spike[2] - floor[2]);
    assert!((rise_m - gap_m * 45f64.to_radians().sin()).abs() < 0.02, "{rise_m}");
    // Beams on the box top: used, at 10 cm.
    let mut top = 0;
    let mut rejected_top = 0;
    for r in &reports {
        for j in 0..r.value_count {
            let p = r.points_world_m[j];
            if r.decisions[j] == BeamDecision::Used as u8 && p[0] > 1.02 && p[1].abs() < 0.38 {
                assert!((p[2] - 0.10).abs() < 0.01, "{p:?}");
                top += 1;
            }
            if r.decisions[j] == BeamDecision::DafRejected as u8 && r.seq != 30 {
                rejected_top += 1;
            }
        }
    }
    assert!(top > 500, "{top}");
    assert!(rejected_top <= 4, "a real step must not be filtered: {rejected_top} rejected");
    // The box's near edge is an obstacle in the map; the floor before it is free.
    let g = m.grid();
    let (edge_m, mid_n) = (g.cell_of(1.0, 0.0).unwrap().0, 0);
    let edge_mem = (edge_m - 2..=edge_m + 1).map(|mm| g.obstacle(mm, mid_n)).max().unwrap();
    assert!(edge_mem >= 1, "edge memory {edge_mem}");
    let floor_m = g.cell_of(0.85, 0.0).unwrap().0;
    assert_eq!(g.obstacle(floor_m, mid_n), 0);
    let top_cell = g.cell_of(1.1, 0.0).unwrap();
    assert!((g.smoothed_m(top_cell.0, top_cell.1).unwrap() - 0.10).abs() < 0.01);
    assert_eq!(g.obstacle(top_cell.0, top_cell.1), 0, "the flat top is free");
}

#[test]
fn an_obstacle_cell_fades_after_the_forgetting_periods() {
    // Drive towards a 10 cm box until its edge has been seen many times.
    let scene = Scene { boxes: vec![[1.0, 1.6, -0.4, 0.4, 0.10]] };
    let d = Drive { speed_mps: 0.25, ..still_at(-45.0) };
    let mut m = mapper();
    let mut run = Runner::new(6);
    run.run(&mut m, &scene, &d, Noise::default(), 60);
    let g = m.grid();
    let cell = g.cell_of(1.0, 0.0).unwrap();
    let cells: Vec<(i32, i32)> = (cell.0 - 2..=cell.0 + 1).map(|a| (a, cell.1)).collect();
    let start = cells.iter().map(|&(a, b)| g.obstacle(a, b)).max().unwrap();
    assert!(start >= 6, "observed several times with increment 2: {start}");
    // No more observations; forgetting runs every 10 s (first call arms it).
    let period = 10_000_000_000u64;
    let t0 = run.t_ns;
    let at = |m: &Mapper| cells.iter().map(|&(a, b)| m.grid().obstacle(a, b)).max().unwrap();
    // The scans above armed the timer at their first scan + 10 s.
    let mut now = t0;
    let mut seen = vec![at(&m)];
    for _ in 0..12 {
        now += period;
        m.forget(now);
        seen.push(at(&m));
    }
    // −1 per forgetting period until free, then it stays free.
    let expect: Vec<i8> = (0..=12).map(|k| (start - k).max(0)).collect();
    assert_eq!(seen, expect);
    assert!(m.counters().forget_events >= start as u64);
}

#[test]
fn missing_or_stale_state_is_a_counted_drop() {
    let mut m = mapper();
    let mut rng = common::Rng(7);
    let d = still_at(-45.0);
    let mount = m.config().mount;
    let s0 = make_scan(&Scene::default(), &mount, &d, 0, 0, Noise::default(), &mut rng);
    let s1 = make_scan(&Scene::default(), &mount, &d, 1, 40_000_000, Noise::default(), &mut rng);
    m.process_scan(&s0);
    let r = m.process_scan(&s1).unwrap();
    assert_eq!(r.counts.state_missing as usize, r.value_count - r.counts.no_echo as usize);
    assert!(r.decisions().iter().all(|&x| x == BeamDecision::Unused as u8 || x == BeamDecision::NoEcho as u8));
    // A NaN pose is refused and counted, never stored.
    let mut p = d.pose(50_000_000);
    p.x_m = f64::NAN;
    assert!(m.push_pose(&p).is_err());
    assert_eq!(m.counters().pose_refused, 1);
    // A stale table stream (samples 200 ms apart) gives no state between them.
    let mut m = mapper();
    for t in [0u64, 200_000_000] {
        let mut ts = d.table(t);
        ts.pitch_rate_dps = 8.0; // moving: cannot be held
        m.push_turntable(&ts).unwrap();
    }
    for t in (0..=200_000_000u64).step_by(10_000_000) {
        m.push_pose(&d.pose(t)).unwrap();
    }
    let a = make_scan(&Scene::default(), &mount, &d, 0, 50_000_000, Noise::default(), &mut rng);
    let b = make_scan(&Scene::default(), &mount, &d, 1, 90_000_000, Noise::default(), &mut rng);
    m.process_scan(&a);
    let r = m.process_scan(&b).unwrap();
    assert!(r.counts.state_missing > 300);
}

#[test]
fn malformed_packets_are_counted_not_processed() {
    let mut m = mapper();
    let mut p = tilt3d_shared_types::ScanPacket::zeroed();
    assert!(m.process_scan(&p).is_none());
    p.value_count = 500;
    p.resolution_cdeg = 50;
    assert!(m.process_scan(&p).is_none());
    assert_eq!(m.counters().bad_packets, 2);
}

#[test]
fn strip_verdict_sees_an_obstacle_ahead_and_tile_is_filled_in_place() {
    let scene = Scene { boxes: vec![[1.0, 1.6, -0.3, 0.3, 0.11]] };
    let d = Drive { speed_mps: 0.25, ..still_at(-45.0) };
    let mut m = mapper();
    let mut run = Runner::new(8);
    run.run(&mut m, &scene, &d, Noise::default(), 60);
    // The robot stands at x = 0.6 m: its strip 0.3..0.6 m ahead holds the
    // box's near edge at x = 1.0 m.
    let v = m.front_strip_verdict();
    assert_eq!(v.state, StripState::Obstacle as u8, "{v:?}");
    assert!(v.obstacle_cells > 0 && v.worst_gradient_cm > 4.0);
    // Standing at 0.2 m the strip is flat floor already seen: free.
    let v = m.front_strip_verdict_at(&PlanarPose { x_m: 0.25, y_m: 0.0, heading_deg: 0.0 });
    assert_eq!(v.state, StripState::Free as u8, "{v:?}");
    let v = m.front_strip_verdict_at(&PlanarPose { x_m: 0.6, y_m: 0.0, heading_deg: 0.0 });
    assert_eq!(v.state, StripState::Obstacle as u8, "{v:?}");
    assert!(v.obstacle_cells > 0 && v.worst_gradient_cm > 4.0);
    // Turned around, the strip is on never-seen ground: unknown.
    let v = m.front_strip_verdict_at(&PlanarPose { x_m: 0.0, y_m: 0.0, heading_deg: 180.0 });
    assert_eq!(v.state, StripState::Unknown as u8, "{v:?}");
    let mut tile: Box<GridTile> = Box::new(GridTile::zeroed());
    assert!(m.fill_local_tile(&mut tile));
    let (cm, cn) = m.grid().cell_of(1.1, 0.0).unwrap();
    let i = ((cm - tile.origin_m) * 100 + (cn - tile.origin_n)) as usize;
    assert_eq!(tile.elevation_steps[i], 5, "⌊0.11 m / 2 cm⌋ = 5");
    assert_eq!(tile.origin_m, m.grid().cell_of(0.6, 0.0).unwrap().0 - 50);
    assert_eq!(tile.robot_x_mm, 600);
    assert!(tile.obstacle.contains(&-1) && tile.obstacle.iter().any(|&o| o >= 1));
}

#[test]
fn degraded_mode_keeps_the_strip_and_defers_far_cells() {
    let d = Drive { speed_mps: 0.25, ..still_at(-30.0) };
    let mut m = mapper();
    m.set_degraded(true);
    let mut run = Runner::new(9);
    let reports = run.run(&mut m, &Scene::default(), &d, Noise::default(), 5);
    assert!(reports.iter().all(|r| r.degraded));
    // Unchanged cells (a re-observation giving the same estimate) defer nothing.
    assert!(reports.iter().map(|r| r.grid.deferred_cells).sum::<u32>() > 100);
    let near = reports.iter().map(|r| r.grid.smoothed_cells).sum::<u32>();
    assert!(near > 0);
    m.set_degraded(false);
    assert!(run.step(&mut m, &Scene::default(), &d, Noise::default()).is_none(), "first scan after the flush");
    let r = run.step(&mut m, &Scene::default(), &d, Noise::default()).unwrap();
    assert!(r.grid.backlog_done > 0);
    assert_eq!(m.counters().degraded_scans, 5);
}

#[test]
fn moving_pose_with_turning_heading_wraps() {
    // Heading crossing ±180° within a run: the interpolated heading goes the
    // short way, points stay on the floor.
    struct Turn;
    impl Motion for Turn {
        fn pose(&self, t_ns: u64) -> PoseStamped {
            let t = t_ns as f64 * 1e-9;
            PoseStamped {
                stamp_ns: t_ns,
                heading_deg: 178.0 + 20.0 * t,
                angular_velocity_dps: 20.0,
                flags: tilt3d_shared_types::pose_flags::VALID,
                ..PoseStamped::zeroed()
            }
        }
        fn table(&self, t_ns: u64) -> tilt3d_shared_types::TurntableState {
            still_at(-45.0).table(t_ns)
        }
    }
    let mut m = mapper();
    let mut run = Runner::new(10);
    let reports = run.run(&mut m, &Scene::default(), &Turn, Noise::default(), 8);
    let used: u32 = reports.iter().map(|r| r.counts.used).sum();
    assert!(used > 2000);
    for r in &reports {
        for j in 0..r.value_count {
            if r.decisions[j] == 0 {
                assert!(r.points_world_m[j][2].abs() < 0.004);
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn the_filter_never_accepts_a_value_at_or_above_8192(
        ranges in proptest::collection::vec(prop_oneof![0u16..8192, 8192u16..=u16::MAX, Just(8192u16), 95u16..100], 361 * 3),
    ) {
        let d = still_at(-45.0);
        let mut cfg = RobotConfig::default();
        cfg.grid.max_range_m = 80.0;
        let mut m = Mapper::new(&cfg).unwrap();
        let mut run = Runner::new(11);
        run.push_states(&mut m, &d, 200_000_000);
        for (i, chunk) in ranges.chunks(361).enumerate() {
            let mut s = make_scan(&Scene::default(), &cfg.mount, &d, i as u64, i as u64 * 40_000_000, Noise::default(), &mut run.rng);
            s.ranges[..361].copy_from_slice(chunk);
            let rep = m.process_scan(&s).cloned();
            if let Some(r) = rep {
                for j in 0..361 {
                    if r.ranges[j] >= NO_ECHO_MIN {
                        prop_assert_eq!(r.decisions[j], BeamDecision::NoEcho as u8);
                    }
                }
            }
        }
        let r = m.flush().unwrap();
        for j in 0..361 {
            if r.ranges[j] >= NO_ECHO_MIN {
                prop_assert_eq!(r.decisions[j], BeamDecision::NoEcho as u8);
            } else {
                prop_assert!(r.decisions[j] != BeamDecision::NoEcho as u8);
            }
        }
    }
}
