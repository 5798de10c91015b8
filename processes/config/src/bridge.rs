//! `[bridge]`: the group's streams beyond this computer, over Zenoh
//! (`tilt3d-bridge`, README "Beyond one robot").

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::ros2::Ros2Config;
use crate::validate::{Validate, Violations};

/// A Zenoh session's role (the `mode` of Zenoh's own configuration).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ZenohMode {
    /// Talks to other peers directly and through routers (Zenoh's default).
    #[default]
    Peer,
    /// Talks only through the router(s) it connects to.
    Client,
    /// Routes for others (the fleet server's choice).
    Router,
}

impl ZenohMode {
    /// The value of Zenoh's `mode` key.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Peer => "peer",
            Self::Client => "client",
            Self::Router => "router",
        }
    }
}

/// Where a Zenoh session connects and listens. Shared by the bridge and the
/// fleet server so both read the same keys.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohLink {
    pub mode: ZenohMode,
    /// Zenoh locators to connect to, e.g. `"tcp/192.168.1.10:7447"`.
    pub connect: Vec<String>,
    /// Zenoh locators to listen on, e.g. `"tcp/0.0.0.0:7447"`.
    pub listen: Vec<String>,
    /// Multicast scouting (finds peers on the LAN without `connect`); off so
    /// that nothing joins a session it was not pointed at.
    pub multicast_scouting: bool,
    /// A Zenoh configuration file (JSON5) applied first: access control
    /// (`access_control`), user/password authentication
    /// (`transport/auth/usrpwd`), anything this build of Zenoh offers. The keys above are set on top of it. Relative to the config
    /// file; empty = none.
    pub zenoh_config: PathBuf,
}

impl Default for ZenohLink {
    fn default() -> Self {
        Self {
            mode: ZenohMode::Peer,
            connect: Vec::new(),
            listen: Vec::new(),
            multicast_scouting: false,
            zenoh_config: PathBuf::new(),
        }
    }
}

impl Validate for ZenohLink {
    fn validate(&self, v: &mut Violations) {
        for (key, list) in [("connect", &self.connect), ("listen", &self.listen)] {
            for (i, l) in list.iter().enumerate() {
                if let Err(why) = check_locator(l) {
                    v.push(&format!("{key}[{i}]"), format!("{l:?} {why}"));
                }
            }
        }
        if self.mode == ZenohMode::Client && self.connect.is_empty() {
            v.push("connect", "mode \"client\" needs at least one router to connect to");
        }
    }
}

/// A locator is `<protocol>/<address>`; only the transport this build has
/// (TCP) is accepted, so a typo or a transport the binary lacks (TLS, QUIC,
/// UDP) is named at start-up, not found out by silence.
pub fn check_locator(l: &str) -> Result<(), &'static str> {
    let (proto, addr) = l.split_once('/').ok_or("is not <protocol>/<host>:<port>")?;
    if proto != "tcp" {
        return Err("uses a transport this build does not have (only tcp)");
    }
    let (host, port) = addr.split('#').next().unwrap_or("").rsplit_once(':').ok_or("has no :<port>")?;
    if host.is_empty() || port.parse::<u16>().is_err() {
        return Err("is not <protocol>/<host>:<port>");
    }
    Ok(())
}

/// Forwarding rates per stream, Hz; 0 = not bridged: a link to a laptop is
/// not shared memory. A sample that comes sooner than 1/rate after the last
/// one forwarded on its key waits for the next opening, and a newer one
/// replaces it (latest value: the newest state always goes out, the last of
/// a run too); each replaced one is counted (`dropped_rate_<stream>`).
/// Heartbeats are limited per process and dropped, not held.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeRates {
    /// Local map tiles (30 056 B each; one per scan on the robot).
    pub tile_hz: f64,
    /// Front-strip verdicts (48 B; 25 Hz).
    pub flatness_hz: f64,
    /// Poses (104 B; 100 Hz).
    pub pose_hz: f64,
    /// Turntable states (56 B; 200 Hz).
    pub turntable_hz: f64,
    /// Heartbeats, per process (832 B; 2 Hz each).
    pub heartbeat_hz: f64,
    /// Raw scans (864 B; 25 Hz). Off by default: most links want the map.
    pub scan_hz: f64,
}

impl Default for BridgeRates {
    fn default() -> Self {
        Self { tile_hz: 5.0, flatness_hz: 25.0, pose_hz: 10.0, turntable_hz: 0.0, heartbeat_hz: 2.0, scan_hz: 0.0 }
    }
}

impl Validate for BridgeRates {
    fn validate(&self, v: &mut Violations) {
        for (key, hz) in [
            ("tile_hz", self.tile_hz),
            ("flatness_hz", self.flatness_hz),
            ("pose_hz", self.pose_hz),
            ("turntable_hz", self.turntable_hz),
            ("heartbeat_hz", self.heartbeat_hz),
            ("scan_hz", self.scan_hz),
        ] {
            v.range(key, hz, crate::limits::RATE_HZ.0, crate::limits::RATE_HZ.1);
        }
    }
}

