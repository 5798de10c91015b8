//! `[bridge.ros2]`: the map as ROS 2 nodes on `rmw_zenoh` see it
//! (README "ROS 2 over Zenoh").

use serde::{Deserialize, Serialize};

use crate::validate::{Validate, Violations};

/// What graded cost a cell gets from the map (docs/system.md §9 decides
/// free against obstacle; this grades the free cells for navigation).
/// Each measure is taken over the robot's footprint around the cell; a
/// measure at its limit makes the cell lethal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TraversabilityConfig {
    /// Steepest slope the robot climbs, degrees (a plane fitted over the footprint).
    pub max_slope_deg: f64,
    /// Highest step between two neighbouring cells the robot rolls over, metres.
    pub max_step_m: f64,
    /// Largest height spread around that plane (RMS) the robot rolls over, metres.
    pub max_roughness_m: f64,
    /// Radius of the footprint the measures are taken over, metres.
    pub footprint_radius_m: f64,
    /// Cost below which a cell is plain free floor (0 in the costmap), in [0, 1):
    /// the 2 cm height steps alone (Eq. 8) make a flat floor look slightly rough.
    pub free_below: f64,
}

impl Default for TraversabilityConfig {
    fn default() -> Self {
        Self { max_slope_deg: 15.0, max_step_m: 0.08, max_roughness_m: 0.03, footprint_radius_m: 0.15, free_below: 0.3 }
    }
}

impl Validate for TraversabilityConfig {
    fn validate(&self, v: &mut Violations) {
        v.range("max_slope_deg", self.max_slope_deg, 1.0, 60.0);
        v.range("max_step_m", self.max_step_m, 0.02, 1.0);
        v.range("max_roughness_m", self.max_roughness_m, 0.005, 0.5);
        // At least one cell each side of the centre (3 cm cells), at most the tile's half.
        v.range("footprint_radius_m", self.footprint_radius_m, 0.03, 1.5);
        v.range("free_below", self.free_below, 0.0, 0.99);
    }
}

/// Publishing rates of the ROS 2 topics, Hz; 0 = not published.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2Rates {
    /// `~/costmap` (`nav_msgs/msg/OccupancyGrid`, 10 kB of cells).
    pub costmap_hz: f64,
    /// `~/elevation` (`nav_msgs/msg/OccupancyGrid`, heights scaled).
    pub elevation_hz: f64,
    /// `~/front_strip` (`tilt3d_msgs/msg/FrontStrip`, the verdict).
    pub front_strip_hz: f64,
    /// `/tf` (`tf2_msgs/msg/TFMessage`: map → odom → base_link → turntable → laser).
    pub tf_hz: f64,
    /// `~/scan` (`sensor_msgs/msg/LaserScan`).
    pub scan_hz: f64,
}

impl Default for Ros2Rates {
    fn default() -> Self {
        Self { costmap_hz: 5.0, elevation_hz: 1.0, front_strip_hz: 25.0, tf_hz: 25.0, scan_hz: 5.0 }
    }
}

impl Validate for Ros2Rates {
    fn validate(&self, v: &mut Violations) {
        for (key, hz) in [
            ("costmap_hz", self.costmap_hz),
            ("elevation_hz", self.elevation_hz),
            ("front_strip_hz", self.front_strip_hz),
            ("tf_hz", self.tf_hz),
            ("scan_hz", self.scan_hz),
        ] {
            v.range(key, hz, crate::limits::RATE_HZ.0, crate::limits::RATE_HZ.1);
        }
    }
}

/// The frame ids of the messages (REP 105 names by default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2Frames {
    /// The costmap's and the elevation layer's frame.
    pub map: String,
    /// The dead-reckoned world frame of the pose (docs/system.md §4).
    pub odom: String,
    /// The robot frame O_r (Eq. 6).
    pub base: String,
    /// The turntable after pan and pitch (Eq. 2 before Trans(d₂, 0, d₁)).
    pub turntable: String,
    /// The scanner frame O₂ (Eq. 1), the `LaserScan`'s frame.
    pub laser: String,
    /// Publish map → odom as the identity: tilt3d's world is its odometry's.
    /// Turn off where a localiser publishes map → odom.
    pub map_to_odom: bool,
}

impl Default for Ros2Frames {
    fn default() -> Self {
        Self {
            map: "map".into(),
            odom: "odom".into(),
            base: "base_link".into(),
            turntable: "turntable".into(),
            laser: "laser".into(),
            map_to_odom: true,
        }
    }
}

impl Validate for Ros2Frames {
    fn validate(&self, v: &mut Violations) {
        for (key, f) in [
            ("map", &self.map),
            ("odom", &self.odom),
            ("base", &self.base),
            ("turntable", &self.turntable),
            ("laser", &self.laser),
        ] {
            // tf2 refuses frame ids with a leading '/', and an empty one names no frame.
            if f.is_empty() || f.starts_with('/') || f.len() > 64 || f.chars().any(|c| c.is_whitespace()) {
                v.push(key, format!("{f:?} must be 1 to 64 characters, no whitespace, no leading '/'"));
            }
        }
    }
}

