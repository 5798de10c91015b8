//! How a ROS 2 node on `rmw_zenoh` (Jazzy) appears on Zenoh: the data key of
//! each topic, the liveliness tokens that make the node and its publishers
//! visible to `ros2 node list` / `ros2 topic list`, the QoS string inside
//! them, and the attachment every sample carries (docs/ros2.md).

use sha2::{Digest, Sha256};

/// The liveliness tokens' key prefix (rmw_zenoh's admin space).
pub const ADMIN_SPACE: &str = "@ros2_lv";

/// A ROS 2 message type and its RIHS01 hash (REP 2011) for Jazzy.
///
/// The hashes are the ROS 2 Jazzy interface definitions' own; the tests
/// recompute each one with two tools nobody here wrote (`rosbags`' Jazzy
/// type store and `zenoh-ros2-sdk` from `.msg` files) and compare.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RosType {
    /// `package/msg/Name`.
    pub name: &'static str,
    /// `RIHS01_<64 hex digits>`.
    pub hash: &'static str,
}

pub const OCCUPANCY_GRID: RosType = RosType {
    name: "nav_msgs/msg/OccupancyGrid",
    hash: "RIHS01_8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7",
};
pub const LASER_SCAN: RosType = RosType {
    name: "sensor_msgs/msg/LaserScan",
    hash: "RIHS01_64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828",
};
pub const TF_MESSAGE: RosType = RosType {
    name: "tf2_msgs/msg/TFMessage",
    hash: "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
};
/// tilt3d's own verdict message, `deploy/ros2/tilt3d_msgs/msg/FrontStrip.msg`.
pub const FRONT_STRIP: RosType = RosType {
    name: "tilt3d_msgs/msg/FrontStrip",
    hash: "RIHS01_9dc9461498ba98e80f626a253649e42b65498d16a293fd0490b1009f5f91edef",
};

impl RosType {
    /// The DDS type name the type support gives it, which rmw_zenoh keeps in
    /// its keys: `nav_msgs/msg/OccupancyGrid` → `nav_msgs::msg::dds_::OccupancyGrid_`.
    pub fn dds_name(&self) -> String {
        let (package_and_kind, name) = self.name.rsplit_once('/').unwrap_or(("", self.name));
        format!("{}::dds_::{name}_", package_and_kind.replace('/', "::"))
    }
}

/// rmw_zenoh's reliability, durability and depth of an entity.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    pub best_effort: bool,
    /// Keep-last depth.
    pub depth: u32,
}

impl Qos {
    /// `rmw_qos_profile_sensor_data`'s shape: best effort, keep last `depth`.
    pub const fn sensor(depth: u32) -> Self {
        Self { best_effort: true, depth }
    }

    /// Reliable, keep last `depth` (ROS 2's default profile has 10).
    pub const fn reliable(depth: u32) -> Self {
        Self { best_effort: false, depth }
    }

    /// The QoS segment of a liveliness token, as rmw_zenoh's `qos_to_keyexpr`
    /// writes it: `<reliability>:<durability>:<history>,<depth>:<deadline>:<lifespan>:<liveliness>`
    /// with `rmw_qos_*_policy_e` numbers, and every value equal to rmw_zenoh's
    /// default (reliable, volatile, keep last, infinite durations, automatic
    /// liveliness) left empty, so the string round-trips through its parser.
    pub fn key(&self) -> String {
        let reliability = if self.best_effort { "2" } else { "" };
        format!("{reliability}::,{}:,:,:,,", self.depth)
    }
}

/// `/` → `%`: a ROS name inside one key segment; the empty name and `/` are `%`.
pub fn mangle(name: &str) -> String {
    if name.is_empty() || name == "/" { "%".to_string() } else { name.replace('/', "%") }
}

/// The fully qualified name of a topic of node `node` in `namespace`:
/// `~/x` is private to the node, `/x` absolute, `x` relative to the namespace.
pub fn fully_qualified(namespace: &str, node: &str, topic: &str) -> String {
    let ns = namespace.trim_end_matches('/');
    if let Some(private) = topic.strip_prefix("~/") {
        format!("{ns}/{node}/{private}")
    } else if topic.starts_with('/') {
        topic.to_string()
    } else {
        format!("{ns}/{topic}")
    }
}

/// The key a topic's samples are put on: `<domain>/<fqn>/<dds type>/<type hash>`.
pub fn data_key(domain: u32, fqn: &str, ty: &RosType) -> String {
    format!("{domain}/{}/{}/{}", fqn.trim_start_matches('/'), ty.dds_name(), ty.hash)
}

/// Who this node is on the graph: its session and ids.
#[derive(Debug, Clone)]
pub struct NodeIdentity {
    pub domain: u32,
    /// The Zenoh session id (`zid`), as its `Display` writes it.
    pub zid: String,
    pub node_id: u32,
    pub namespace: String,
    pub name: String,
}

