//! The fleet server's loop: tiles in from Zenoh, the site map, status,
//! region queries, exports.
//!
//! Tiles are checked and merged in the subscriber's callback, under one
//! mutex shared with the loop (no queue to overflow, nothing copied but the
//! 30 kB tile out of the received buffer). Whatever is refused is counted by
//! reason: another encoding, another wire version, another type, a wrong
//! size, a robot that is not in the configuration.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use serde::Serialize;
use tilt3d_bridge::wire::{self, DecodeError};
use tilt3d_shared_types::GridTile;
use zenoh::Wait as _;
use zenoh::bytes::{Encoding, ZBytes};
use zenoh::handlers::RingChannel;
use zenoh::sample::Sample;

use crate::config::FleetConfig;
use crate::merge::SiteMap;
use crate::robots::RobotTracker;
use crate::site::SiteTransform;
use crate::view::FleetView;

/// The key the server's status goes out on (JSON, once a second).
pub const STATUS_KEY: &str = "tilt3d/fleet/robots";
/// The region queryable: `tilt3d/fleet/map?region=x0,y0,x1,y1` (site metres).
pub const MAP_KEY: &str = "tilt3d/fleet/map";

/// Why the server stopped.
#[derive(Debug, thiserror::Error)]
pub enum FleetError {
    #[error(transparent)]
    Session(#[from] tilt3d_bridge::session::SessionError),
    #[error("Zenoh {what} on {key:?}: {detail}")]
    Declare { what: &'static str, key: String, detail: String },
    #[error(transparent)]
    View(#[from] crate::view::ViewError),
    #[error("writing the fleet map into {dir}: {detail}")]
    Export { dir: PathBuf, detail: String },
}

/// Samples refused, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Refusals {
    pub not_ours: u64,
    pub wrong_version: u64,
    pub wrong_type: u64,
    pub wrong_size: u64,
    pub unknown_robot: u64,
}

impl Refusals {
    fn count(&mut self, e: &DecodeError) {
        match e {
            DecodeError::NotOurs { .. } => self.not_ours += 1,
            DecodeError::WrongVersion { .. } => self.wrong_version += 1,
            DecodeError::WrongType { .. } => self.wrong_type += 1,
            DecodeError::WrongSize { .. } => self.wrong_size += 1,
        }
    }

    pub fn total(&self) -> u64 {
        self.not_ours + self.wrong_version + self.wrong_type + self.wrong_size + self.unknown_robot
    }
}

/// What the callback and the loop share.
struct Fleet {
    map: SiteMap,
    robots: RobotTracker,
    sites: Vec<SiteTransform>,
    refused: Refusals,
    started: Instant,
    /// The robot that sent the newest tile (its pose goes into meta.json).
    last_pose: [f64; 3],
    same_host: bool,
    view: Option<FleetView>,
}

impl Fleet {
    fn take(&mut self, sample: &Sample) {
        let key = sample.key_expr().as_str();
        let Some(index) = wire::robot_of_key(key).and_then(|id| self.robots.index_of(id)) else {
            self.refused.unknown_robot += 1;
            tracing::debug!(key, "tile from a robot not in the configuration");
            return;
        };
        let encoding = sample.encoding().to_string();
        let bytes = sample.payload().to_bytes();
        let tile: GridTile = match wire::decode(&encoding, &bytes) {
            Ok(t) => t,
            Err(e) => {
                self.refused.count(&e);
                tracing::debug!(key, error = %e, "tile refused");
                return;
            }
        };
        let site = self.sites[index];
        self.map.merge(&tile, &site, self.started.elapsed().as_secs_f64());
        if let Some(v) = &self.view {
            v.log_tile(index, &tile, &site);
        }
        let (x, y) = site.to_site(f64::from(tile.robot_x_mm) * 1e-3, f64::from(tile.robot_y_mm) * 1e-3);
        let pose = [x, y, site.heading_to_site(f64::from(tile.robot_heading_cdeg) * 0.01)];
        self.last_pose = pose;
        // CLOCK_MONOTONIC on both sides: meaningful only when the robots run
        // on this host (`--same-host`: tests, benches).
        let now = tilt3d_common::clock::monotonic_ns();
        let latency = (self.same_host && tile.stamp_ns <= now).then(|| now - tile.stamp_ns);
        self.robots.tile(index, tile.seq, self.started.elapsed().as_secs_f64(), pose, latency);
    }
}

impl Fleet {
    /// The report as JSON text (`robots.json`, the status key, the view).
    fn report(&self, regions_served: u64, regions_refused: u64) -> String {
        serde_json::to_string_pretty(&FleetReport {
            uptime_s: self.started.elapsed().as_secs_f64(),
            tiles_merged: self.map.tiles_merged,
            refused: self.refused,
            regions_served,
            regions_refused,
            robots: &self.robots,
        })
        .unwrap_or_default()
    }

    /// The report after marking the robots silent that have been.
    fn checked_report(&mut self, regions_served: u64, regions_refused: u64) -> String {
        self.robots.check(self.started.elapsed().as_secs_f64());
        self.report(regions_served, regions_refused)
    }
}

/// The server's report (`robots.json`, the status key, the log at exit).
#[derive(Debug, Clone, Serialize)]
pub struct FleetReport<'a> {
    pub uptime_s: f64,
    pub tiles_merged: u64,
    pub refused: Refusals,
    pub regions_served: u64,
    pub regions_refused: u64,
    #[serde(flatten)]
    pub robots: &'a RobotTracker,
}

fn lock(f: &Mutex<Fleet>) -> MutexGuard<'_, Fleet> {
    // A panic in the callback would poison it; the map is still consistent
    // cell by cell, so the server carries on with it.
    f.lock().unwrap_or_else(|p| p.into_inner())
}

