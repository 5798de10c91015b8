//! The bridge's loop: iceoryx2 in, Zenoh out.
//!
//! The WaitSet sleeps on the tile, verdict and heartbeat listeners (and the
//! scan listener when scans are bridged); the 100 Hz pose and 200 Hz
//! turntable streams are drained on those wake-ups, as the mapper and viz
//! do. Every sample is either forwarded, held back by its key's rate limit,
//! or refused by Zenoh, and each of the three is counted.
//!
//! Zenoh's publishers drop under congestion instead of blocking
//! (`CongestionControl::Drop`), and a peer that is unreachable costs a
//! put nothing but the drop: the loop never waits on the network. The robot's
//! own cycle never waits on the bridge either: the group's services are
//! safe-overflow (a slow bridge loses its oldest samples, counted as
//! `lost_ipc`), and the bridge runs below the group's real-time priorities.

use std::fmt::Debug;
use std::path::Path;
use std::time::{Duration, Instant};

use bytemuck::Pod;
use iceoryx2::prelude::{CallbackProgression, ZeroCopySend};
use iceoryx2::waitset::WaitSetRunResult;
use tilt3d_common::clock::monotonic_ns;
use tilt3d_common::heartbeat::HeartbeatPublisher;
use tilt3d_common::ipc::{Consumer, Ipc, IpcError};
use tilt3d_common::stats::SeqGaps;
use tilt3d_config::{BridgeConfig, RobotConfig};
use tilt3d_shared_types::{FlatnessVerdict, GridTile, Heartbeat, NAME_BYTES, PoseStamped, ScanPacket, TurntableState};
use zenoh::Wait as _;
use zenoh::bytes::{Encoding, ZBytes};
use zenoh::qos::{CongestionControl, Priority};

use crate::commands::CommandServer;
use crate::error::BridgeError;
use crate::forward::{LatestSlot, PerRoleLimit, RateLimit, StreamCounters};
use crate::sink::{Sent, Sink};
use crate::wire::{self, Stream};

/// How long past its key's opening a held sample waits for a fresher one:
/// one 40 ms cycle, so a tile that comes on time goes out, not the one
/// before it.
const HOLD_GRACE_NS: u64 = 40_000_000;

/// The group's own stream: the wire type's bytes as they are.
struct RawSink {
    publisher: zenoh::pubsub::Publisher<'static>,
}

impl<T: Pod> Sink<T> for RawSink {
    fn send(&mut self, s: &T) -> Sent {
        let bytes = bytemuck::bytes_of(s);
        // The one copy: out of shared memory into the buffer Zenoh sends from.
        match self.publisher.put(ZBytes::from(bytes)).wait() {
            Ok(()) => Sent::Bytes(bytes.len()),
            Err(e) => {
                tracing::debug!(error = %e, "put failed");
                Sent::LinkDown
            }
        }
    }
}

/// How a stream's samples meet its rate limit.
enum Limiting<T> {
    /// Latest value: a held-back sample goes out at the next opening unless
    /// a newer one replaced it ([`LatestSlot`]).
    Latest,
    /// Per process role (`role` reads it), dropping the rest: heartbeats,
    /// one service with many senders.
    PerRole { role: fn(&T) -> &[u8; NAME_BYTES], limit: Box<PerRoleLimit> },
    /// Every sample (a tap that keeps the newest state for another sink).
    Every,
}

/// One output of a stream: its sink, rate limit, held sample and counters.
struct Outlet<T: Copy> {
    name: &'static str,
    sink: Box<dyn Sink<T>>,
    limiting: Limiting<T>,
    limit: RateLimit,
    held: LatestSlot<T>,
    counters: StreamCounters,
}

impl<T: Copy + Pod> Outlet<T> {
    /// `None` when `hz` is 0 (the output is off).
    fn new(name: &'static str, hz: f64, limiting: Limiting<T>, sink: Box<dyn Sink<T>>) -> Option<Self> {
        let limit = RateLimit::new(hz);
        (matches!(limiting, Limiting::Every) || !limit.is_off()).then(|| Self {
            name,
            sink,
            limiting,
            limit,
            held: LatestSlot::default(),
            counters: StreamCounters::default(),
        })
    }

    fn offer(&mut self, s: &T, now_ns: u64) {
        match &mut self.limiting {
            Limiting::Every => self.send(s),
            Limiting::Latest if self.limit.allow(now_ns) => {
                if self.held.clear() {
                    self.counters.dropped_rate += 1;
                }
                self.send(s);
            }
            Limiting::Latest => {
                if self.held.hold(s) {
                    self.counters.dropped_rate += 1;
                }
            }
            Limiting::PerRole { role, limit } => {
                if limit.allow(role(s), now_ns) {
                    self.send(s);
                } else {
                    self.counters.dropped_rate += 1;
                }
            }
        }
    }