/// `[bridge.ros2]`: off by default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2Config {
    pub enabled: bool,
    /// `ROS_DOMAIN_ID`: the first segment of every key.
    pub domain_id: u32,
    /// The node's namespace, absolute (`/` = none).
    pub namespace: String,
    /// The node's name; private topics (`~/costmap`) sit under it.
    pub node_name: String,
    pub rates: Ros2Rates,
    pub frames: Ros2Frames,
    pub traversability: TraversabilityConfig,
}

impl Default for Ros2Config {
    fn default() -> Self {
        Self {
            enabled: false,
            domain_id: 0,
            namespace: "/".into(),
            node_name: "tilt3d".into(),
            rates: Ros2Rates::default(),
            frames: Ros2Frames::default(),
            traversability: TraversabilityConfig::default(),
        }
    }
}

/// A ROS 2 name token: a letter or `_` first, then letters, digits and `_`
/// (the rules of rcl's name validation).
fn check_token(t: &str) -> bool {
    let mut c = t.chars();
    c.next().is_some_and(|f| f.is_ascii_alphabetic() || f == '_')
        && c.all(|ch| ch.is_ascii_alphanumeric() || ch == '_')
        && !t.contains("__")
}

/// A ROS 2 namespace: `/` or `/tok/tok…`, no trailing `/`.
pub fn check_namespace(ns: &str) -> Result<(), String> {
    if ns == "/" {
        return Ok(());
    }
    let rest = ns.strip_prefix('/').ok_or_else(|| format!("{ns:?} must start with '/'"))?;
    if rest.split('/').all(check_token) {
        Ok(())
    } else {
        Err(format!("{ns:?} must be '/'-separated tokens of letters, digits and '_', no trailing '/'"))
    }
}

impl Validate for Ros2Config {
    fn validate(&self, v: &mut Violations) {
        // rmw's limit for DDS domains; rmw_zenoh keeps the same range.
        if self.domain_id > 232 {
            v.push("domain_id", format!("{} must be 0 to 232", self.domain_id));
        }
        if let Err(why) = check_namespace(&self.namespace) {
            v.push("namespace", why);
        }
        if !check_token(&self.node_name) {
            v.push(
                "node_name",
                format!("{:?} must be letters, digits and '_', not starting with a digit", self.node_name),
            );
        }
        v.section("rates", |v| self.rates.validate(v));
        v.section("frames", |v| self.frames.validate(v));
        v.section("traversability", |v| self.traversability.validate(v));
    }
}

#[cfg(test)]
mod tests {
    use crate::RobotConfig;

    #[test]
    fn ros2_section_parses_and_bad_values_are_named() {
        let c = RobotConfig::from_toml_str(
            "[bridge.ros2]\nenabled = true\nnamespace = \"/fleet/r1\"\n[bridge.ros2.rates]\ncostmap_hz = 2.0\n",
            "robot.toml",
        )
        .unwrap();
        assert!(c.bridge.ros2.enabled);
        assert_eq!(c.bridge.ros2.namespace, "/fleet/r1");
        assert_eq!(c.bridge.ros2.rates.costmap_hz, 2.0);
        assert_eq!(c.bridge.ros2.node_name, "tilt3d", "unset keys keep their defaults");

        let err = RobotConfig::from_toml_str(
            "[bridge.ros2]\ndomain_id = 300\nnamespace = \"fleet/\"\nnode_name = \"1x\"\n\
             [bridge.ros2.frames]\nmap = \"/map\"\n[bridge.ros2.traversability]\nmax_slope_deg = 90.0\n",
            "robot.toml",
        )
        .unwrap_err()
        .to_string();
        for key in [
            "bridge.ros2.domain_id",
            "bridge.ros2.namespace",
            "bridge.ros2.node_name",
            "bridge.ros2.frames.map",
            "bridge.ros2.traversability.max_slope_deg",
        ] {
            assert!(err.contains(key), "{key} not named in: {err}");
        }
        let err = RobotConfig::from_toml_str("[bridge.ros2]\nnode = \"x\"\n", "robot.toml").unwrap_err();
        assert!(err.to_string().contains("node"), "{err}");
    }

    #[test]
    fn namespaces_follow_ros_name_rules() {
        for good in ["/", "/a", "/robot_1/nav"] {
            assert!(super::check_namespace(good).is_ok(), "{good}");
        }
        for bad in ["", "a", "/a/", "//", "/1a", "/a b", "/a__b"] {
            assert!(super::check_namespace(bad).is_err(), "{bad}");
        }
    }
}
