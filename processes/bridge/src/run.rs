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
use crate::forward::{LatestSlot, PerRoleLimit, RateLimit, StreamCounters};
use crate::wire::{self, Stream};

/// Why the bridge stopped.
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error(transparent)]
    Session(#[from] crate::session::SessionError),
    #[error("Zenoh {what} on {key:?}: {detail}")]
    Declare { what: &'static str, key: String, detail: String },
}

/// How long past its key's opening a held sample waits for a fresher one:
/// one 40 ms cycle, so a tile that comes on time goes out, not the one
/// before it.
const HOLD_GRACE_NS: u64 = 40_000_000;

/// One bridged stream: its iceoryx2 consumer and its way out. Two parts so
/// that the WaitSet can hold the consumer's listener while the loop updates
/// the outlet.
struct Lane<T: Debug + ZeroCopySend + Copy + 'static> {
    consumer: Consumer<T>,
    out: Outlet<T>,
}

/// How a stream's samples meet its rate limit.
enum Limiting<T> {
    /// Latest value: a held-back sample goes out at the next opening unless
    /// a newer one replaced it ([`LatestSlot`]).
    Latest,
    /// Per process role (`role` reads it), dropping the rest: heartbeats,
    /// one service with many senders.
    PerRole { role: fn(&T) -> &[u8; NAME_BYTES], limit: Box<PerRoleLimit> },
}

/// A stream's Zenoh publisher, rate limit, held sample and counters.
struct Outlet<T: Copy> {
    stream: Stream,
    publisher: zenoh::pubsub::Publisher<'static>,
    limiting: Limiting<T>,
    limit: RateLimit,
    held: LatestSlot<T>,
    seq: SeqGaps,
    counters: StreamCounters,
}

impl<T: Debug + ZeroCopySend + Copy + Pod + 'static> Lane<T> {
    fn new(
        ipc: &Ipc,
        session: &zenoh::Session,
        robot: &str,
        stream: Stream,
        hz: f64,
        (priority, limiting): (Priority, Limiting<T>),
    ) -> Result<Option<Self>, BridgeError> {
        let limit = RateLimit::new(hz);
        if limit.is_off() {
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
        let consumer = ipc.consumer::<T>(stream.service)?;
        tracing::info!(service = stream.service, key, hz, "bridging");
        let out = Outlet {
            stream,
            publisher,
            limiting,
            limit,
            held: LatestSlot::default(),
            seq: SeqGaps::default(),
            counters: StreamCounters::default(),
        };
        Ok(Some(Self { consumer, out }))
    }
}

impl<T: Debug + ZeroCopySend + Copy + Pod + 'static> Outlet<T> {
    /// Drains `consumer`'s queue at `now_ns`; `seq` gives a sample's sequence number.
    fn pump(&mut self, consumer: &Consumer<T>, now_ns: u64, seq: impl Fn(&T) -> u64) {
        let drained = consumer.drain(|s| {
            let before = self.seq.lost;
            self.seq.see(seq(s));
            self.counters.lost_ipc += self.seq.lost - before;
            match &mut self.limiting {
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
        });
        if let Err(e) = drained {
            tracing::warn!(stream = self.stream.name, error = %e, "receive failed");
        }
        // A held sample goes out a cycle after the limit's next opening,
        // unless a fresh one has gone out in its place by then.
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
        let bytes = bytemuck::bytes_of(s);
        // The one copy: out of shared memory into the buffer Zenoh sends from.
        match self.publisher.put(ZBytes::from(bytes)).wait() {
            Ok(()) => {
                self.counters.forwarded += 1;
                self.counters.bytes += bytes.len() as u64;
            }
            Err(e) => {
                self.counters.dropped_link += 1;
                tracing::debug!(stream = self.stream.name, error = %e, "put failed");
            }
        }
    }
}

/// A lane's counters; zero for a stream that is not bridged.
fn counters<T: Debug + ZeroCopySend + Copy + 'static>(lane: &Option<Lane<T>>) -> StreamCounters {
    lane.as_ref().map(|l| l.out.counters).unwrap_or_default()
}