/// `tilt3d-bridge`: an optional process of the group.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeConfig {
    /// This robot's id: the second segment of every key (`tilt3d/<robot_id>/…`).
    pub robot_id: String,
    pub zenoh: ZenohLink,
    pub rates: BridgeRates,
    /// Serve turntable commands from Zenoh (`tilt3d/<robot_id>/turntable/command`)
    /// through the group's command service, with the same limits and
    /// refusals as a local command. Off by default: who may move the
    /// scanner is decided in Zenoh's access control first.
    pub commands: bool,
    /// The map as a ROS 2 node on `rmw_zenoh` (off by default).
    pub ros2: Ros2Config,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            robot_id: "robot".to_string(),
            zenoh: ZenohLink::default(),
            rates: BridgeRates::default(),
            commands: false,
            ros2: Ros2Config::default(),
        }
    }
}

/// Longest robot id (a key segment; it is also stored in fixed-size names).
pub const ROBOT_ID_MAX: usize = 32;

/// A robot id is one Zenoh key segment of ASCII letters, digits, `_` or `-`:
/// no `/`, `*`, `$` or `?` that would change what a key expression matches.
pub fn check_robot_id(id: &str) -> Result<(), String> {
    if id.is_empty() || id.len() > ROBOT_ID_MAX {
        return Err(format!("{id:?} must be 1 to {ROBOT_ID_MAX} characters"));
    }
    if !id.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-') {
        return Err(format!("{id:?} must be ASCII letters, digits, '_' or '-'"));
    }
    Ok(())
}

impl Validate for BridgeConfig {
    fn validate(&self, v: &mut Violations) {
        if let Err(why) = check_robot_id(&self.robot_id) {
            v.push("robot_id", why);
        }
        v.section("zenoh", |v| self.zenoh.validate(v));
        v.section("rates", |v| self.rates.validate(v));
        v.section("ros2", |v| self.ros2.validate(v));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::RobotConfig;

    #[test]
    fn bridge_section_parses_and_bad_values_are_named() {
        let c = RobotConfig::from_toml_str(
            "[bridge]\nrobot_id = \"r2\"\ncommands = true\n[bridge.zenoh]\nmode = \"client\"\n\
             connect = [\"tcp/10.0.0.1:7447\"]\n[bridge.rates]\nscan_hz = 5.0\n",
            "robot.toml",
        )
        .unwrap();
        assert_eq!(c.bridge.robot_id, "r2");
        assert_eq!(c.bridge.zenoh.mode, ZenohMode::Client);
        assert_eq!(c.bridge.rates.scan_hz, 5.0);
        assert_eq!(c.bridge.rates.tile_hz, 5.0, "unset keys keep their defaults");
        assert!(c.bridge.commands);

        let err = RobotConfig::from_toml_str(
            "[bridge]\nrobot_id = \"a/b\"\n[bridge.zenoh]\nmode = \"client\"\nlisten = [\"udp/1.2.3.4:7447\", \"tcp/h\"]\n\
             [bridge.rates]\ntile_hz = -1.0\n",
            "robot.toml",
        )
        .unwrap_err()
        .to_string();
        for key in [
            "bridge.robot_id",
            "bridge.zenoh.listen[0]",
            "bridge.zenoh.listen[1]",
            "bridge.zenoh.connect",
            "bridge.rates.tile_hz",
        ] {
            assert!(err.contains(key), "{key} not named in: {err}");
        }
        let err = RobotConfig::from_toml_str("[bridge.rates]\ntile_rate = 1.0\n", "robot.toml").unwrap_err();
        assert!(err.to_string().contains("tile_rate"), "{err}");
        let err = RobotConfig::from_toml_str("[bridge.zenoh]\nmode = \"mesh\"\n", "robot.toml").unwrap_err();
        assert!(err.to_string().contains("mesh"), "{err}");
    }

    #[test]
    fn locators_need_a_known_transport_a_host_and_a_port() {
        for good in ["tcp/127.0.0.1:7447", "tcp/[::1]:0", "tcp/fleet.example.org:7447", "tcp/h:1#iface=eth0"] {
            assert_eq!(check_locator(good), Ok(()), "{good}");
        }
        for bad in
            ["127.0.0.1:7447", "udp/1.2.3.4:7447", "tcp/:7447", "tcp/host", "tcp/host:99999", "quic/h:1", "tls/h:1"]
        {
            assert!(check_locator(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn robot_ids_cannot_widen_a_key_expression() {
        assert!(check_robot_id("robot-1_b").is_ok());
        for bad in ["", "a/b", "*", "**", "r$1", "a?b", &"x".repeat(33)] {
            assert!(check_robot_id(bad).is_err(), "{bad}");
        }
    }
}