/// How this run differs from the file.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunOptions {
    /// The robots run on this host: record each tile's mapper → fleet latency
    /// (both stamps CLOCK_MONOTONIC).
    pub same_host: bool,
}

/// Runs until SIGINT/SIGTERM; writes the export, `map.png` and `robots.json`
/// into `out_dir` periodically and at exit.
pub fn run(cfg: &FleetConfig, config_path: Option<&Path>, opts: RunOptions) -> Result<(), FleetError> {
    let out_dir = tilt3d_config::resolve_relative(config_path, &cfg.out_dir);
    let session = tilt3d_bridge::session::open(&cfg.zenoh, config_path)?;
    let ids: Vec<&str> = cfg.robots.iter().map(|r| r.id.as_str()).collect();
    let view = if cfg.view_bind.is_empty() {
        None
    } else {
        let v = FleetView::start(&cfg.view_bind, &ids, cfg.cell_m, cfg.height_step_m)?;
        tracing::info!(url = %format!("ws://{}", v.addr()), "fleet view (Foxglove) listening");
        Some(v)
    };
    let fleet = Arc::new(Mutex::new(Fleet {
        map: SiteMap::new(cfg.cell_m, cfg.height_step_m),
        robots: RobotTracker::new(cfg.robots.iter().map(|r| r.id.as_str()), cfg.silent_after_s),
        sites: cfg.robots.iter().map(|r| r.transform()).collect(),
        refused: Refusals::default(),
        started: Instant::now(),
        last_pose: [0.0; 3],
        same_host: opts.same_host,
        view,
    }));
    let key = wire::tile().key_all_robots();
    let f = Arc::clone(&fleet);
    let _tiles = session
        .declare_subscriber(&key)
        .callback(move |sample| lock(&f).take(&sample))
        .wait()
        .map_err(|e| FleetError::Declare { what: "subscriber", key: key.clone(), detail: e.to_string() })?;
    let queries = session
        .declare_queryable(MAP_KEY)
        .with(RingChannel::new(16))
        .wait()
        .map_err(|e| FleetError::Declare { what: "queryable", key: MAP_KEY.into(), detail: e.to_string() })?;
    let status = session
        .declare_publisher(STATUS_KEY)
        .encoding(Encoding::APPLICATION_JSON)
        .wait()
        .map_err(|e| FleetError::Declare { what: "publisher", key: STATUS_KEY.into(), detail: e.to_string() })?;
    tracing::info!(%key, robots = cfg.robots.len(), out = %out_dir.display(), "fleet server running");

    let tile_encoding = Encoding::from(wire::encoding_of::<GridTile>());
    let (mut regions_served, mut regions_refused) = (0u64, 0u64);
    let mut last_status = Instant::now();
    let mut last_export = Instant::now();
    let mut cut = Box::new(<GridTile as bytemuck::Zeroable>::zeroed());
    while !tilt3d_common::signals::termination_requested() {
        match queries.recv_timeout(Duration::from_millis(100)) {
            Ok(Some(q)) => {
                let region = q.parameters().get("region").unwrap_or("").to_string();
                let f = lock(&fleet);
                match f.map.region_tiles(&region, cfg.max_region_tiles) {
                    Ok(origins) => {
                        // One reply: the region's tiles back to back, each a
                        // GridTile as the robots send them.
                        let mut payload = Vec::with_capacity(origins.len() * core::mem::size_of::<GridTile>());
                        for (i, &(m0, n0)) in origins.iter().enumerate() {
                            f.map.cut(m0, n0, &mut cut);
                            cut.seq = i as u64;
                            payload.extend_from_slice(bytemuck::bytes_of(&*cut));
                        }
                        drop(f);
                        regions_served += 1;
                        if let Err(e) = q.reply(MAP_KEY, ZBytes::from(payload)).encoding(tile_encoding.clone()).wait() {
                            tracing::warn!(error = %e, "cannot reply to a region query");
                        }
                    }
                    Err(e) => {
                        drop(f);
                        regions_refused += 1;
                        let _ = q.reply_err(ZBytes::from(e.to_string())).wait();
                    }
                }
            }
            Ok(None) => {}
            Err(e) => {
                tracing::error!(error = %e, "the region queryable failed");
                break;
            }
        }
        let now = Instant::now();
        if now.duration_since(last_status) >= Duration::from_secs(1) {
            last_status = now;
            let text = {
                let mut f = lock(&fleet);
                let text = f.checked_report(regions_served, regions_refused);
                let t = f.started.elapsed().as_secs_f64();
                f.map.age(t, cfg.forget_period_s);
                if let Some(v) = &f.view {
                    v.log_status(&text);
                }
                text
            };
            if let Err(e) = status.put(text).wait() {
                tracing::debug!(error = %e, "status not sent");
            }
        }
        if cfg.export_period_s > 0.0 && now.duration_since(last_export).as_secs_f64() >= cfg.export_period_s {
            last_export = now;
            // The report first: write_outputs takes the lock itself.
            let text = lock(&fleet).report(regions_served, regions_refused);
            if let Err(e) = write_outputs(&fleet, &out_dir, &text) {
                tracing::warn!(error = %e, "periodic fleet export failed");
            }
        }
    }
    drop(_tiles);
    let text = lock(&fleet).checked_report(regions_served, regions_refused);
    let written = write_outputs(&fleet, &out_dir, &text);
    if let Some(v) = lock(&fleet).view.take() {
        v.stop();
    }
    if let Err(e) = session.close().wait() {
        tracing::warn!(error = %e, "closing the Zenoh session");
    }
    written
}

/// The export (staged, swapped in whole), its picture and `robots.json`.
fn write_outputs(fleet: &Mutex<Fleet>, out_dir: &Path, report: &str) -> Result<(), FleetError> {
    let err =
        |dir: &Path, e: &dyn std::fmt::Display| FleetError::Export { dir: dir.to_path_buf(), detail: e.to_string() };
    tilt3d_files::ensure_dir(out_dir).map_err(|e| err(out_dir, &e))?;
    let map_dir = out_dir.join("map");
    let staged = tilt3d_files::StagedDir::begin(&map_dir).map_err(|e| err(&map_dir, &e))?;
    {
        let f = lock(fleet);
        f.map
            .export(staged.path(), tilt3d_common::clock::monotonic_ns(), f.last_pose)
            .map_err(|e| err(&map_dir, &e))?;
    }
    staged.commit().map_err(|e| err(&map_dir, &e))?;
    tilt3d_files::write_atomic(&out_dir.join("robots.json"), report.as_bytes()).map_err(|e| err(out_dir, &e))?;
    let png = out_dir.join("map.png");
    tilt3d_render::render_export_dir(&map_dir, &png, Some("fleet")).map_err(|e| err(&png, &e))?;
    Ok(())
}
