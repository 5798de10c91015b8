//! The channels of a tilt3d view/recording and their sinks (an MCAP file,
//! the Foxglove WebSocket server), on one explicit Foxglove [`Context`] so
//! several recordings (replay, tests) can live in one process.
//!
//! | topic | schema | what |
//! | --- | --- | --- |
//! | `/tilt3d/scan` | `foxglove.LaserScan` | every scan, frame `scanner` |
//! | `/tilt3d/points` | `foxglove.PointCloud` | accepted (green) and DAF-rejected (red) beams, frame `world`, field `decision` |
//! | `/tilt3d/map/elevation` | `foxglove.Grid` | the local tile's smoothed elevation, metres, NaN = unknown |
//! | `/tilt3d/map/obstacle` | `foxglove.Grid` | the local tile's obstacle memory 0…9, NaN = unknown |
//! | `/tf` | `foxglove.FrameTransforms` | `world → robot` (pose), `robot → pan → scanner` (table) |
//! | `/tilt3d/map/flatness` | JSON ([`FLATNESS_JSON_SCHEMA`]) | the front-strip verdict |
//! | `/tilt3d/raw/*` | `tilt3d-repr-c` | every wire message, bytes as in shared memory (recording.rs contract) |
//!
//! Metadata records: [`CONFIG_METADATA_NAME`] (the robot TOML) and
//! [`CLOCK_METADATA_NAME`] (the monotonic → unix offset of the log times).
//!
//! Log times: each message at its own stamp (scan: `host_receive_stamp_ns`,
//! the others `stamp_ns`; points: the scan's last beam) mapped through the
//! [`StampClock`]. Viz is an observer off the control path: encoding a
//! message allocates (protobuf buffers, grid and cloud bytes), bounded per
//! message; the raw channels copy nothing but the bytes.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use foxglove::messages::{FrameTransforms, Grid, LaserScan, PointCloud};
use foxglove::{Channel, Context, McapCompression, McapWriteOptions, McapWriterHandle, PartialMetadata, RawChannel};
use tilt3d_config::{GridConfig, MountConfig, RobotConfig};
use tilt3d_mapper::ScanReport;
use tilt3d_shared_types::recording::{CONFIG_METADATA_NAME, CONFIG_METADATA_TOML_KEY, RAW_ENCODING};
use tilt3d_shared_types::{FlatnessVerdict, GridTile, PoseStamped, ScanPacket, TurntableState};

use crate::convert::{self, StampClock};
use crate::points;
use crate::raw::RawWire;

/// Topics of the Foxglove-schema channels.
pub mod topics {
    pub const SCAN: &str = "/tilt3d/scan";
    pub const POINTS: &str = "/tilt3d/points";
    pub const ELEVATION: &str = "/tilt3d/map/elevation";
    pub const OBSTACLE: &str = "/tilt3d/map/obstacle";
    pub const TF: &str = "/tf";
    pub const FLATNESS: &str = "/tilt3d/map/flatness";
}

/// Metadata record with the clock offset of the log times.
pub const CLOCK_METADATA_NAME: &str = "tilt3d.clock";
/// Key in [`CLOCK_METADATA_NAME`]: unix ns − CLOCK_MONOTONIC ns, decimal.
pub const CLOCK_METADATA_OFFSET_KEY: &str = "unix_minus_monotonic_ns";

/// JSON schema of the `/tilt3d/map/flatness` messages.
pub const FLATNESS_JSON_SCHEMA: &str = r#"{
  "title": "tilt3d.FlatnessVerdict",
  "description": "Front-strip verdict of the mapper (docs/system.md section 9, Eq. 13-14)",
  "type": "object",
  "properties": {
    "seq": {"type": "integer"},
    "scan_seq": {"type": "integer"},
    "stamp_ns": {"type": "integer", "description": "CLOCK_MONOTONIC"},
    "state": {"type": "string", "enum": ["free", "obstacle", "unknown", "invalid"]},
    "state_code": {"type": "integer"},
    "worst_gradient_cm": {"type": ["number", "null"]},
    "obstacle_cells": {"type": "integer"},
    "unknown_cells": {"type": "integer"},
    "known_cells": {"type": "integer"},
    "degraded": {"type": "boolean"}
  }
}"#;

