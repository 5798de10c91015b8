//! Map export, beam decision files and checkpoints, read back from disk.

mod common;

use common::{Drive, Noise, Runner, Scene};
use tilt3d_config::RobotConfig;
use tilt3d_mapper::{BeamLog, Mapper, npy, read_map_export};

fn mapped() -> (Mapper, Vec<tilt3d_mapper::ScanReport>) {
    let scene = Scene { boxes: vec![[1.0, 1.6, -0.3, 0.3, 0.11]] };
    let d = Drive {
        x0_m: 0.0,
        y0_m: -0.2,
        heading_deg: 0.0,
        speed_mps: 0.25,
        pan_deg: 0.0,
        pan_rate_dps: 0.0,
        pitch_deg: -45.0,
    };
    let mut m = Mapper::new(&RobotConfig::default()).unwrap();
    let reports = Runner::new(21).run(&mut m, &scene, &d, Noise { sigma_cm: 1.0, pulse_rate: 0.0 }, 60);
    (m, reports)
}

fn header(path: &std::path::Path) -> String {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..8], b"\x93NUMPY\x01\x00", "{}", path.display());
    let n = usize::from(u16::from_le_bytes([b[8], b[9]]));
    assert_eq!((10 + n) % 64, 0);
    String::from_utf8(b[10..10 + n].to_vec()).unwrap()
}

#[test]
fn map_export_follows_interfaces_md() {
    let (m, _) = mapped();
    let dir = tempfile::tempdir().unwrap();
    m.export_map(dir.path(), 123_456_789).unwrap();
    assert!(header(&dir.path().join("elevation.npy")).contains("'descr': '<f4'"));
    assert!(header(&dir.path().join("obstacle.npy")).contains("'descr': '|i1'"));
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("meta.json")).unwrap()).unwrap();
    let mut keys: Vec<&str> = meta.as_object().unwrap().keys().map(String::as_str).collect();
    keys.sort();
    assert_eq!(keys, ["cell_m", "frame", "height_step_m", "m0", "n0", "robot", "stamp_ns"]);
    assert_eq!(meta["frame"], "world");
    assert_eq!(meta["cell_m"], 0.03);
    assert_eq!(meta["height_step_m"], 0.02);
    assert_eq!(meta["stamp_ns"], 123_456_789);
    assert!(meta["m0"].is_i64() && meta["n0"].is_i64());
    let robot = meta["robot"].as_array().unwrap();
    assert_eq!(robot.len(), 3);
    assert!((robot[0].as_f64().unwrap() - 0.6).abs() < 1e-3, "x after 2.4 s at 0.25 m/s");

    let e = read_map_export(dir.path()).unwrap();
    let g = m.grid();
    let (mut known, mut unknown, mut obstacles) = (0, 0, 0);
    for a in 0..e.rows {
        for b in 0..e.cols {
            let (mm, nn) = (e.meta.m0 as i32 + a as i32, e.meta.n0 as i32 + b as i32);
            let v = e.elevation_m[a * e.cols + b];
            match g.smoothed_m(mm, nn) {
                Some(z) => {
                    assert_eq!(v, z);
                    known += 1;
                }
                None => {
                    assert!(v.is_nan());
                    unknown += 1;
                }
            }
            let o = e.obstacle[a * e.cols + b];
            assert_eq!(o, g.obstacle(mm, nn));
            obstacles += usize::from(o >= 1);
        }
    }
    assert!(known > 1000 && unknown > 0 && obstacles > 0, "{known} {unknown} {obstacles}");
    // arr[a, b] is cell m0 + a: the box top at x = 1.1 m is row ⌊1.1/0.03⌋ − m0.
    let (bm, bn) = g.cell_of(1.1, 0.0).unwrap();
    let top = e.elevation_at(i64::from(bm), i64::from(bn)).unwrap();
    assert!((top - 0.11).abs() < 0.01, "{top}");
}

