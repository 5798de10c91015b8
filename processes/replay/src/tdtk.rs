//! A 3DTK nodding-LMS sweep through the mapper (tests/data/README.md
//! "3dtk-tilting-lms", loader [`tilt3d_mapper::datasets::tdtk`]).
//!
//! `PATH/scanNNN` names the files `scanNNN_ranges_cm.txt` (one tilt slice
//! per line) and the pose: the last line of `scanNNN.frames` (the
//! registered pose) when it exists, else `scanNNN.pose` (odometry).
//!
//! Geometry: the scanner centre lies on the tilt axis, so the mount is
//! d₀ = d₁ = d₂ = 0 whatever the configuration says (heights are measured
//! from the tilt axis of the scan the world frame belongs to); the tilt is
//! the table pitch γ_p of Eq. 2; the pose converted to our axes
//! ([`tilt3d_mapper::datasets::tdtk::TdtkPose::to_tilt3d`]) is split into
//! the heading, pitch and roll of Eq. 6–7 ([`crate::eq6_angles_deg`]) and
//! held for the whole sweep (a still robot).
//!
//! Height band: the sweep tilts up to +67.6° and sees the ceiling about
//! 1.8–2.1 m above the tilt axis; an elevation map keeps the top of each
//! cell, so with the configuration's band (up to 3 m above z = 0) the
//! ceiling would become the height of every cell under it. The replay
//! imposes `grid.max_height_m` = [`TdtkOptions::max_height_m`] (default
//! 1.5 m above the tilt axis): ceiling points fall outside the band
//! (decision 3) and the floor and furniture make the map.
//!
//! Time base: the data has no stamps; slice i starts at
//! `T0_NS + i · SLICE_PERIOD_NS` (40 ms: two interlaced LMS revolutions,
//! 26.7 ms, plus the table step), as
//! [`TdtkScan::replay`](tilt3d_mapper::datasets::tdtk::TdtkScan::replay)
//! lays it out; the table therefore nods at 0.517° / 40 ms = 12.9 °/s and the
//! DAF uses σ_system (Eq. 11) for it.

use std::path::{Path, PathBuf};

use tilt3d_config::{MountConfig, RobotConfig};
use tilt3d_mapper::Mapper;
use tilt3d_mapper::datasets::tdtk as dataset;
use tilt3d_mapper::frames::{WorldPose, robot_to_world, scanner_to_robot};

use crate::attitude::eq6_angles_deg;
use crate::drive::{Progress, Step, drive};
use crate::error::ReplayError;
use crate::outputs::{Recorder, ReplaySummary};

/// Stamp of slice 0, ns (any value after 0: histories refuse nothing here).
pub const T0_NS: u64 = 1_000_000_000;
/// Nominal time from one tilt slice to the next, ns (see the module docs).
pub const SLICE_PERIOD_NS: u64 = 40_000_000;

/// Replay settings of a 3DTK scan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TdtkOptions {
    /// Top of the map's height band, metres of world z (see the module docs).
    pub max_height_m: f64,
}

impl Default for TdtkOptions {
    fn default() -> Self {
        Self { max_height_m: 1.5 }
    }
}

/// The files of one 3DTK scan.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TdtkFiles {
    pub ranges: PathBuf,
    pub pose: PathBuf,
    /// `true`: `pose` is a `.frames` file; `false`: a `.pose` file.
    pub pose_is_frames: bool,
}

/// Finds the files of `base` (`PATH/scanNNN`, or the ranges file itself).
pub fn locate(base: &Path) -> Result<TdtkFiles, ReplayError> {
    let text = base.to_string_lossy();
    let stem = text.strip_suffix("_ranges_cm.txt").unwrap_or(&text).to_string();
    let ranges = PathBuf::from(format!("{stem}_ranges_cm.txt"));
    if !ranges.is_file() {
        return Err(ReplayError::Input {
            origin: ranges.display().to_string(),
            message: "no such file (expected PATH/scanNNN with PATH/scanNNN_ranges_cm.txt beside it)".into(),
        });
    }
    let frames = PathBuf::from(format!("{stem}.frames"));
    if frames.is_file() {
        return Ok(TdtkFiles { ranges, pose: frames, pose_is_frames: true });
    }
    let pose = PathBuf::from(format!("{stem}.pose"));
    if pose.is_file() {
        return Ok(TdtkFiles { ranges, pose, pose_is_frames: false });
    }
    Err(ReplayError::Input {
        origin: stem,
        message: format!("no pose: neither {} nor {} exists", frames.display(), pose.display()),
    })
}