/// Why a recording or the server could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    #[error("cannot create the recording {path}: {message}")]
    CreateRecording { path: PathBuf, message: String },
    #[error("cannot finish the recording {path}: {message}")]
    FinishRecording { path: PathBuf, message: String },
    #[error("cannot write metadata into {path}: {message}")]
    Metadata { path: PathBuf, message: String },
    #[error("cannot serve Foxglove WebSocket on {addr}: {message}")]
    Serve { addr: String, message: String },
    #[error("channel {topic}: {message}")]
    Channel { topic: String, message: String },
}

/// What was logged and what was refused.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ChannelCounters {
    pub scans: u64,
    pub turntable_states: u64,
    pub poses: u64,
    pub tiles: u64,
    pub verdicts: u64,
    pub point_clouds: u64,
    /// Scans with an unknown unit or beam count: raw bytes kept, no LaserScan.
    pub bad_scans: u64,
    /// Poses with a non-finite field or no Eq. 7 attitude: raw kept, no transform.
    pub bad_poses: u64,
    /// Turntable states with a non-finite angle: raw kept, no transform.
    pub bad_table_states: u64,
}

fn raw_channel<T: RawWire>(ctx: &Arc<Context>) -> Result<Arc<RawChannel>, VizError> {
    ctx.channel_builder(T::TOPIC)
        .message_encoding(RAW_ENCODING)
        .schema(foxglove::Schema::new(T::schema_name(), RAW_ENCODING, T::layout().into_bytes()))
        .build_raw()
        .map_err(|e| VizError::Channel { topic: T::TOPIC.to_string(), message: e.to_string() })
}

/// Every channel of a tilt3d recording, and the conversions from the wire
/// types. Feed it the group's messages in arrival order; it logs each to
/// whatever sinks its context has (MCAP file, WebSocket clients, both).
pub struct VizChannels {
    clock: StampClock,
    grid: GridConfig,
    mount: MountConfig,
    scan: Channel<LaserScan>,
    points: Channel<PointCloud>,
    elevation: Channel<Grid>,
    obstacle: Channel<Grid>,
    tf: Channel<FrameTransforms>,
    flatness: Arc<RawChannel>,
    raw_scan: Arc<RawChannel>,
    raw_table: Arc<RawChannel>,
    raw_pose: Arc<RawChannel>,
    raw_tile: Arc<RawChannel>,
    raw_flatness: Arc<RawChannel>,
    laser: LaserScan,
    counters: ChannelCounters,
}

impl VizChannels {
    /// The channels on `ctx`, for a group running with `cfg`; `clock` maps
    /// the stamps to log times.
    pub fn new(ctx: &Arc<Context>, cfg: &RobotConfig, clock: StampClock) -> Result<Self, VizError> {
        let flatness = ctx
            .channel_builder(topics::FLATNESS)
            .message_encoding("json")
            .schema(foxglove::Schema::new("tilt3d.FlatnessVerdict", "jsonschema", FLATNESS_JSON_SCHEMA.as_bytes()))
            .build_raw()
            .map_err(|e| VizError::Channel { topic: topics::FLATNESS.to_string(), message: e.to_string() })?;
        Ok(Self {
            clock,
            grid: cfg.grid,
            mount: cfg.mount,
            scan: ctx.channel_builder(topics::SCAN).build(),
            points: ctx.channel_builder(topics::POINTS).build(),
            elevation: ctx.channel_builder(topics::ELEVATION).build(),
            obstacle: ctx.channel_builder(topics::OBSTACLE).build(),
            tf: ctx.channel_builder(topics::TF).build(),
            flatness,
            raw_scan: raw_channel::<ScanPacket>(ctx)?,
            raw_table: raw_channel::<TurntableState>(ctx)?,
            raw_pose: raw_channel::<PoseStamped>(ctx)?,
            raw_tile: raw_channel::<GridTile>(ctx)?,
            raw_flatness: raw_channel::<FlatnessVerdict>(ctx)?,
            laser: LaserScan::default(),
            counters: ChannelCounters::default(),
        })
    }