#[test]
fn beam_decision_files_follow_interfaces_md() {
    let (_, reports) = mapped();
    let mut log = BeamLog::new();
    for r in &reports {
        log.push(r).unwrap();
    }
    let dir = tempfile::tempdir().unwrap();
    log.write(dir.path()).unwrap();
    let hs = header(&dir.path().join("beams_seq.npy"));
    assert!(hs.contains("'<u4'") && hs.contains(&format!("({},)", reports.len())), "{hs}");
    let hr = header(&dir.path().join("beams_range_cm.npy"));
    assert!(hr.contains("'<u2'") && hr.contains(&format!("({}, 361)", reports.len())), "{hr}");
    assert!(header(&dir.path().join("beams_decision.npy")).contains("'|u1'"));
    let back = BeamLog::read(dir.path()).unwrap();
    assert_eq!(back, log);
    assert_eq!(back.seq, (0..reports.len() as u32).collect::<Vec<_>>(), "one row per scan, in order");
    assert!(back.decision.iter().all(|&d| d <= 3));
    assert_eq!(&back.range_cm[361 * 7..361 * 8], reports[7].ranges());
    // A row of another width is refused by name.
    let mut odd = reports[0].clone();
    odd.value_count = 181;
    assert!(log.push(&odd).unwrap_err().to_string().contains("181"));
}

#[test]
fn checkpoint_round_trips_and_bad_files_are_named() {
    let (m, _) = mapped();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("map.ckpt");
    m.save_checkpoint(&path).unwrap();
    let mut back = Mapper::new(&RobotConfig::default()).unwrap();
    back.load_checkpoint(&path).unwrap();
    let (m0, n0, rows, cols) = m.grid().known_extent_cells().unwrap();
    let mut compared = 0;
    for a in 0..rows as i32 {
        for b in 0..cols as i32 {
            let (x, y) = (m0 + a, n0 + b);
            assert_eq!(m.grid().raw_m(x, y), back.grid().raw_m(x, y));
            assert_eq!(m.grid().obstacle(x, y), back.grid().obstacle(x, y));
            match (m.grid().smoothed_m(x, y), back.grid().smoothed_m(x, y)) {
                // The rebuild is exact; the live sums are within 2ε (ε = 1 mm).
                (Some(p), Some(q)) => assert!((p - q).abs() <= 0.002 + 1e-5, "{p} vs {q}"),
                (None, None) => {}
                other => panic!("cell {x},{y}: {other:?}"),
            }
            compared += 1;
        }
    }
    assert!(compared > 1000);

    let bytes = std::fs::read(&path).unwrap();
    let bad = dir.path().join("truncated.ckpt");
    std::fs::write(&bad, &bytes[..bytes.len() / 2]).unwrap();
    let e = back.load_checkpoint(&bad).unwrap_err().to_string();
    assert!(e.contains("truncated.ckpt") && e.contains("truncated"), "{e}");
    let mut flipped = bytes.clone();
    flipped[200] ^= 0x40;
    std::fs::write(&bad, &flipped).unwrap();
    let e = back.load_checkpoint(&bad).unwrap_err().to_string();
    assert!(e.contains("corrupt"), "{e}");
    std::fs::write(&bad, b"hello world, not a map").unwrap();
    assert!(back.load_checkpoint(&bad).unwrap_err().to_string().contains("bad magic"));
    let mut v3 = bytes.clone();
    v3[8] = 3;
    std::fs::write(&bad, &v3).unwrap();
    assert!(back.load_checkpoint(&bad).unwrap_err().to_string().contains("version 3"));
    let mut cfg = RobotConfig::default();
    cfg.grid.cell_m = 0.05;
    let mut other = Mapper::new(&cfg).unwrap();
    let e = other.load_checkpoint(&path).unwrap_err().to_string();
    assert!(e.contains("grid.cell_m"), "{e}");
    assert!(back.load_checkpoint(&dir.path().join("missing.ckpt")).unwrap_err().to_string().contains("missing.ckpt"));
}

#[test]
fn npy_reader_reads_what_numpy_writes() {
    // A file exactly as numpy 1.x writes np.arange(6, dtype='<i2').reshape(2, 3).
    let mut b = b"\x93NUMPY\x01\x00\x76\x00".to_vec();
    let mut h = "{'descr': '<i2', 'fortran_order': False, 'shape': (2, 3), }".to_string();
    while !(10 + h.len() + 1).is_multiple_of(64) {
        h.push(' ');
    }
    h.push('\n');
    assert_eq!(h.len(), 0x76);
    b.extend_from_slice(h.as_bytes());
    for v in 0i16..6 {
        b.extend_from_slice(&v.to_le_bytes());
    }
    let a = npy::from_bytes::<i16>(&b, std::path::Path::new("np.npy")).unwrap();
    assert_eq!(a.shape, vec![2, 3]);
    assert_eq!(a.data, vec![0, 1, 2, 3, 4, 5]);
    assert_eq!(npy::to_bytes(&[2, 3], &a.data).unwrap(), b, "and the writer produces the same bytes");
}
