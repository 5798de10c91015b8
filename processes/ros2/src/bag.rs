//! rosbag2 bags: a directory with `metadata.yaml` and one MCAP file in the
//! `ros2` profile (`ros2msg` schemas, `cdr` messages), what `ros2 bag play`,
//! `ros2 bag info` and rosbags read. The messages are the ones the bridge
//! publishes (crate::msgs), so a bag and a live ROS 2 subscriber see the
//! same bytes.

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::Path;

use crate::graph::{self, RosType};

/// The interface definitions the bag's schemas are made of: the ROS 2 Jazzy
/// definitions (`processes/ros2/msg/`) and tilt3d's own (`deploy/ros2/`).
const DEFINITIONS: [(&str, &str); 13] = [
    ("nav_msgs/msg/OccupancyGrid", include_str!("../msg/nav_msgs/msg/OccupancyGrid.msg")),
    ("nav_msgs/msg/MapMetaData", include_str!("../msg/nav_msgs/msg/MapMetaData.msg")),
    ("std_msgs/msg/Header", include_str!("../msg/std_msgs/msg/Header.msg")),
    ("builtin_interfaces/msg/Time", include_str!("../msg/builtin_interfaces/msg/Time.msg")),
    ("geometry_msgs/msg/Pose", include_str!("../msg/geometry_msgs/msg/Pose.msg")),
    ("geometry_msgs/msg/Point", include_str!("../msg/geometry_msgs/msg/Point.msg")),
    ("geometry_msgs/msg/Quaternion", include_str!("../msg/geometry_msgs/msg/Quaternion.msg")),
    ("geometry_msgs/msg/Transform", include_str!("../msg/geometry_msgs/msg/Transform.msg")),
    ("geometry_msgs/msg/TransformStamped", include_str!("../msg/geometry_msgs/msg/TransformStamped.msg")),
    ("geometry_msgs/msg/Vector3", include_str!("../msg/geometry_msgs/msg/Vector3.msg")),
    ("sensor_msgs/msg/LaserScan", include_str!("../msg/sensor_msgs/msg/LaserScan.msg")),
    ("tf2_msgs/msg/TFMessage", include_str!("../msg/tf2_msgs/msg/TFMessage.msg")),
    ("tilt3d_msgs/msg/FrontStrip", include_str!("../../../deploy/ros2/tilt3d_msgs/msg/FrontStrip.msg")),
];

fn definition(name: &str) -> Option<&'static str> {
    DEFINITIONS.iter().find(|(n, _)| *n == name).map(|(_, d)| *d)
}

/// The nested types a definition names (`pkg/Name` or `pkg/msg/Name`, with
/// array suffixes), as `pkg/msg/Name`.
fn nested(def: &str) -> impl Iterator<Item = String> + '_ {
    def.lines().filter_map(|l| {
        let l = l.split('#').next()?.trim();
        let ty = l.split_whitespace().next()?;
        let ty = ty.split('[').next()?;
        let (pkg, name) = ty.split_once('/')?;
        let name = name.rsplit('/').next()?;
        Some(format!("{pkg}/msg/{name}"))
    })
}

/// A `ros2msg` schema: the type's definition, then each type it uses once,
/// after a line of 80 `=` and `MSG: pkg/Name` (rosbag2's layout).
pub fn ros2msg_schema(ty: &RosType) -> Option<String> {
    let mut text = definition(ty.name)?.trim_end().to_string();
    let mut todo: Vec<String> = nested(definition(ty.name)?).collect();
    let mut done = vec![ty.name.to_string()];
    while let Some(t) = todo.pop() {
        if done.contains(&t) {
            continue;
        }
        let def = definition(&t)?;
        text.push_str(&format!("\n{}\nMSG: {}\n{}", "=".repeat(80), t.replace("/msg/", "/"), def.trim_end()));
        todo.extend(nested(def));
        done.push(t);
    }
    text.push('\n');
    Some(text)
}