/// What the bridge did, for its heartbeat and the log at exit.
#[derive(Debug, Clone, Default)]
pub struct BridgeReport {
    pub streams: Vec<(&'static str, StreamCounters)>,
    pub commands_served: u64,
    pub commands_refused: u64,
    pub commands_bad: u64,
}

/// Runs until SIGINT/SIGTERM (or the WaitSet fails).
pub fn run(cfg: &RobotConfig, config_path: Option<&Path>) -> Result<BridgeReport, BridgeError> {
    let b: &BridgeConfig = &cfg.bridge;
    let ipc = Ipc::new("bridge", &cfg.ipc)?;
    let session = crate::session::open(&b.zenoh, config_path)?;
    let robot = b.robot_id.as_str();
    let r = &b.rates;
    // The map and the verdicts before the bulk: Zenoh sends higher priorities first.
    let mut tiles =
        Lane::<GridTile>::new(&ipc, &session, robot, wire::tile(), r.tile_hz, (Priority::Data, Limiting::Latest))?;
    let mut verdicts = Lane::<FlatnessVerdict>::new(
        &ipc,
        &session,
        robot,
        wire::flatness(),
        r.flatness_hz,
        (Priority::DataHigh, Limiting::Latest),
    )?;
    let mut poses =
        Lane::<PoseStamped>::new(&ipc, &session, robot, wire::pose(), r.pose_hz, (Priority::Data, Limiting::Latest))?;
    let mut table = Lane::<TurntableState>::new(
        &ipc,
        &session,
        robot,
        wire::turntable(),
        r.turntable_hz,
        (Priority::DataLow, Limiting::Latest),
    )?;
    let per_role =
        Limiting::PerRole { role: |h: &Heartbeat| &h.role, limit: Box::new(PerRoleLimit::new(r.heartbeat_hz)) };
    let mut heartbeats = Lane::<Heartbeat>::new(
        &ipc,
        &session,
        robot,
        wire::heartbeat(),
        r.heartbeat_hz,
        (Priority::DataLow, per_role),
    )?;
    let mut scans = Lane::<ScanPacket>::new(
        &ipc,
        &session,
        robot,
        wire::scan(),
        r.scan_hz,
        (Priority::Background, Limiting::Latest),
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
    tracing::info!(robot, commands = b.commands, "bridge running");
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
        macro_rules! pump {
            ($lane:expr, $seq:expr) => {
                if let Some(Lane { ref consumer, ref mut out }) = $lane {
                    if consumer.take_events().producer_dead {
                        ipc.cleanup_dead_nodes();
                    }
                    out.pump(consumer, now, $seq);
                }
            };
        }
        pump!(verdicts, |v: &FlatnessVerdict| v.seq);
        pump!(tiles, |t: &GridTile| t.seq);
        pump!(poses, |p: &PoseStamped| p.seq);
        pump!(table, |s: &TurntableState| s.seq);
        pump!(scans, |s: &ScanPacket| s.seq);
        if let Some(Lane { ref consumer, ref mut out }) = heartbeats {
            let _ = consumer.take_events();
            // Heartbeats of all processes share one service; sequence numbers
            // are per process, so gaps are not counted here.
            out.pump(consumer, now, |_| 0);
        }
        if let Some(c) = commands.as_mut() {
            c.serve();
        }

        if peers_checked.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) {
            peers = crate::session::connected(&session);
            peers_checked = Some(Instant::now());
        }
        let (kt, kv, kp, ks) = (counters(&tiles), counters(&verdicts), counters(&poses), counters(&scans));
        let (kh, ktt) = (counters(&heartbeats), counters(&table));
        let all = [kt, kv, kp, ks, kh, ktt];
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
            ("dropped_link", all.iter().map(|c| c.dropped_link).sum()),
            ("lost_ipc", all.iter().map(|c| c.lost_ipc).sum()),
            ("bytes_sent", all.iter().map(|c| c.bytes).sum()),
            ("zenoh_connected", peers as u64),
            ("commands_served", cs),
            ("commands_refused", cr),
            ("commands_bad", cb),
            ("uptime_s", started.elapsed().as_secs()),
        ])?;
    }
    // The newest state held back by a limit (the run's last tile, say) still goes out.
    macro_rules! flush {
        ($($lane:expr),*) => {
            $(if let Some(Lane { ref mut out, .. }) = $lane {
                out.flush();
            })*
        };
    }
    flush!(tiles, verdicts, poses, table, scans);
    let mut report = BridgeReport::default();
    let mut push = |s: Stream, c: StreamCounters| report.streams.push((s.name, c));
    for (s, c) in [
        (wire::tile(), tiles.as_ref().map(|l| l.out.counters)),
        (wire::flatness(), verdicts.as_ref().map(|l| l.out.counters)),
        (wire::pose(), poses.as_ref().map(|l| l.out.counters)),
        (wire::turntable(), table.as_ref().map(|l| l.out.counters)),
        (wire::heartbeat(), heartbeats.as_ref().map(|l| l.out.counters)),
        (wire::scan(), scans.as_ref().map(|l| l.out.counters)),
    ] {
        if let Some(c) = c {
            push(s, c);
        }
    }
    if let Some(c) = &commands {
        (report.commands_served, report.commands_refused, report.commands_bad) = c.counts();
    }
    drop(guards);
    drop((tiles, verdicts, poses, table, heartbeats, scans, commands));
    if let Err(e) = session.close().wait() {
        tracing::warn!(error = %e, "closing the Zenoh session");
    }
    Ok(report)
}
