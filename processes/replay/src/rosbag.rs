//! A recording as a rosbag2 bag (`tilt3d-replay FILE.mcap --rosbag2 DIR`):
//! the messages a ROS 2 subscriber of the bridge's node gets
//! (docs/ros2.md), every recorded sample (no rate limits: a bag is the
//! record), in stamp order, with the recorded wall-clock offset as log
//! times. `ros2 bag play DIR` replays it to nav2 and RViz.

use std::path::Path;

use tilt3d_config::RobotConfig;
use tilt3d_ros2::bag::{BAG_TOPICS, BagWriter};
use tilt3d_ros2::graph;
use tilt3d_ros2::layers::{CostmapEncoder, ElevationEncoder, TfEncoder, TileEncoder};
use tilt3d_ros2::msgs;
use tilt3d_shared_types::TurntableState;
use tilt3d_viz::convert::StampClock;

use crate::ReplayError;
use crate::mcap::Recording;

/// What went into the bag.
#[derive(Debug, Clone, Default)]
pub struct BagReport {
    /// Messages per topic name.
    pub topics: Vec<(String, u64)>,
    /// Samples that could not become a message (NaN poses, unknown range units).
    pub refused: u64,
}

#[derive(Clone, Copy)]
enum Sample {
    Table(usize),
    Pose(usize),
    Tile(usize),
    Verdict(usize),
    Scan(usize),
}

/// Writes `rec` as a bag into `dir` (replaced whole, atomically).
pub fn recording_to_rosbag2(rec: &Recording, cfg: &RobotConfig, dir: &Path) -> Result<BagReport, ReplayError> {
    let bag_err = |e: tilt3d_ros2::bag::BagError| ReplayError::Input {
        origin: dir.display().to_string(),
        message: format!("writing the rosbag2 bag: {e}"),
    };
    let clock = rec.clock.unwrap_or(StampClock::IDENTITY);
    let r = &cfg.bridge.ros2;
    let mut bag = BagWriter::new().map_err(bag_err)?;
    let mut topic = [0usize; 5];
    for (slot, (name, ty)) in topic.iter_mut().zip(BAG_TOPICS) {
        let relative = if name == "tf" { "/tf".to_string() } else { format!("~/{name}") };
        *slot = bag.topic(&graph::fully_qualified(&r.namespace, &r.node_name, &relative), &ty).map_err(bag_err)?;
    }
    let [costmap_t, elevation_t, strip_t, scan_t, tf_t] = topic;

    let mut order: Vec<(u64, Sample)> = Vec::with_capacity(
        rec.turntable.len() + rec.poses.len() + rec.tiles.len() + rec.verdicts.len() + rec.scans.len(),
    );
    order.extend(rec.turntable.iter().enumerate().map(|(i, s)| (s.stamp_ns, Sample::Table(i))));
    order.extend(rec.poses.iter().enumerate().map(|(i, p)| (p.stamp_ns, Sample::Pose(i))));
    order.extend(rec.tiles.iter().enumerate().map(|(i, t)| (t.stamp_ns, Sample::Tile(i))));
    order.extend(rec.verdicts.iter().enumerate().map(|(i, v)| (v.stamp_ns, Sample::Verdict(i))));
    order.extend(rec.scans.iter().enumerate().map(|(i, s)| (s.first_beam_stamp_ns, Sample::Scan(i))));
    // Stable: equal stamps keep the order above (the table before the pose that uses it).
    order.sort_by_key(|(stamp, _)| *stamp);

    let mut costmap = CostmapEncoder::new(cfg);
    let mut elevation = ElevationEncoder::new(cfg);
    let tf = TfEncoder::new(cfg);
    let mut table: Option<TurntableState> = None;
    let mut buf = Vec::new();
    let mut report = BagReport::default();
    for (stamp, s) in order {
        let log = clock.unix_ns(stamp);
        match s {
            Sample::Table(i) => table = Some(rec.turntable[i]),
            Sample::Pose(i) => match tf.encode(&mut buf, &rec.poses[i], table.as_ref(), &clock) {
                Some(()) => bag.write(tf_t, log, &buf).map_err(bag_err)?,
                None => report.refused += 1,
            },
            Sample::Tile(i) => {
                costmap.encode(&mut buf, &rec.tiles[i], &clock);
                bag.write(costmap_t, log, &buf).map_err(bag_err)?;
                elevation.encode(&mut buf, &rec.tiles[i], &clock);
                bag.write(elevation_t, log, &buf).map_err(bag_err)?;
            }
            Sample::Verdict(i) => {
                msgs::front_strip(&mut buf, &rec.verdicts[i], &clock, &r.frames.map);
                bag.write(strip_t, log, &buf).map_err(bag_err)?;
            }
            Sample::Scan(i) => match msgs::laser_scan(&mut buf, &rec.scans[i], &clock, &r.frames.laser) {
                Some(()) => bag.write(scan_t, log, &buf).map_err(bag_err)?,
                None => report.refused += 1,
            },
        }
    }
    report.topics = bag.counts();
    bag.finish(dir).map_err(bag_err)?;
    Ok(report)
}
