//! The fleet server's configuration file (TOML): its Zenoh link, where it
//! writes, and the robots it takes, each with its site transform.
//!
//! ```toml
//! out_dir = "fleet-out"
//! export_period_s = 10.0
//! silent_after_s = 2.0
//!
//! [zenoh]
//! mode = "router"
//! listen = ["tcp/0.0.0.0:7447"]
//!
//! [[robot]]
//! id = "robot-a"
//! site = [0.0, 0.0, 0.0]      # x_m, y_m, heading_deg of its map frame
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use tilt3d_config::{ConfigError, GridConfig, Validate, Violations, ZenohLink, ZenohMode, check_robot_id};

use crate::site::SiteTransform;

/// Most robots one server takes.
pub const MAX_ROBOTS: usize = 64;

/// One robot of the fleet.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotEntry {
    /// Its `bridge.robot_id`.
    pub id: String,
    /// Its map frame in the site frame: x_m, y_m, heading_deg.
    pub site: [f64; 3],
}

impl RobotEntry {
    pub fn transform(&self) -> SiteTransform {
        SiteTransform::new(self.site[0], self.site[1], self.site[2])
    }
}

/// The whole file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FleetConfig {
    pub zenoh: ZenohLink,
    /// Where the merged map export, `map.png` and `robots.json` go
    /// (relative to the config file).
    pub out_dir: PathBuf,
    /// Write the export this often while running (and always at exit); 0 = only at exit.
    pub export_period_s: f64,
    /// A robot with no tile for this long is shown as silent.
    pub silent_after_s: f64,
    /// Eq. 14's forgetting where no tile arrives: every period, −1 on the
    /// obstacle memory of each site block no robot has mapped for a period
    /// (`merge::SiteMap::age`); 0 = keep everything as last seen.
    pub forget_period_s: f64,
    /// Most 100 × 100-cell tiles one region query returns.
    pub max_region_tiles: u32,
    /// The Foxglove live view of the fleet (`host:port`, port 0 = any free
    /// one; `""` = none): each robot's newest tile in the site frame and the
    /// robots' status (`view.rs`).
    pub view_bind: String,
    /// The robots' grid (cell size, height step): tiles carry cell indices,
    /// so it must be the robots' `[grid]`.
    pub cell_m: f64,
    pub height_step_m: f64,
    #[serde(rename = "robot")]
    pub robots: Vec<RobotEntry>,
}

impl Default for FleetConfig {
    fn default() -> Self {
        let g = GridConfig::default();
        Self {
            zenoh: ZenohLink {
                mode: ZenohMode::Router,
                listen: vec!["tcp/0.0.0.0:7447".into()],
                ..ZenohLink::default()
            },
            out_dir: PathBuf::from("fleet-out"),
            export_period_s: 10.0,
            silent_after_s: 2.0,
            forget_period_s: tilt3d_config::FlatnessConfig::default().forget_period_s,
            max_region_tiles: 64,
            view_bind: "127.0.0.1:8766".to_string(),
            cell_m: g.cell_m,
            height_step_m: g.height_step_m,
            robots: Vec::new(),
        }
    }
}

impl Validate for FleetConfig {
    fn validate(&self, v: &mut Violations) {
        v.section("zenoh", |v| self.zenoh.validate(v));
        v.range("export_period_s", self.export_period_s, 0.0, 3600.0);
        v.range("silent_after_s", self.silent_after_s, 0.1, 600.0);
        v.range("forget_period_s", self.forget_period_s, 0.0, 3600.0);
        v.range("max_region_tiles", f64::from(self.max_region_tiles), 1.0, 4096.0);
        let bind_ok = self.view_bind.is_empty()
            || self.view_bind.rsplit_once(':').is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok());
        if !bind_ok {
            v.push("view_bind", format!("{:?} is not host:port (or \"\" for no view)", self.view_bind));
        }
        // Loose bounds: a typo cannot make a grid nobody has.
        v.range("cell_m", self.cell_m, 0.005, 1.0);
        v.range("height_step_m", self.height_step_m, 0.001, 0.5);
        if self.robots.is_empty() {
            v.push("robot", "no [[robot]] entries: the server would take nobody's tiles");
        }
        if self.robots.len() > MAX_ROBOTS {
            v.push("robot", format!("{} robots; at most {MAX_ROBOTS}", self.robots.len()));
        }
        for (i, r) in self.robots.iter().enumerate() {
            let key = format!("robot[{i}]");
            if let Err(why) = check_robot_id(&r.id) {
                v.push(&format!("{key}.id"), why);
            }
            if self.robots[..i].iter().any(|o| o.id == r.id) {
                v.push(&format!("{key}.id"), format!("{:?} is listed twice", r.id));
            }
            let [x, y, h] = r.site;
            if let Err(e) = tilt3d_config::limits::check_world_xy(&format!("{key}.site"), x, y) {
                v.push(&format!("{key}.site"), e);
            }
            v.range(&format!("{key}.site heading_deg"), h, -360.0, 360.0);
        }
    }
}

