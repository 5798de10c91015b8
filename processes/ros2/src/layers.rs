//! The group's samples as ROS 2 layers and frames: the tile as
//! `OccupancyGrid` cells, the elevation layer's scaling, and the TF chain of
//! Eq. 1–6 (docs/ros2.md).

use tilt3d_config::{MountConfig, RobotConfig, Ros2Frames};
use tilt3d_mapper::frames::{RigidTransform, WorldPose, robot_to_world, scanner_to_robot};
use tilt3d_shared_types::{ELEVATION_UNKNOWN, GridTile, PoseStamped, TILE_CELLS, TurntableState};

use crate::cost::{Traversability, UNKNOWN};
use tilt3d_common::clock::StampClock;

use crate::msgs::{self, GridGeometry, Transform, ros_time};

/// The tile's cells as `OccupancyGrid` cells: the tile stores cell (a, b)
/// (a along x) at `a · 100 + b`; the grid wants row y, column x.
pub fn transpose_into(dst: &mut [u8], value: impl Fn(usize) -> i8) {
    for b in 0..TILE_CELLS {
        for a in 0..TILE_CELLS {
            dst[b * TILE_CELLS + a] = value(a * TILE_CELLS + b) as u8;
        }
    }
}

pub fn tile_geometry(tile: &GridTile, cell_m: f64) -> GridGeometry {
    GridGeometry {
        resolution_m: cell_m as f32,
        width: TILE_CELLS as u32,
        height: TILE_CELLS as u32,
        origin_x_m: f64::from(tile.origin_m) * cell_m,
        origin_y_m: f64::from(tile.origin_n) * cell_m,
    }
}

/// Offset of the elevation layer's values: height 0 is 50.
pub const ELEVATION_ZERO: i32 = 50;

/// The elevation layer's value of a cell's height in steps.
pub fn elevation_value(steps: i16) -> i8 {
    if steps == ELEVATION_UNKNOWN { UNKNOWN } else { (i32::from(steps) + ELEVATION_ZERO).clamp(0, 100) as i8 }
}

/// Rotation matrix → quaternion x, y, z, w.
pub fn quaternion(t: &RigidTransform) -> [f64; 4] {
    let r = nalgebra::Rotation3::from_matrix_unchecked(t.rotation);
    let q = nalgebra::UnitQuaternion::from_rotation_matrix(&r);
    [q.i, q.j, q.k, q.w]
}

pub fn tf_of<'a>(stamp: crate::msgs::RosTime, parent: &'a str, child: &'a str, t: &RigidTransform) -> Transform<'a> {
    Transform { stamp, parent, child, translation: t.translation.into(), rotation: quaternion(t) }
}

