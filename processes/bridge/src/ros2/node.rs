//! The ROS 2 node's Zenoh side: its liveliness tokens and one sink per topic.
//! A sink turns one of the group's samples into a message and puts it;
//! [`crate::run`]'s outlets decide when (rate limits, latest value).

use std::cell::Cell;
use std::rc::Rc;

use tilt3d_common::clock::StampClock;
use tilt3d_config::{RobotConfig, Ros2Config, Ros2Frames};
use tilt3d_ros2::graph::{self, NodeIdentity, Qos, RosType};
use tilt3d_ros2::layers::{TfEncoder, TileEncoder};
use tilt3d_ros2::msgs;
use tilt3d_shared_types::{FlatnessVerdict, GridTile, PoseStamped, ScanPacket, TurntableState};
use zenoh::Wait as _;
use zenoh::bytes::ZBytes;
use zenoh::liveliness::LivelinessToken;
use zenoh::qos::{CongestionControl, Priority};

use crate::error::BridgeError;
use crate::sink::{Sent, Sink};

/// The node: its identity on the graph and the tokens that keep it there.
pub struct Ros2Node {
    pub identity: NodeIdentity,
    tokens: Vec<LivelinessToken>,
    next_entity_id: u32,
    clock: StampClock,
}

/// One publisher of the node.
pub struct Ros2Topic {
    pub fqn: String,
    publisher: zenoh::pubsub::Publisher<'static>,
    gid: [u8; 16],
    sequence: i64,
    clock: StampClock,
    /// The message being sent, reused (grows to the largest once).
    buf: Vec<u8>,
}

fn declare_err(what: &'static str, key: &str, e: impl std::fmt::Display) -> BridgeError {
    BridgeError::Declare { what, key: key.to_string(), detail: e.to_string() }
}

impl Ros2Node {
    /// Declares the node's token on `session`.
    pub fn declare(session: &zenoh::Session, cfg: &Ros2Config) -> Result<Self, BridgeError> {
        let identity = NodeIdentity {
            domain: cfg.domain_id,
            zid: session.zid().to_string(),
            node_id: 0,
            namespace: cfg.namespace.clone(),
            name: cfg.node_name.clone(),
        };
        let key = identity.node_token();
        let token =
            session.liveliness().declare_token(key.clone()).wait().map_err(|e| declare_err("token", &key, e))?;
        tracing::info!(node = %key, "ROS 2 node declared");
        Ok(Self { identity, tokens: vec![token], next_entity_id: 1, clock: StampClock::measure() })
    }

    /// A publisher of `ty` on `topic` (`~/x`, `/x` or `x`), with its token.
    pub fn topic(
        &mut self,
        session: &zenoh::Session,
        topic: &str,
        ty: &RosType,
        qos: Qos,
        priority: Priority,
    ) -> Result<Ros2Topic, BridgeError> {
        let id = &self.identity;
        let fqn = graph::fully_qualified(&id.namespace, &id.name, topic);
        let key = graph::data_key(id.domain, &fqn, ty);
        let publisher = session
            .declare_publisher(key.clone())
            // Never block the loop on a slow peer, whatever the QoS says: the
            // latest value replaces what could not go out.
            .congestion_control(CongestionControl::Drop)
            .priority(priority)
            .wait()
            .map_err(|e| declare_err("publisher", &key, e))?;
        let token_key = id.publisher_token(self.next_entity_id, &fqn, ty, qos);
        self.next_entity_id += 1;
        let token = session
            .liveliness()
            .declare_token(token_key.clone())
            .wait()
            .map_err(|e| declare_err("token", &token_key, e))?;
        self.tokens.push(token);
        tracing::info!(topic = %fqn, key, "ROS 2 publisher");
        Ok(Ros2Topic { fqn, publisher, gid: graph::gid(&token_key), sequence: 0, clock: self.clock, buf: Vec::new() })
    }