impl FleetConfig {
    /// Reads, parses and validates the file; errors name the file and key.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| ConfigError::Read { path: path.to_path_buf(), message: e.to_string() })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let mut cfg: Self = toml::from_str(text)
            .map_err(|e| ConfigError::Parse { origin: origin.to_string(), message: e.to_string() })?;
        // A [zenoh] section without `mode` would take the robot side's
        // default (peer); the server's is router, section or not.
        let mode_given = toml::from_str::<toml::Table>(text)
            .ok()
            .and_then(|t| t.get("zenoh").and_then(|z| z.as_table()).map(|z| z.contains_key("mode")))
            .unwrap_or(false);
        if !mode_given {
            cfg.zenoh.mode = ZenohMode::Router;
        }
        cfg.validated(origin)
    }

    /// Runs [`Validate`] (after command-line overrides too); violations
    /// become an error naming `origin` and each key.
    pub fn validated(self, origin: &str) -> Result<Self, ConfigError> {
        let mut v = Violations::default();
        self.validate(&mut v);
        v.into_result(origin)?;
        Ok(self)
    }

    pub fn robot(&self, id: &str) -> Option<&RobotEntry> {
        self.robots.iter().find(|r| r.id == id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO: &str =
        "[[robot]]\nid = \"a\"\nsite = [0.0, 0.0, 0.0]\n[[robot]]\nid = \"b\"\nsite = [30.0, 5.0, 90.0]\n";

    #[test]
    fn a_two_robot_file_loads_with_router_defaults() {
        let c = FleetConfig::from_toml_str(TWO, "fleet.toml").unwrap();
        assert_eq!(c.zenoh.mode, ZenohMode::Router);
        assert_eq!(c.robots.len(), 2);
        assert_eq!(c.robot("b").unwrap().site, [30.0, 5.0, 90.0]);
        assert!(c.robot("c").is_none());
        let partial = format!("[zenoh]\nlisten = [\"tcp/127.0.0.1:7000\"]\n{TWO}");
        assert_eq!(FleetConfig::from_toml_str(&partial, "f").unwrap().zenoh.mode, ZenohMode::Router);
        let peer = format!("[zenoh]\nmode = \"peer\"\n{TWO}");
        assert_eq!(FleetConfig::from_toml_str(&peer, "f").unwrap().zenoh.mode, ZenohMode::Peer);
    }

    #[test]
    fn the_shipped_example_loads() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/fleet.example.toml");
        let c = FleetConfig::load(&p).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(c.robots.len(), 2);
        assert_eq!(c, FleetConfig { robots: c.robots.clone(), out_dir: c.out_dir.clone(), ..FleetConfig::default() });
    }

    #[test]
    fn bad_entries_are_named() {
        for (text, names) in [
            ("", "robot"),
            ("[[robot]]\nid = \"a/b\"\nsite = [0.0, 0.0, 0.0]\n", "robot[0].id"),
            (
                "[[robot]]\nid = \"a\"\nsite = [0.0, 0.0, 0.0]\n[[robot]]\nid = \"a\"\nsite = [1.0, 0.0, 0.0]\n",
                "robot[1].id",
            ),
            ("[[robot]]\nid = \"a\"\nsite = [1e9, 0.0, 0.0]\n", "robot[0].site"),
            ("[[robot]]\nid = \"a\"\nsite = [0.0, 0.0]\n", "site"),
            ("view_bind = \"8766\"\n[[robot]]\nid = \"a\"\nsite = [0.0, 0.0, 0.0]\n", "view_bind"),
            ("silent_after = 1.0\n[[robot]]\nid = \"a\"\nsite = [0.0, 0.0, 0.0]\n", "silent_after"),
            (
                "[zenoh]\nlisten = [\"udp/0.0.0.0:7447\"]\n[[robot]]\nid = \"a\"\nsite = [0.0, 0.0, 0.0]\n",
                "zenoh.listen[0]",
            ),
        ] {
            let err = FleetConfig::from_toml_str(text, "fleet.toml").unwrap_err().to_string();
            assert!(err.contains(names), "{names}: {err}");
            assert!(err.contains("fleet.toml"), "{err}");
        }
    }
}