/// Why a bag could not be written.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    #[error("no interface definition for {0}")]
    NoDefinition(&'static str),
    #[error("MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error(transparent)]
    File(#[from] tilt3d_files::FileError),
}

struct Topic {
    name: String,
    ty: RosType,
    channel: u16,
    count: u64,
}

/// Writes a bag in memory, then into its directory in one atomic step.
pub struct BagWriter {
    mcap: mcap::Writer<Cursor<Vec<u8>>>,
    topics: Vec<Topic>,
    first_ns: Option<u64>,
    last_ns: u64,
}

/// The bag's MCAP file inside its directory.
pub fn mcap_name(dir: &Path) -> String {
    format!("{}_0.mcap", dir.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_else(|| "bag".into()))
}

impl BagWriter {
    pub fn new() -> Result<Self, BagError> {
        let opts = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("tilt3d-ros2 ", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Lz4));
        Ok(Self { mcap: opts.create(Cursor::new(Vec::new()))?, topics: Vec::new(), first_ns: None, last_ns: 0 })
    }

    /// Adds topic `name` of `ty`; returns its index for [`Self::write`].
    pub fn topic(&mut self, name: &str, ty: &RosType) -> Result<usize, BagError> {
        let schema_text = ros2msg_schema(ty).ok_or(BagError::NoDefinition(ty.name))?;
        let schema = self.mcap.add_schema(ty.name, "ros2msg", schema_text.as_bytes())?;
        let mut meta = BTreeMap::new();
        meta.insert("offered_qos_profiles".to_string(), String::new());
        let channel = self.mcap.add_channel(schema, name, "cdr", &meta)?;
        self.topics.push(Topic { name: name.to_string(), ty: *ty, channel, count: 0 });
        Ok(self.topics.len() - 1)
    }

    /// One message (CDR, with its encapsulation header) at `log_time_ns` (unix).
    pub fn write(&mut self, topic: usize, log_time_ns: u64, cdr: &[u8]) -> Result<(), BagError> {
        let t = &mut self.topics[topic];
        self.mcap.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: t.channel,
                sequence: t.count as u32,
                log_time: log_time_ns,
                publish_time: log_time_ns,
            },
            cdr,
        )?;
        t.count += 1;
        self.first_ns = Some(self.first_ns.map_or(log_time_ns, |f| f.min(log_time_ns)));
        self.last_ns = self.last_ns.max(log_time_ns);
        Ok(())
    }

    /// Messages written per topic.
    pub fn counts(&self) -> Vec<(String, u64)> {
        self.topics.iter().map(|t| (t.name.clone(), t.count)).collect()
    }

    fn metadata_yaml(&self, file: &str) -> String {
        let start = self.first_ns.unwrap_or(0);
        let duration = self.last_ns.saturating_sub(start);
        let total: u64 = self.topics.iter().map(|t| t.count).sum();
        let mut y = String::from("rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n");
        y += &format!("  duration:\n    nanoseconds: {duration}\n");
        y += &format!("  starting_time:\n    nanoseconds_since_epoch: {start}\n");
        y += &format!("  message_count: {total}\n  topics_with_message_count:\n");
        for t in &self.topics {
            y += &format!(
                "    - topic_metadata:\n        name: {}\n        type: {}\n        serialization_format: cdr\n\
                 \x20       offered_qos_profiles: []\n        type_description_hash: {}\n      message_count: {}\n",
                t.name, t.ty.name, t.ty.hash, t.count
            );
        }
        y += "  compression_format: \"\"\n  compression_mode: \"\"\n";
        y += &format!("  relative_file_paths:\n    - {file}\n");
        y += &format!(
            "  files:\n    - path: {file}\n      starting_time:\n        nanoseconds_since_epoch: {start}\n\
             \x20     duration:\n        nanoseconds: {duration}\n      message_count: {total}\n"
        );
        y += "  custom_data: {}\n  ros_distro: jazzy\n";
        y
    }

    /// Finishes the MCAP file and puts `dir` (metadata.yaml + the MCAP file)
    /// into place atomically; an existing bag there is replaced whole.
    pub fn finish(mut self, dir: &Path) -> Result<(), BagError> {
        self.mcap.finish()?;
        let file = mcap_name(dir);
        let yaml = self.metadata_yaml(&file);
        let bytes = std::mem::replace(&mut self.mcap, mcap::WriteOptions::new().create(Cursor::new(Vec::new()))?)
            .into_inner()
            .into_inner();
        let staged = tilt3d_files::StagedDir::begin(dir)?;
        tilt3d_files::write_atomic(&staged.path().join(&file), &bytes)?;
        tilt3d_files::write_atomic(&staged.path().join("metadata.yaml"), yaml.as_bytes())?;
        staged.commit()?;
        Ok(())
    }
}

/// The topics of a bag of the group's streams, in [`crate::graph`]'s types.
pub const BAG_TOPICS: [(&str, RosType); 5] = [
    ("costmap", graph::OCCUPANCY_GRID),
    ("elevation", graph::OCCUPANCY_GRID),
    ("front_strip", graph::FRONT_STRIP),
    ("scan", graph::LASER_SCAN),
    ("tf", graph::TF_MESSAGE),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_schema_holds_every_nested_type_once() {
        let s = ros2msg_schema(&graph::OCCUPANCY_GRID).unwrap();
        assert!(s.starts_with("std_msgs/Header header\n"));
        for t in ["std_msgs/Header", "builtin_interfaces/Time", "nav_msgs/MapMetaData", "geometry_msgs/Pose"] {
            assert_eq!(s.matches(&format!("MSG: {t}\n")).count(), 1, "{t} in\n{s}");
        }
        let tf = ros2msg_schema(&graph::TF_MESSAGE).unwrap();
        assert!(tf.contains("MSG: geometry_msgs/TransformStamped\n") && tf.contains("MSG: geometry_msgs/Vector3\n"));
        assert!(ros2msg_schema(&graph::FRONT_STRIP).unwrap().contains("MSG: std_msgs/Header\n"));
    }
}