    pub fn clock(&self) -> StampClock {
        self.clock
    }
}

impl Ros2Topic {
    /// Puts the message in `buf` with the attachment of sample `sequence`.
    fn put(&mut self) -> Sent {
        self.sequence += 1;
        let stamp = self.clock.unix_ns(tilt3d_common::clock::monotonic_ns()) as i64;
        let att = graph::attachment(self.sequence, stamp, &self.gid);
        match self.publisher.put(ZBytes::from(&self.buf[..])).attachment(ZBytes::from(&att[..])).wait() {
            Ok(()) => Sent::Bytes(self.buf.len()),
            Err(e) => {
                tracing::debug!(topic = %self.fqn, error = %e, "put failed");
                Sent::LinkDown
            }
        }
    }
}

/// `~/costmap` and `~/elevation`: a tile through its encoder ([`TileEncoder`]).
pub struct TileSink<E> {
    pub topic: Ros2Topic,
    encoder: E,
}

impl<E: TileEncoder> TileSink<E> {
    pub fn new(topic: Ros2Topic, encoder: E) -> Self {
        Self { topic, encoder }
    }
}

impl<E: TileEncoder> Sink<GridTile> for TileSink<E> {
    fn send(&mut self, tile: &GridTile) -> Sent {
        self.encoder.encode(&mut self.topic.buf, tile, &self.topic.clock);
        self.topic.put()
    }
}

/// `~/front_strip`: the verdict navigation reads.
pub struct FrontStripSink {
    pub topic: Ros2Topic,
    frame: String,
}

impl FrontStripSink {
    pub fn new(topic: Ros2Topic, frames: &Ros2Frames) -> Self {
        Self { topic, frame: frames.map.clone() }
    }
}

impl Sink<FlatnessVerdict> for FrontStripSink {
    fn send(&mut self, v: &FlatnessVerdict) -> Sent {
        msgs::front_strip(&mut self.topic.buf, v, &self.topic.clock, &self.frame);
        self.topic.put()
    }
}

/// `~/scan`: each scan as a `LaserScan` in the laser frame.
pub struct LaserScanSink {
    pub topic: Ros2Topic,
    frame: String,
}

impl LaserScanSink {
    pub fn new(topic: Ros2Topic, frames: &Ros2Frames) -> Self {
        Self { topic, frame: frames.laser.clone() }
    }
}

impl Sink<ScanPacket> for LaserScanSink {
    fn send(&mut self, s: &ScanPacket) -> Sent {
        match msgs::laser_scan(&mut self.topic.buf, s, &self.topic.clock, &self.frame) {
            Some(()) => self.topic.put(),
            None => Sent::Refused,
        }
    }
}

/// The newest turntable state, shared by the turntable lane and the TF sink.
pub type TableCell = Rc<Cell<Option<TurntableState>>>;

/// Keeps the newest turntable state for the TF sink (sends nothing).
pub struct TableTap(pub TableCell);

impl Sink<TurntableState> for TableTap {
    fn send(&mut self, s: &TurntableState) -> Sent {
        self.0.set(Some(*s));
        Sent::Bytes(0)
    }
}

/// `/tf`: the frames of Eq. 1–6 at each pose (docs/ros2.md).
pub struct TfSink {
    pub topic: Ros2Topic,
    encoder: TfEncoder,
    table: TableCell,
}

impl TfSink {
    pub fn new(topic: Ros2Topic, cfg: &RobotConfig, table: TableCell) -> Self {
        Self { topic, encoder: TfEncoder::new(cfg), table }
    }
}

impl Sink<PoseStamped> for TfSink {
    fn send(&mut self, p: &PoseStamped) -> Sent {
        let table = self.table.get();
        match self.encoder.encode(&mut self.topic.buf, p, table.as_ref(), &self.topic.clock) {
            Some(()) => self.topic.put(),
            None => Sent::Refused,
        }
    }
}