    /// A held sample goes out a cycle after the limit's next opening,
    /// unless a fresh one has gone out in its place by then.
    fn tick(&mut self, now_ns: u64) {
        if matches!(self.limiting, Limiting::Latest)
            && self.held.is_full()
            && self.limit.allow_after(now_ns, HOLD_GRACE_NS)
        {
            self.flush();
        }
    }

    /// Sends the held sample now, whatever the limit (at shutdown).
    fn flush(&mut self) {
        if let Some(v) = self.held.take().copied() {
            self.send(&v);
        }
    }

    fn send(&mut self, s: &T) {
        match self.sink.send(s) {
            Sent::Bytes(n) => {
                self.counters.forwarded += 1;
                self.counters.bytes += n as u64;
            }
            Sent::LinkDown => self.counters.dropped_link += 1,
            Sent::Refused => self.counters.refused += 1,
        }
    }
}

/// One iceoryx2 service the bridge reads, and every output its samples go
/// to. Two parts so that the WaitSet can hold the consumer's listener while
/// the loop updates the outputs.
struct Lane<T: Debug + ZeroCopySend + Copy + 'static> {
    consumer: Consumer<T>,
    outs: Outputs<T>,
}

struct Outputs<T: Copy> {
    list: Vec<Outlet<T>>,
    seq: SeqGaps,
}

impl<T: Debug + ZeroCopySend + Copy + Pod + 'static> Lane<T> {
    /// `None` when no output wants the service.
    fn new(ipc: &Ipc, service: &'static str, outs: Vec<Option<Outlet<T>>>) -> Result<Option<Self>, BridgeError> {
        let list: Vec<Outlet<T>> = outs.into_iter().flatten().collect();
        if list.is_empty() {
            return Ok(None);
        }
        let consumer = ipc.consumer::<T>(service)?;
        Ok(Some(Self { consumer, outs: Outputs { list, seq: SeqGaps::default() } }))
    }
}

impl<T: Debug + ZeroCopySend + Copy + Pod + 'static> Outputs<T> {
    /// Drains `consumer`'s queue at `now_ns` into every output; `seq` gives
    /// a sample's sequence number (None: gaps not counted, see heartbeats).
    fn pump(&mut self, ipc: &Ipc, consumer: &Consumer<T>, now_ns: u64, seq: Option<fn(&T) -> u64>) {
        if consumer.take_events().producer_dead {
            ipc.cleanup_dead_nodes();
        }
        let (gaps, list) = (&mut self.seq, &mut self.list);
        let drained = consumer.drain(|s| {
            if let Some(seq) = seq {
                gaps.see(seq(s));
            }
            for o in list.iter_mut() {
                o.offer(s, now_ns);
            }
        });
        if let Err(e) = drained {
            tracing::warn!(service = consumer.service(), error = %e, "receive failed");
        }
        for o in &mut self.list {
            o.tick(now_ns);
        }
    }

    fn flush(&mut self) {
        for o in &mut self.list {
            o.flush();
        }
    }
}

/// The group's own key of `stream`: a publisher of the wire bytes.
fn raw_outlet<T: Copy + Pod + ZeroCopySend + 'static>(
    session: &zenoh::Session,
    robot: &str,
    stream: Stream,
    hz: f64,
    (priority, limiting): (Priority, Limiting<T>),
) -> Result<Option<Outlet<T>>, BridgeError> {
    if RateLimit::new(hz).is_off() {
        return Ok(None);
    }
    let key = stream.key(robot);
    let publisher = session
        .declare_publisher(key.clone())
        .encoding(Encoding::from(wire::encoding_of::<T>()))
        .congestion_control(CongestionControl::Drop)
        .priority(priority)
        .wait()
        .map_err(|e| BridgeError::Declare { what: "publisher", key: key.clone(), detail: e.to_string() })?;
    tracing::info!(service = stream.service, key, hz, "bridging");
    Ok(Outlet::new(stream.name, hz, limiting, Box::new(RawSink { publisher })))
}

/// The counters of the output `name` of `lane`; zero when it is off.
fn counters<T: Debug + ZeroCopySend + Copy + 'static>(lane: &Option<Lane<T>>, name: &str) -> StreamCounters {
    lane.as_ref().and_then(|l| l.outs.list.iter().find(|o| o.name == name)).map(|o| o.counters).unwrap_or_default()
}