/// The transforms of pose `p` and turntable state `s`, as they go out.
pub fn transforms<'a>(
    f: &'a Ros2Frames,
    mount: &MountConfig,
    clock: StampClock,
    p: &PoseStamped,
    s: Option<&TurntableState>,
) -> Option<([Transform<'a>; 4], usize)> {
    let pose = WorldPose::of(p);
    // A NaN or unphysical pose (Eq. 7 without a solution) goes out as nothing.
    let base =
        robot_to_world(&pose).filter(|t| t.translation.iter().chain(t.rotation.iter()).all(|v| v.is_finite()))?;
    let pose_stamp = ros_time(&clock, p.stamp_ns);
    let mut out = [tf_of(pose_stamp, &f.map, &f.odom, &RigidTransform::IDENTITY); 4];
    let mut n = 0;
    if f.map_to_odom {
        n += 1;
    }
    out[n] = tf_of(pose_stamp, &f.odom, &f.base, &base);
    n += 1;
    if let Some(s) = s.filter(|s| s.pan_deg.is_finite() && s.pitch_deg.is_finite()) {
        let stamp = ros_time(&clock, s.stamp_ns);
        // Eq. 2 with d₁ = d₂ = 0 is the turntable frame; the rest is the laser's offset.
        let axes = MountConfig { d1_m: 0.0, d2_m: 0.0, ..*mount };
        let table = scanner_to_robot(&axes, s.pan_deg.to_radians(), s.pitch_deg.to_radians());
        let laser = RigidTransform {
            rotation: RigidTransform::IDENTITY.rotation,
            translation: nalgebra::Vector3::new(mount.d2_m, 0.0, mount.d1_m),
        };
        out[n] = tf_of(stamp, &f.base, &f.turntable, &table);
        out[n + 1] = tf_of(stamp, &f.turntable, &f.laser, &laser);
        n += 2;
    }
    Some((out, n))
}

/// A tile as one ROS 2 message, written into a buffer kept from one message
/// to the next.
pub trait TileEncoder {
    fn encode(&mut self, buf: &mut Vec<u8>, tile: &GridTile, clock: &StampClock);
}

/// `~/costmap` of tiles: the traversability buffers, allocated once.
pub struct CostmapEncoder {
    traversability: Traversability,
    costs: Vec<i8>,
    frame: String,
    cell_m: f64,
}

impl CostmapEncoder {
    pub fn new(cfg: &RobotConfig) -> Self {
        let g = &cfg.grid;
        Self {
            traversability: Traversability::new(&cfg.bridge.ros2.traversability, g.cell_m, g.height_step_m),
            costs: vec![0; TILE_CELLS * TILE_CELLS],
            frame: cfg.bridge.ros2.frames.map.clone(),
            cell_m: g.cell_m,
        }
    }
}

impl TileEncoder for CostmapEncoder {
    /// The costmap of `tile` as an `OccupancyGrid` into `buf`.
    fn encode(&mut self, buf: &mut Vec<u8>, tile: &GridTile, clock: &StampClock) {
        self.traversability.costmap(tile, &mut self.costs);
        let costs = &self.costs;
        let geometry = tile_geometry(tile, self.cell_m);
        msgs::occupancy_grid(buf, ros_time(clock, tile.stamp_ns), &self.frame, &geometry, |d| {
            transpose_into(d, |i| costs[i])
        });
    }
}

/// `~/elevation` of tiles ([`elevation_value`]).
pub struct ElevationEncoder {
    frame: String,
    cell_m: f64,
}

impl ElevationEncoder {
    pub fn new(cfg: &RobotConfig) -> Self {
        Self { frame: cfg.bridge.ros2.frames.map.clone(), cell_m: cfg.grid.cell_m }
    }
}

impl TileEncoder for ElevationEncoder {
    fn encode(&mut self, buf: &mut Vec<u8>, tile: &GridTile, clock: &StampClock) {
        let geometry = tile_geometry(tile, self.cell_m);
        msgs::occupancy_grid(buf, ros_time(clock, tile.stamp_ns), &self.frame, &geometry, |d| {
            transpose_into(d, |i| elevation_value(tile.elevation_steps[i]))
        });
    }
}

/// `/tf` of poses, with the newest turntable state ([`transforms`]).
pub struct TfEncoder {
    frames: Ros2Frames,
    mount: MountConfig,
}

impl TfEncoder {
    pub fn new(cfg: &RobotConfig) -> Self {
        Self { frames: cfg.bridge.ros2.frames.clone(), mount: cfg.mount }
    }

    /// `None` for a pose Eq. 6–7 cannot use (nothing written).
    pub fn encode(
        &self,
        buf: &mut Vec<u8>,
        pose: &PoseStamped,
        table: Option<&TurntableState>,
        clock: &StampClock,
    ) -> Option<()> {
        let (tfs, n) = transforms(&self.frames, &self.mount, *clock, pose, table)?;
        msgs::tf_message(buf, &tfs[..n]);
        Some(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn elevation_values_are_documented_steps_from_fifty() {
        assert_eq!(elevation_value(0), 50);
        assert_eq!(elevation_value(5), 55, "10 cm");
        assert_eq!(elevation_value(-80), 0, "clamped");
        assert_eq!(elevation_value(200), 100, "clamped");
        assert_eq!(elevation_value(ELEVATION_UNKNOWN), UNKNOWN);
    }

    #[test]
    fn the_grid_is_the_tile_transposed() {
        let mut d = vec![0u8; TILE_CELLS * TILE_CELLS];
        transpose_into(&mut d, |i| (i % 7) as i8);
        // Cell a = 3 (x), b = 5 (y): tile index 305, grid index 5·100 + 3.
        assert_eq!(d[503], (305 % 7) as u8);
    }

    /// The TF chain put together is Eq. 6 ∘ Eq. 2 as the mapper computes it.
    #[test]
    fn the_tf_chain_composes_to_the_mappers_frames() {
        let mount = MountConfig { d0_m: 0.6, d1_m: 0.025, d2_m: 0.075 };
        let (pan, pitch) = (30f64, -40f64);
        let axes = MountConfig { d1_m: 0.0, d2_m: 0.0, ..mount };
        let table = scanner_to_robot(&axes, pan.to_radians(), pitch.to_radians());
        let laser = RigidTransform {
            rotation: RigidTransform::IDENTITY.rotation,
            translation: nalgebra::Vector3::new(mount.d2_m, 0.0, mount.d1_m),
        };
        let full = scanner_to_robot(&mount, pan.to_radians(), pitch.to_radians());
        let composed = table.compose(&laser);
        assert!((composed.translation - full.translation).norm() < 1e-12);
        assert!((composed.rotation - full.rotation).norm() < 1e-12);
        // And the quaternion encodes the same rotation.
        let q = quaternion(&table);
        let uq = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]));
        assert!((uq.to_rotation_matrix().matrix() - table.rotation).norm() < 1e-12);
    }
}