    pub fn clock(&self) -> StampClock {
        self.clock
    }

    pub fn counters(&self) -> ChannelCounters {
        self.counters
    }

    fn at(&self, stamp_ns: u64) -> PartialMetadata {
        PartialMetadata { log_time: Some(self.clock.unix_ns(stamp_ns)) }
    }

    /// A scan: raw bytes and the `LaserScan`, logged when the host received it.
    pub fn log_scan(&mut self, s: &ScanPacket) {
        let meta = self.at(s.host_receive_stamp_ns);
        self.raw_scan.log_with_meta(bytemuck::bytes_of(s), meta);
        self.counters.scans += 1;
        match convert::fill_laser_scan(s, &self.clock, &mut self.laser) {
            Ok(()) => self.scan.log_with_meta(&self.laser, meta),
            Err(e) => {
                self.counters.bad_scans += 1;
                tracing::debug!(error = %e, "scan not drawn");
            }
        }
    }

    /// A turntable state: raw bytes and the `robot → pan → scanner` transforms.
    pub fn log_turntable(&mut self, s: &TurntableState) {
        let meta = self.at(s.stamp_ns);
        self.raw_table.log_with_meta(bytemuck::bytes_of(s), meta);
        self.counters.turntable_states += 1;
        match convert::table_transforms(s, &self.mount, &self.clock) {
            Ok(t) => self.tf.log_with_meta(&FrameTransforms { transforms: t.to_vec() }, meta),
            Err(e) => {
                self.counters.bad_table_states += 1;
                tracing::debug!(error = %e, "turntable state not drawn");
            }
        }
    }

    /// A pose: raw bytes and the `world → robot` transform.
    pub fn log_pose(&mut self, p: &PoseStamped) {
        let meta = self.at(p.stamp_ns);
        self.raw_pose.log_with_meta(bytemuck::bytes_of(p), meta);
        self.counters.poses += 1;
        match convert::pose_transform(p, &self.clock) {
            Ok(t) => self.tf.log_with_meta(&FrameTransforms { transforms: vec![t] }, meta),
            Err(e) => {
                self.counters.bad_poses += 1;
                tracing::debug!(error = %e, "pose not drawn");
            }
        }
    }

    /// A map tile: raw bytes and the elevation and obstacle grids.
    pub fn log_tile(&mut self, t: &GridTile) {
        let meta = self.at(t.stamp_ns);
        self.raw_tile.log_with_meta(bytemuck::bytes_of(t), meta);
        self.counters.tiles += 1;
        if self.elevation.has_sinks() || self.obstacle.has_sinks() {
            let g = convert::tile_grids(t, &self.grid, &self.clock);
            self.elevation.log_with_meta(&g.elevation, meta);
            self.obstacle.log_with_meta(&g.obstacle, meta);
        }
    }

    /// A front-strip verdict: raw bytes and the JSON message.
    pub fn log_verdict(&mut self, v: &FlatnessVerdict) {
        let meta = self.at(v.stamp_ns);
        self.raw_flatness.log_with_meta(bytemuck::bytes_of(v), meta);
        self.counters.verdicts += 1;
        if self.flatness.has_sinks() {
            let json = convert::verdict_json(v).to_string();
            self.flatness.log_with_meta(json.as_bytes(), meta);
        }
    }

    /// A mapper report (scan i, delivered with scan i+1): its accepted and
    /// DAF-rejected points, logged at the scan's last beam.
    pub fn log_scan_report(&mut self, r: &ScanReport) {
        if !self.points.has_sinks() {
            return;
        }
        let cloud = convert::decision_cloud(points::decision_points(r), r.last_beam_stamp_ns, &self.clock);
        self.points.log_with_meta(&cloud, self.at(r.last_beam_stamp_ns));
        self.counters.point_clouds += 1;
    }
}

/// Options of an MCAP recording.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// lz4-compressed chunks (default); `false` writes them uncompressed.
    pub compress: bool,
    /// Chunk size, bytes.
    pub chunk_size: u64,
}

