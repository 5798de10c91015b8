//! The three payloads of the transport bench, each in two forms: the
//! fixed-layout wire type that iceoryx2 carries in place (and the raw-bytes
//! socket sends as it is), and the serde struct with `Vec`s a user would
//! write for a socket instead.
//!
//! Both forms are produced the same way: every cell is written once per
//! message (what a scanner or mapper does when it fills its output), so the
//! work that differs between the transports is only what the transport adds.

use std::fmt::Debug;

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use tilt3d_shared_types::{GridTile, RangeUnit, ScanPacket, TILE_CELLS};

/// Side of the whole-map layer: the 300 × 300-cell (9 m × 9 m) area of
/// docs/system.md §9 (obstacle forgetting), 3 cm cells.
pub const LAYER_CELLS: usize = 300;

/// Beams of the 180°/0.5° scan the group runs (docs/system.md §1).
const SCAN_BEAMS: usize = 361;

/// One elevation layer of the whole 300 × 300 map, ~176 KiB: what a map
/// server would publish for a planner. Bench-local; not a group service.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable, ZeroCopySend)]
#[type_name("tilt3d-bench.MapLayer.v1")]
pub struct MapLayer {
    pub seq: u64,
    /// When the sender finished writing this message (CLOCK_MONOTONIC).
    pub stamp_ns: u64,
    /// On a reply: when the replier received the message it answers.
    pub peer_receive_stamp_ns: u64,
    pub origin_m: i32,
    pub origin_n: i32,
    /// Elevation in 2 cm steps (Eq. 8), row-major.
    pub elevation_steps: [i16; LAYER_CELLS * LAYER_CELLS],
}

const _: () = assert!(core::mem::size_of::<MapLayer>() == 32 + 2 * LAYER_CELLS * LAYER_CELLS);
const _: () = assert!(core::mem::align_of::<MapLayer>() == 8);

/// What the ping-pong needs of a message, whatever its form.
pub trait Msg {
    /// Writes the message's content for sequence number `seq`: every cell.
    fn produce(&mut self, seq: u64);
    /// The send stamp (written last, after `produce`) and, on a reply, when
    /// the peer received the message it answers.
    fn set_stamps(&mut self, send_stamp_ns: u64, peer_receive_stamp_ns: u64);
    fn seq(&self) -> u64;
    fn send_stamp_ns(&self) -> u64;
    fn peer_receive_stamp_ns(&self) -> u64;
    /// Whether the content is what `produce(self.seq())` wrote (first,
    /// middle and last cell and the length): proves the bytes arrived.
    fn verify(&self) -> bool;
}

/// A payload of the bench: its wire form and its serde form.
pub trait Payload: 'static {
    /// Name in reports and on the command line.
    const NAME: &'static str;
    type Pod: Msg + bytemuck::Pod + ZeroCopySend + Debug;
    type Serde: Msg + Serialize + DeserializeOwned;
    /// A serde message with its buffers allocated (the user's long-lived value).
    fn new_serde() -> Self::Serde;
}

/// The four stamp and sequence accessors of a [`Msg`] impl: every form
/// keeps them in fields of its own name.
macro_rules! msg_fields {
    ($seq:ident, $send:ident, $peer:ident) => {
        fn set_stamps(&mut self, send_stamp_ns: u64, peer_receive_stamp_ns: u64) {
            self.$send = send_stamp_ns;
            self.$peer = peer_receive_stamp_ns;
        }
        fn seq(&self) -> u64 {
            self.$seq
        }
        fn send_stamp_ns(&self) -> u64 {
            self.$send
        }
        fn peer_receive_stamp_ns(&self) -> u64 {
            self.$peer
        }
    };
}

/// The cell pattern: depends on the sequence number so a stale or mixed-up
/// message fails [`Msg::verify`]; stays below the no-echo codes (≥ 8192).
/// An add and a mask: cheap and vectorised, so producing a message costs
/// little next to moving it (the production is the same for every transport).
fn cell(seq: u64, i: usize) -> u16 {
    (seq as u16).wrapping_mul(7).wrapping_add(i as u16) & 0x1FFF
}

fn fill_u16(cells: &mut [u16], seq: u64) {
    for (i, c) in cells.iter_mut().enumerate() {
        *c = cell(seq, i);
    }
}

fn fill_i16(cells: &mut [i16], seq: u64) {
    for (i, c) in cells.iter_mut().enumerate() {
        *c = cell(seq, i) as i16;
    }
}

/// Obstacle memory stays within 0..=7 (Eq. 14 allows up to 9).
fn obstacle(seq: u64, i: usize) -> i8 {
    (cell(seq, i) & 7) as i8
}