fn lost<T: Debug + ZeroCopySend + Copy + 'static>(lane: &Option<Lane<T>>) -> u64 {
    lane.as_ref().map_or(0, |l| l.outs.seq.lost)
}

/// What the bridge did, for its heartbeat and the log at exit.
#[derive(Debug, Clone, Default)]
pub struct BridgeReport {
    /// Every output by name: the group's keys (`tile`, …) and the ROS 2 topics (`ros2_costmap`, …).
    pub streams: Vec<(&'static str, StreamCounters)>,
    /// Samples that left an iceoryx2 queue before the bridge read them
    /// (gaps in `seq`; safe overflow, docs/iceoryx2-notes.md §1.7).
    pub lost_ipc: u64,
    pub commands_served: u64,
    pub commands_refused: u64,
    pub commands_bad: u64,
}

/// Names of the ROS 2 outputs (counters, report).
const ROS2_COSTMAP: &str = "ros2_costmap";
const ROS2_ELEVATION: &str = "ros2_elevation";
const ROS2_FRONT_STRIP: &str = "ros2_front_strip";
const ROS2_TF: &str = "ros2_tf";
const ROS2_SCAN: &str = "ros2_scan";
const ROS2_TABLE_TAP: &str = "ros2_table_tap";

/// The ROS 2 node's outputs, one per lane (each `None` when off).
#[derive(Default)]
struct Ros2Outlets {
    costmap: Option<Outlet<GridTile>>,
    elevation: Option<Outlet<GridTile>>,
    front_strip: Option<Outlet<FlatnessVerdict>>,
    tf: Option<Outlet<PoseStamped>>,
    table_tap: Option<Outlet<TurntableState>>,
    scan: Option<Outlet<ScanPacket>>,
}

fn ros2_outlets(
    session: &zenoh::Session,
    cfg: &RobotConfig,
) -> Result<(Option<crate::ros2::node::Ros2Node>, Ros2Outlets), BridgeError> {
    use crate::ros2::node::{FrontStripSink, LaserScanSink, Ros2Node, TableTap, TfSink, TileSink};
    use tilt3d_ros2::graph::{self, Qos};
    use tilt3d_ros2::layers::{CostmapEncoder, ElevationEncoder};
    let r = &cfg.bridge.ros2;
    if !r.enabled {
        return Ok((None, Ros2Outlets::default()));
    }
    let mut node = Ros2Node::declare(session, r)?;
    let mut out = Ros2Outlets::default();
    let on = |hz: f64| !RateLimit::new(hz).is_off();
    // A map layer keeps one message: a late subscriber wants the newest only.
    if on(r.rates.costmap_hz) {
        let t = node.topic(session, "~/costmap", &graph::OCCUPANCY_GRID, Qos::reliable(1), Priority::Data)?;
        out.costmap = Outlet::new(
            ROS2_COSTMAP,
            r.rates.costmap_hz,
            Limiting::Latest,
            Box::new(TileSink::new(t, CostmapEncoder::new(cfg))),
        );
    }
    if on(r.rates.elevation_hz) {
        let t = node.topic(session, "~/elevation", &graph::OCCUPANCY_GRID, Qos::reliable(1), Priority::DataLow)?;
        out.elevation = Outlet::new(
            ROS2_ELEVATION,
            r.rates.elevation_hz,
            Limiting::Latest,
            Box::new(TileSink::new(t, ElevationEncoder::new(cfg))),
        );
    }
    if on(r.rates.front_strip_hz) {
        let t = node.topic(session, "~/front_strip", &graph::FRONT_STRIP, Qos::reliable(10), Priority::DataHigh)?;
        out.front_strip = Outlet::new(
            ROS2_FRONT_STRIP,
            r.rates.front_strip_hz,
            Limiting::Latest,
            Box::new(FrontStripSink::new(t, &r.frames)),
        );
    }
    if on(r.rates.tf_hz) {
        // tf2's own publishers' depth.
        let t = node.topic(session, "/tf", &graph::TF_MESSAGE, Qos::reliable(100), Priority::Data)?;
        let table = crate::ros2::node::TableCell::default();
        out.table_tap = Outlet::new(ROS2_TABLE_TAP, 0.0, Limiting::Every, Box::new(TableTap(table.clone())));
        out.tf = Outlet::new(ROS2_TF, r.rates.tf_hz, Limiting::Latest, Box::new(TfSink::new(t, cfg, table)));
    }
    if on(r.rates.scan_hz) {
        let t = node.topic(session, "~/scan", &graph::LASER_SCAN, Qos::sensor(5), Priority::Background)?;
        out.scan =
            Outlet::new(ROS2_SCAN, r.rates.scan_hz, Limiting::Latest, Box::new(LaserScanSink::new(t, &r.frames)));
    }
    Ok((Some(node), out))
}

/// Runs until SIGINT/SIGTERM (or the WaitSet fails).
pub fn run(cfg: &RobotConfig, config_path: Option<&Path>) -> Result<BridgeReport, BridgeError> {
    let b: &BridgeConfig = &cfg.bridge;
    let ipc = Ipc::new("bridge", &cfg.ipc)?;
    let session = crate::session::open(&b.zenoh, config_path)?;
    let robot = b.robot_id.as_str();
    let r = &b.rates;
    let (ros2_node, ros) = ros2_outlets(&session, cfg)?;
    // The map and the verdicts before the bulk: Zenoh sends higher priorities first.
    let mut tiles = Lane::new(
        &ipc,
        wire::tile().service,
        vec![
            raw_outlet(&session, robot, wire::tile(), r.tile_hz, (Priority::Data, Limiting::Latest))?,
            ros.costmap,
            ros.elevation,
        ],
    )?;
    let mut verdicts = Lane::new(
        &ipc,
        wire::flatness().service,
        vec![
            raw_outlet(&session, robot, wire::flatness(), r.flatness_hz, (Priority::DataHigh, Limiting::Latest))?,
            ros.front_strip,
        ],
    )?;
    let mut poses = Lane::new(
        &ipc,
        wire::pose().service,
        vec![raw_outlet(&session, robot, wire::pose(), r.pose_hz, (Priority::Data, Limiting::Latest))?, ros.tf],
    )?;
    let mut table = Lane::new(
        &ipc,
        wire::turntable().service,
        vec![
            raw_outlet(&session, robot, wire::turntable(), r.turntable_hz, (Priority::DataLow, Limiting::Latest))?,
            ros.table_tap,
        ],
    )?;
    let per_role =
        Limiting::PerRole { role: |h: &Heartbeat| &h.role, limit: Box::new(PerRoleLimit::new(r.heartbeat_hz)) };
    let mut heartbeats = Lane::new(
        &ipc,
        wire::heartbeat().service,
        vec![raw_outlet(&session, robot, wire::heartbeat(), r.heartbeat_hz, (Priority::DataLow, per_role))?],
    )?;
    let mut scans = Lane::new(
        &ipc,
        wire::scan().service,
        vec![raw_outlet(&session, robot, wire::scan(), r.scan_hz, (Priority::Background, Limiting::Latest))?, ros.scan],
    )?;
    let mut commands = if b.commands { Some(CommandServer::new(&ipc, &session, robot)?) } else { None };
    let mut heartbeat = HeartbeatPublisher::new(&ipc)?;

    let waitset = ipc.waitset()?;
    let attach_err = |what: &str, e: &dyn Debug| IpcError::Service {
        service: what.to_string(),
        detail: format!("attaching to the WaitSet: {e:?}"),
    };
    let mut guards = Vec::new();
    macro_rules! attach {
        ($lane:expr) => {
            if let Some(Lane { ref consumer, .. }) = $lane {
                guards.push(
                    waitset.attach_notification(consumer.listener()).map_err(|e| attach_err(consumer.service(), &e))?,
                );
            }
        };
    }
    attach!(tiles);
    attach!(verdicts);
    attach!(heartbeats);
    attach!(scans);
    // A quiet group (or one without a mapper) still gets its poses and
    // commands through, and the heartbeat still goes out.
    let timeout = Duration::from_millis(40);
    let started = Instant::now();
    let mut peers = 0usize;
    let mut peers_checked: Option<Instant> = None;
    tracing::info!(robot, commands = b.commands, ros2 = ros2_node.is_some(), "bridge running");
    loop {
        if ipc.shutdown_requested() {
            break;
        }
        match waitset.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, timeout) {
            Ok(WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt) => break,
            Ok(_) => {}
            Err(e) => {
                tracing::error!(error = ?e, "waitset failed");
                break;
            }
        }
        let now = monotonic_ns();
        // The turntable before the poses: TF takes the newest table state.
        if let Some(Lane { ref consumer, ref mut outs }) = verdicts {
            outs.pump(&ipc, consumer, now, Some(|v: &FlatnessVerdict| v.seq));
        }
        if let Some(Lane { ref consumer, ref mut outs }) = tiles {
            outs.pump(&ipc, consumer, now, Some(|t: &GridTile| t.seq));
        }
        if let Some(Lane { ref consumer, ref mut outs }) = table {
            outs.pump(&ipc, consumer, now, Some(|s: &TurntableState| s.seq));
        }
        if let Some(Lane { ref consumer, ref mut outs }) = poses {
            outs.pump(&ipc, consumer, now, Some(|p: &PoseStamped| p.seq));
        }
        if let Some(Lane { ref consumer, ref mut outs }) = scans {
            outs.pump(&ipc, consumer, now, Some(|s: &ScanPacket| s.seq));
        }
        // Heartbeats of all processes share one service; sequence numbers
        // are per process, so gaps are not counted here.
        if let Some(Lane { ref consumer, ref mut outs }) = heartbeats {
            outs.pump(&ipc, consumer, now, None);
        }
        if let Some(c) = commands.as_mut() {
            c.serve();
        }

        if peers_checked.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) {
            peers = crate::session::connected(&session);
            peers_checked = Some(Instant::now());
        }
        let kt = counters(&tiles, wire::tile().name);
        let kv = counters(&verdicts, wire::flatness().name);
        let kp = counters(&poses, wire::pose().name);
        let ks = counters(&scans, wire::scan().name);
        let kh = counters(&heartbeats, wire::heartbeat().name);
        let ktt = counters(&table, wire::turntable().name);
        let ros: [StreamCounters; 5] = [
            counters(&tiles, ROS2_COSTMAP),
            counters(&tiles, ROS2_ELEVATION),
            counters(&verdicts, ROS2_FRONT_STRIP),
            counters(&poses, ROS2_TF),
            counters(&scans, ROS2_SCAN),
        ];
        let all = [kt, kv, kp, ks, kh, ktt];
        let lost_ipc = lost(&tiles) + lost(&verdicts) + lost(&poses) + lost(&table) + lost(&scans);
        let (cs, cr, cb) = commands.as_ref().map(|c| c.counts()).unwrap_or_default();
        heartbeat.tick(&[
            ("forwarded_tile", kt.forwarded),
            ("forwarded_flatness", kv.forwarded),
            ("forwarded_pose", kp.forwarded),
            ("forwarded_heartbeat", kh.forwarded),
            ("forwarded_turntable", ktt.forwarded),
            ("forwarded_scan", ks.forwarded),
            ("dropped_rate_tile", kt.dropped_rate),
            ("dropped_rate_flatness", kv.dropped_rate),
            ("dropped_rate_pose", kp.dropped_rate),
            ("dropped_rate_heartbeat", kh.dropped_rate),
            ("dropped_rate_turntable", ktt.dropped_rate),
            ("dropped_rate_scan", ks.dropped_rate),
            ("dropped_link", all.iter().chain(&ros).map(|c| c.dropped_link).sum()),
            ("lost_ipc", lost_ipc),
            ("bytes_sent", all.iter().chain(&ros).map(|c| c.bytes).sum()),
            ("zenoh_connected", peers as u64),
            ("commands_served", cs),
            ("commands_refused", cr),
            ("commands_bad", cb),
            ("uptime_s", started.elapsed().as_secs()),
            ("ros2_published", ros.iter().map(|c| c.forwarded).sum()),
            ("ros2_costmaps", ros[0].forwarded),
            ("ros2_refused", ros.iter().map(|c| c.refused).sum()),
        ])?;
    }
    // The newest state held back by a limit (the run's last tile, say) still goes out.
    macro_rules! flush {
        ($($lane:expr),*) => {
            $(if let Some(Lane { ref mut outs, .. }) = $lane {
                outs.flush();
            })*
        };
    }
    flush!(tiles, verdicts, poses, table, scans);
    let mut report = BridgeReport {
        lost_ipc: lost(&tiles) + lost(&verdicts) + lost(&poses) + lost(&table) + lost(&scans),
        ..BridgeReport::default()
    };
    macro_rules! report {
        ($($lane:expr),*) => {
            $(if let Some(l) = &$lane {
                for o in l.outs.list.iter().filter(|o| o.name != ROS2_TABLE_TAP) {
                    report.streams.push((o.name, o.counters));
                }
            })*
        };
    }
    report!(tiles, verdicts, poses, table, heartbeats, scans);
    if let Some(c) = &commands {
        (report.commands_served, report.commands_refused, report.commands_bad) = c.counts();
    }
    drop(guards);
    drop((tiles, verdicts, poses, table, heartbeats, scans, commands, ros2_node));
    if let Err(e) = session.close().wait() {
        tracing::warn!(error = %e, "closing the Zenoh session");
    }
    Ok(report)
}