/// SROS enclave: none.
const NO_ENCLAVE: &str = "%";

impl NodeIdentity {
    fn prefix(&self, entity_id: u32, kind: &str) -> String {
        format!(
            "{ADMIN_SPACE}/{}/{}/{}/{entity_id}/{kind}/{NO_ENCLAVE}/{}/{}",
            self.domain,
            self.zid,
            self.node_id,
            mangle(&self.namespace),
            mangle(&self.name)
        )
    }

    /// The node's token: `@ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<ns>/<name>`.
    pub fn node_token(&self) -> String {
        self.prefix(self.node_id, "NN")
    }

    /// A publisher's token: the node's fields, then `<topic>/<type>/<hash>/<qos>`.
    pub fn publisher_token(&self, entity_id: u32, fqn: &str, ty: &RosType, qos: Qos) -> String {
        format!("{}/{}/{}/{}/{}", self.prefix(entity_id, "MP"), mangle(fqn), ty.dds_name(), ty.hash, qos.key())
    }
}

/// A publisher's gid: the first 16 bytes of SHA-256 of its liveliness token
/// (unique because the token holds the session id and the entity id; ROS
/// tools only compare gids).
pub fn gid(token: &str) -> [u8; 16] {
    let digest = Sha256::digest(token.as_bytes());
    let mut g = [0u8; 16];
    g.copy_from_slice(&digest[..16]);
    g
}

/// Bytes of the attachment rmw_zenoh sends with every sample.
pub const ATTACHMENT_BYTES: usize = 8 + 8 + 1 + 16;

/// The attachment of one sample, as rmw_zenoh (Jazzy) serialises it with
/// zenoh's `ext` serializer: i64 sequence number, i64 source timestamp (ns,
/// wall clock), then the gid as a sequence: its length (16, one LEB128
/// byte) and 16 bytes. On the stack: nothing allocated per sample.
pub fn attachment(sequence: i64, source_stamp_ns: i64, gid: &[u8; 16]) -> [u8; ATTACHMENT_BYTES] {
    let mut a = [0u8; ATTACHMENT_BYTES];
    a[..8].copy_from_slice(&sequence.to_le_bytes());
    a[8..16].copy_from_slice(&source_stamp_ns.to_le_bytes());
    a[16] = 16;
    a[17..].copy_from_slice(gid);
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_names_become_the_dds_names_rmw_zenoh_keys_carry() {
        assert_eq!(OCCUPANCY_GRID.dds_name(), "nav_msgs::msg::dds_::OccupancyGrid_");
        assert_eq!(TF_MESSAGE.dds_name(), "tf2_msgs::msg::dds_::TFMessage_");
    }

    #[test]
    fn names_resolve_as_rcl_resolves_them() {
        assert_eq!(fully_qualified("/", "tilt3d", "~/costmap"), "/tilt3d/costmap");
        assert_eq!(fully_qualified("/r1", "tilt3d", "~/costmap"), "/r1/tilt3d/costmap");
        assert_eq!(fully_qualified("/r1", "tilt3d", "/tf"), "/tf");
        assert_eq!(fully_qualified("/r1", "tilt3d", "scan"), "/r1/scan");
        assert_eq!(fully_qualified("/", "tilt3d", "scan"), "/scan");
    }

    #[test]
    fn keys_and_tokens_have_rmw_zenohs_segments() {
        // The worked example of rmw_zenoh's design document: std_msgs/String on /chatter.
        let string = RosType {
            name: "std_msgs/msg/String",
            hash: "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
        };
        assert_eq!(
            data_key(0, "/chatter", &string),
            "0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
        let node =
            NodeIdentity { domain: 0, zid: "aabb".into(), node_id: 0, namespace: "/".into(), name: "talker".into() };
        assert_eq!(node.node_token(), "@ros2_lv/0/aabb/0/0/NN/%/%/talker");
        let t = node.publisher_token(10, "/chatter", &string, Qos::reliable(7));
        assert_eq!(
            t,
            "@ros2_lv/0/aabb/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/\
             RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,"
        );
        assert_eq!(t.split('/').count(), 13, "13 segments, as discovery parses them");
        assert_eq!(Qos::sensor(5).key(), "2::,5:,:,:,,");
    }

    #[test]
    fn the_attachment_is_sequence_stamp_and_a_sixteen_byte_gid() {
        let g = gid("@ros2_lv/0/aabb/0/10/MP");
        assert_ne!(g, gid("@ros2_lv/0/aabb/0/11/MP"));
        let a = attachment(3, -1, &g);
        assert_eq!(&a[..8], &3i64.to_le_bytes());
        assert_eq!(&a[8..16], &(-1i64).to_le_bytes());
        assert_eq!(a[16], 16);
        assert_eq!(&a[17..], &g);
    }
}