fn fill_i8(cells: &mut [i8], seq: u64) {
    for (i, c) in cells.iter_mut().enumerate() {
        *c = obstacle(seq, i);
    }
}

fn check<T: PartialEq + Copy>(cells: &[T], len: usize, seq: u64, f: impl Fn(u64, usize) -> T) -> bool {
    cells.len() == len && [0, len / 2, len - 1].iter().all(|&i| cells[i] == f(seq, i))
}

fn check_u16(cells: &[u16], len: usize, seq: u64) -> bool {
    check(cells, len, seq, cell)
}

fn check_i16(cells: &[i16], len: usize, seq: u64) -> bool {
    check(cells, len, seq, |s, i| cell(s, i) as i16)
}

fn check_i8(cells: &[i8], len: usize, seq: u64) -> bool {
    check(cells, len, seq, obstacle)
}

// ---------------------------------------------------------------- scan packet

impl Msg for ScanPacket {
    fn produce(&mut self, seq: u64) {
        self.seq = seq;
        self.start_angle_cdeg = -9000;
        self.resolution_cdeg = 50;
        self.field_of_view_deg = 180;
        self.value_count = SCAN_BEAMS as u16;
        self.interlace = 2;
        self.unit = RangeUnit::Centimetre as u8;
        fill_u16(&mut self.ranges[..SCAN_BEAMS], seq);
    }
    msg_fields!(seq, publish_stamp_ns, host_receive_stamp_ns);
    fn verify(&self) -> bool {
        check_u16(self.ranges(), SCAN_BEAMS, self.seq)
    }
}

/// [`ScanPacket`] as a user would write it for serde: only the valid ranges.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ScanMsg {
    pub seq: u64,
    pub first_beam_stamp_ns: u64,
    pub last_beam_stamp_ns: u64,
    pub host_receive_stamp_ns: u64,
    pub publish_stamp_ns: u64,
    pub start_angle_cdeg: i16,
    pub resolution_cdeg: u16,
    pub field_of_view_deg: u16,
    pub interlace: u8,
    pub unit: u8,
    pub telegram_status: u8,
    pub flagged_beams: u16,
    pub ranges: Vec<u16>,
}

impl Msg for ScanMsg {
    fn produce(&mut self, seq: u64) {
        self.seq = seq;
        self.start_angle_cdeg = -9000;
        self.resolution_cdeg = 50;
        self.field_of_view_deg = 180;
        self.interlace = 2;
        self.unit = RangeUnit::Centimetre as u8;
        self.ranges.resize(SCAN_BEAMS, 0);
        fill_u16(&mut self.ranges, seq);
    }
    msg_fields!(seq, publish_stamp_ns, host_receive_stamp_ns);
    fn verify(&self) -> bool {
        check_u16(&self.ranges, SCAN_BEAMS, self.seq)
    }
}

/// The scan packet payload (864 B on iceoryx2).
pub struct Scan;

impl Payload for Scan {
    const NAME: &'static str = "scan_packet";
    type Pod = ScanPacket;
    type Serde = ScanMsg;
    fn new_serde() -> ScanMsg {
        ScanMsg { ranges: vec![0; SCAN_BEAMS], ..ScanMsg::default() }
    }
}

// ------------------------------------------------------------------ grid tile

const TILE: usize = TILE_CELLS * TILE_CELLS;

impl Msg for GridTile {
    fn produce(&mut self, seq: u64) {
        self.seq = seq;
        self.scan_seq = seq;
        self.origin_m = -50;
        self.origin_n = -50;
        fill_i16(&mut self.elevation_steps, seq);
        fill_i8(&mut self.obstacle, seq);
    }
    msg_fields!(seq, stamp_ns, scan_receive_stamp_ns);
    fn verify(&self) -> bool {
        check_i16(&self.elevation_steps, TILE, self.seq) && check_i8(&self.obstacle, TILE, self.seq)
    }
}

/// [`GridTile`] as a user would write it for serde.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TileMsg {
    pub seq: u64,
    pub stamp_ns: u64,
    pub scan_seq: u64,
    pub scan_receive_stamp_ns: u64,
    pub origin_m: i32,
    pub origin_n: i32,
    pub robot_x_mm: i32,
    pub robot_y_mm: i32,
    pub robot_heading_cdeg: i32,
    pub elevation_steps: Vec<i16>,
    pub obstacle: Vec<i8>,
}

