//! The fleet in Foxglove: each robot's newest tile drawn where its site
//! transform puts it, and the robots' status, on a Foxglove WebSocket server
//! (the robot's own view, `tilt3d-viz`, supplies the conversions).
//!
//! | topic | schema | what |
//! | --- | --- | --- |
//! | `/fleet/<robot>/elevation` | `foxglove.Grid` | the robot's newest tile's elevation, metres, frame `site` |
//! | `/fleet/<robot>/obstacle` | `foxglove.Grid` | its obstacle memory 0…9 (Eq. 14), frame `site` |
//! | `/fleet/robots` | JSON | the server's report (`robots.json`), once a second |

use std::sync::Arc;

use foxglove::messages::{Grid, Pose, Quaternion, Vector3};
use foxglove::{Channel, Context, RawChannel};
use tilt3d_config::GridConfig;
use tilt3d_shared_types::GridTile;
use tilt3d_viz::convert::{StampClock, tile_grids};
use tilt3d_viz::recording::LiveServer;

use crate::site::SiteTransform;

/// The frame the fleet draws in.
pub const SITE_FRAME: &str = "site";
/// Topic of the robots' status.
pub const STATUS_TOPIC: &str = "/fleet/robots";

/// Why the view could not start.
#[derive(Debug, thiserror::Error)]
pub enum ViewError {
    #[error("fleet view {bind:?}: {detail}")]
    Bind { bind: String, detail: String },
}

struct RobotChannels {
    elevation: Channel<Grid>,
    obstacle: Channel<Grid>,
}

/// The server and its channels.
pub struct FleetView {
    _ctx: Arc<Context>,
    server: LiveServer,
    robots: Vec<RobotChannels>,
    status: Arc<RawChannel>,
    grid: GridConfig,
    clock: StampClock,
}

impl FleetView {
    /// Serves on `bind` (`host:port`, port 0 = any free one) a channel pair
    /// for each of `ids`.
    pub fn start(bind: &str, ids: &[&str], cell_m: f64, height_step_m: f64) -> Result<Self, ViewError> {
        let err = |detail: String| ViewError::Bind { bind: bind.to_string(), detail };
        let (host, port) = bind.rsplit_once(':').ok_or_else(|| err("not host:port".into()))?;
        let port: u16 = port.parse().map_err(|_| err("not host:port".into()))?;
        let ctx = Context::new();
        let robots = ids
            .iter()
            .map(|id| RobotChannels {
                elevation: ctx.channel_builder(format!("/fleet/{id}/elevation")).build(),
                obstacle: ctx.channel_builder(format!("/fleet/{id}/obstacle")).build(),
            })
            .collect();
        let status = ctx
            .channel_builder(STATUS_TOPIC)
            .message_encoding("json")
            .schema(foxglove::Schema::new("tilt3d.FleetReport", "jsonschema", br#"{"type":"object"}"#.to_vec()))
            .build_raw()
            .map_err(|e| err(e.to_string()))?;
        let server = LiveServer::start(&ctx, host, port).map_err(|e| err(e.to_string()))?;
        let grid = GridConfig { cell_m, height_step_m, ..GridConfig::default() };
        Ok(Self { _ctx: ctx, server, robots, status, grid, clock: StampClock::measure() })
    }

    /// `host:port` it listens on.
    pub fn addr(&self) -> &str {
        self.server.addr()
    }

    /// Robot `index`'s tile, placed by `site`.
    pub fn log_tile(&self, index: usize, tile: &GridTile, site: &SiteTransform) {
        let Some(ch) = self.robots.get(index) else { return };
        let mut g = tile_grids(tile, &self.grid, &self.clock);
        // The tile's corner and axes in the site frame (a rotation about z).
        let cell = self.grid.cell_m;
        let (x, y) = site.to_site(f64::from(tile.origin_m) * cell, f64::from(tile.origin_n) * cell);
        let half = site.heading_deg.to_radians() / 2.0;
        let pose = Pose {
            position: Some(Vector3 { x, y, z: 0.0 }),
            orientation: Some(Quaternion { x: 0.0, y: 0.0, z: half.sin(), w: half.cos() }),
        };
        for (layer, channel) in [(&mut g.elevation, &ch.elevation), (&mut g.obstacle, &ch.obstacle)] {
            layer.frame_id = SITE_FRAME.to_string();
            layer.pose = Some(pose);
            channel.log(layer);
        }
    }

    /// The server's report as JSON text.
    pub fn log_status(&self, json: &str) {
        self.status.log(json.as_bytes());
    }

    pub fn stop(self) {
        self.server.stop();
    }
}