/// Replays the 3DTK scan `base` into `out` with `cfg` (its mount and
/// height band replaced, see the module docs).
pub fn replay_3dtk(
    base: &Path,
    out: &Path,
    cfg: &RobotConfig,
    opts: &TdtkOptions,
    progress: &mut dyn FnMut(Progress),
) -> Result<ReplaySummary, ReplayError> {
    let files = locate(base)?;
    let scan = dataset::load(&files.ranges)?;
    let pose = if files.pose_is_frames { dataset::load_frames(&files.pose)? } else { dataset::load_pose(&files.pose)? };
    let world = pose.to_tilt3d();
    let origin = files.pose.display().to_string();
    let (heading_deg, pitch_deg, roll_deg) = eq6_angles_deg(&world.rotation).ok_or_else(|| ReplayError::Input {
        origin: origin.clone(),
        message: "the pose looks straight up or down: no heading/roll".into(),
    })?;
    let t = world.translation;
    tracing::info!(
        ranges = %files.ranges.display(),
        pose = %files.pose.display(),
        slices = scan.slices.len(),
        x_m = t.x, y_m = t.y, z_m = t.z, heading_deg, pitch_deg, roll_deg,
        "3DTK scan placed in the world"
    );

    let mut cfg = cfg.clone();
    cfg.mount = MountConfig { d0_m: 0.0, d1_m: 0.0, d2_m: 0.0 };
    cfg.grid.max_height_m = opts.max_height_m;
    let mut mapper = Mapper::new(&cfg)?;
    let world_pose = WorldPose {
        x_m: t.x,
        y_m: t.y,
        z_m: t.z,
        heading_rad: heading_deg.to_radians(),
        pitch_rad: pitch_deg.to_radians(),
        roll_rad: roll_deg.to_radians(),
    };
    let robot_to_world_t = robot_to_world(&world_pose).ok_or_else(|| ReplayError::Input {
        origin: origin.clone(),
        message: "the pose has no Eq. 7 attitude".into(),
    })?;
    let steps: Vec<Step> = scan
        .replay(T0_NS, SLICE_PERIOD_NS)
        .into_iter()
        .enumerate()
        .map(|(i, s)| {
            let mut pose = s.pose;
            for p in &mut pose {
                p.x_m = t.x;
                p.y_m = t.y;
                p.z_m = t.z;
                p.heading_deg = heading_deg;
                p.pitch_deg = pitch_deg;
                p.roll_deg = roll_deg;
            }
            let table = scanner_to_robot(&cfg.mount, 0.0, scan.slices[i].tilt_deg.to_radians());
            Step { turntable: s.turntable, pose, scan: s.scan, scanner_to_world: robot_to_world_t.compose(&table) }
        })
        .collect();
    let mut recorder = Recorder::new();
    recorder.push_path(t.x, t.y, heading_deg);
    let ranges_origin = files.ranges.display().to_string();
    drive(&mut mapper, &steps, &ranges_origin, |seq| seq as usize, &mut recorder, |_, _, _| {}, progress)?;
    let stamp_ns = steps.last().map_or(T0_NS, |s| s.scan.host_receive_stamp_ns);
    let name = files.ranges.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let info = serde_json::json!({
        "kind": "3dtk",
        "ranges": files.ranges.display().to_string(),
        "pose_file": files.pose.display().to_string(),
        "pose": { "x_m": t.x, "y_m": t.y, "z_m": t.z, "heading_deg": heading_deg, "pitch_deg": pitch_deg, "roll_deg": roll_deg },
        "slice_period_ns": SLICE_PERIOD_NS,
        "imposed": { "mount": { "d0_m": 0.0, "d1_m": 0.0, "d2_m": 0.0 }, "grid.max_height_m": opts.max_height_m },
    });
    let title = format!(
        "3DTK {} ({})",
        name.trim_end_matches("_ranges_cm.txt"),
        if files.pose_is_frames { "frames" } else { "pose" }
    );
    recorder.finish(&mapper, &files.ranges, out, &title, stamp_ns, info)
}