impl Msg for TileMsg {
    fn produce(&mut self, seq: u64) {
        self.seq = seq;
        self.scan_seq = seq;
        self.origin_m = -50;
        self.origin_n = -50;
        self.elevation_steps.resize(TILE, 0);
        self.obstacle.resize(TILE, 0);
        fill_i16(&mut self.elevation_steps, seq);
        fill_i8(&mut self.obstacle, seq);
    }
    msg_fields!(seq, stamp_ns, scan_receive_stamp_ns);
    fn verify(&self) -> bool {
        check_i16(&self.elevation_steps, TILE, self.seq) && check_i8(&self.obstacle, TILE, self.seq)
    }
}

/// The 100 × 100 local map tile payload (~29.3 KiB).
pub struct Tile;

impl Payload for Tile {
    const NAME: &'static str = "grid_tile";
    type Pod = GridTile;
    type Serde = TileMsg;
    fn new_serde() -> TileMsg {
        TileMsg { elevation_steps: vec![0; TILE], obstacle: vec![0; TILE], ..TileMsg::default() }
    }
}

// ------------------------------------------------------------------ map layer

const LAYER: usize = LAYER_CELLS * LAYER_CELLS;

impl Msg for MapLayer {
    fn produce(&mut self, seq: u64) {
        self.seq = seq;
        self.origin_m = -150;
        self.origin_n = -150;
        fill_i16(&mut self.elevation_steps, seq);
    }
    msg_fields!(seq, stamp_ns, peer_receive_stamp_ns);
    fn verify(&self) -> bool {
        check_i16(&self.elevation_steps, LAYER, self.seq)
    }
}

/// [`MapLayer`] as a user would write it for serde.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LayerMsg {
    pub seq: u64,
    pub stamp_ns: u64,
    pub peer_receive_stamp_ns: u64,
    pub origin_m: i32,
    pub origin_n: i32,
    pub elevation_steps: Vec<i16>,
}

impl Msg for LayerMsg {
    fn produce(&mut self, seq: u64) {
        self.seq = seq;
        self.origin_m = -150;
        self.origin_n = -150;
        self.elevation_steps.resize(LAYER, 0);
        fill_i16(&mut self.elevation_steps, seq);
    }
    msg_fields!(seq, stamp_ns, peer_receive_stamp_ns);
    fn verify(&self) -> bool {
        check_i16(&self.elevation_steps, LAYER, self.seq)
    }
}

/// The whole-map 300 × 300 layer payload (~176 KiB).
pub struct Layer;

impl Payload for Layer {
    const NAME: &'static str = "map_layer";
    type Pod = MapLayer;
    type Serde = LayerMsg;
    fn new_serde() -> LayerMsg {
        LayerMsg { elevation_steps: vec![0; LAYER], ..LayerMsg::default() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trip<P: Payload>() {
        let mut pod: Box<P::Pod> = bytemuck::zeroed_box();
        pod.produce(42);
        pod.set_stamps(1_000, 2_000);
        assert!(pod.verify());
        assert_eq!((pod.seq(), pod.send_stamp_ns(), pod.peer_receive_stamp_ns()), (42, 1_000, 2_000));
        // a message of another sequence number, or a changed cell, fails
        let mut other: Box<P::Pod> = bytemuck::zeroed_box();
        other.produce(43);
        let bytes = bytemuck::bytes_of_mut(&mut *other);
        bytes[..8].copy_from_slice(&42u64.to_ne_bytes());
        assert!(!other.verify(), "{}: cells of seq 43 under seq 42 must fail", P::NAME);

        let mut s = P::new_serde();
        s.produce(42);
        s.set_stamps(1_000, 2_000);
        let bytes = postcard::to_stdvec(&s).unwrap();
        let back: P::Serde = postcard::from_bytes(&bytes).unwrap();
        assert!(back.verify());
        assert_eq!((back.seq(), back.send_stamp_ns(), back.peer_receive_stamp_ns()), (42, 1_000, 2_000));
        // truncated bytes are an error, not a panic or a short message
        assert!(postcard::from_bytes::<P::Serde>(&bytes[..bytes.len() / 2]).is_err());
    }

    #[test]
    fn every_payload_round_trips_and_verifies() {
        round_trip::<Scan>();
        round_trip::<Tile>();
        round_trip::<Layer>();
    }

    #[test]
    fn sizes_are_the_ones_reported() {
        assert_eq!(core::mem::size_of::<ScanPacket>(), 864);
        assert_eq!(core::mem::size_of::<GridTile>(), 30_056);
        assert_eq!(core::mem::size_of::<MapLayer>(), 180_032);
    }

    #[test]
    fn cells_stay_below_the_no_echo_codes() {
        assert!((0..100_000u64).all(|s| cell(s, 99_999) < tilt3d_shared_types::NO_ECHO_MIN));
    }
}