impl Default for RecordOptions {
    fn default() -> Self {
        Self { compress: true, chunk_size: 4 * 1024 * 1024 }
    }
}

/// An MCAP file being written: every channel logged on [`Self::context`]
/// goes into it. [`Self::finish`] writes the summary and footer; dropping
/// it without finishing also finalises the file (logging any error).
pub struct Recording {
    path: PathBuf,
    handle: McapWriterHandle<BufWriter<File>>,
}

impl Recording {
    /// Creates (or truncates) `path` and starts recording `ctx`'s channels.
    /// Writes the metadata records: the robot TOML and the clock offset.
    pub fn create(
        path: &Path,
        ctx: &Arc<Context>,
        robot_toml: &str,
        clock: StampClock,
        opts: &RecordOptions,
    ) -> Result<Self, VizError> {
        let err = |message: String| VizError::CreateRecording { path: path.to_path_buf(), message };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            tilt3d_files::ensure_dir(dir).map_err(|e| err(e.to_string()))?;
        }
        let file = File::create(path).map_err(|e| err(e.to_string()))?;
        let options = McapWriteOptions::default()
            .compression(opts.compress.then_some(McapCompression::Lz4))
            .chunk_size(Some(opts.chunk_size));
        let handle =
            ctx.mcap_writer_with_options(options).create(BufWriter::new(file)).map_err(|e| err(e.to_string()))?;
        let rec = Self { path: path.to_path_buf(), handle };
        rec.write_metadata(CONFIG_METADATA_NAME, [(CONFIG_METADATA_TOML_KEY, robot_toml.to_string())])?;
        rec.write_metadata(
            CLOCK_METADATA_NAME,
            [(CLOCK_METADATA_OFFSET_KEY, clock.unix_minus_monotonic_ns.to_string())],
        )?;
        tracing::info!(path = %path.display(), "recording");
        Ok(rec)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes one metadata record.
    pub fn write_metadata<const N: usize>(&self, name: &str, entries: [(&str, String); N]) -> Result<(), VizError> {
        let map: BTreeMap<String, String> = entries.into_iter().map(|(k, v)| (k.to_string(), v)).collect();
        self.handle
            .write_metadata(name, map)
            .map_err(|e| VizError::Metadata { path: self.path.clone(), message: e.to_string() })
    }

    /// Flushes the current chunk to the file (e.g. periodically, so a killed
    /// process leaves a readable prefix).
    pub fn flush(&self) -> Result<(), VizError> {
        self.handle.flush().map_err(|e| VizError::FinishRecording { path: self.path.clone(), message: e.to_string() })
    }

    /// Writes the summary and footer and closes the file.
    pub fn finish(self) -> Result<PathBuf, VizError> {
        let path = self.path;
        self.handle.close().map_err(|e| VizError::FinishRecording { path: path.clone(), message: e.to_string() })?;
        Ok(path)
    }
}

/// The running Foxglove WebSocket server.
pub struct LiveServer {
    handle: foxglove::WebSocketServerHandle,
    addr: String,
}

impl LiveServer {
    /// Serves `ctx`'s channels on `host:port` (port 0: any free port).
    pub fn start(ctx: &Arc<Context>, host: &str, port: u16) -> Result<Self, VizError> {
        let addr = format!("{host}:{port}");
        let handle = ctx
            .websocket_server()
            .name("tilt3d")
            .bind(host, port)
            .start_blocking()
            .map_err(|e| VizError::Serve { addr: addr.clone(), message: e.to_string() })?;
        let addr = format!("{host}:{}", handle.port());
        tracing::info!(url = %format!("ws://{addr}"), "Foxglove WebSocket server listening");
        Ok(Self { handle, addr })
    }

    /// `host:port` it listens on.
    pub fn addr(&self) -> &str {
        &self.addr
    }

    pub fn port(&self) -> u16 {
        self.handle.port()
    }

    pub fn client_count(&self) -> usize {
        self.handle.client_count()
    }

    /// Closes the connections and stops listening.
    pub fn stop(self) {
        self.handle.stop().wait_blocking();
    }
}
