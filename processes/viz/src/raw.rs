//! Schemas of the raw channels (shared-types/src/recording.rs): a recording
//! carries every wire message as its `#[repr(C)]` bytes, with a schema whose
//! name is the iceoryx2 type name (it carries the wire version) and whose
//! data is a human-readable description of the layout, generated from the
//! types themselves (`offset_of!`, `size_of`), so it cannot drift from them.

use core::mem::{align_of, offset_of, size_of};

use bytemuck::Pod;
use iceoryx2::prelude::ZeroCopySend;
use tilt3d_shared_types::recording::{
    RAW_FLATNESS_TOPIC, RAW_MAP_TILE_TOPIC, RAW_POSE_TOPIC, RAW_SCAN_TOPIC, RAW_TURNTABLE_STATE_TOPIC,
};
use tilt3d_shared_types::{FlatnessVerdict, GridTile, MAX_BEAMS, PoseStamped, ScanPacket, TILE_CELLS, TurntableState};

/// A wire type that has a raw channel.
pub trait RawWire: Pod + ZeroCopySend {
    /// The raw channel's topic.
    const TOPIC: &'static str;
    /// The layout description (schema data).
    fn layout() -> String;
    /// The iceoryx2 type name = the schema name.
    fn schema_name() -> &'static str {
        // SAFETY: type_name() only returns the literal the derive generated.
        unsafe { <Self as ZeroCopySend>::type_name() }
    }
}

macro_rules! layout {
    ($ty:ty, $doc:expr, $($field:ident : $kind:expr),+ $(,)?) => {{
        let mut s = format!(
            "{}: #[repr(C)], little-endian, {} bytes, align {}. {}\nfield offset type\n",
            <$ty as RawWire>::schema_name(),
            size_of::<$ty>(),
            align_of::<$ty>(),
            $doc
        );
        $( s.push_str(&format!("{} {} {}\n", stringify!($field), offset_of!($ty, $field), $kind)); )+
        s
    }};
}

impl RawWire for ScanPacket {
    const TOPIC: &'static str = RAW_SCAN_TOPIC;
    fn layout() -> String {
        layout!(ScanPacket,
            "Beam j at start_angle_cdeg/100 + j*resolution_cdeg/100 deg; ranges in `unit` (0 cm, 1 mm), values >= 8192 are no-echo codes.",
            seq: "u64",
            first_beam_stamp_ns: "u64",
            last_beam_stamp_ns: "u64",
            host_receive_stamp_ns: "u64",
            publish_stamp_ns: "u64",
            start_angle_cdeg: "i16",
            resolution_cdeg: "u16",
            field_of_view_deg: "u16",
            value_count: "u16",
            interlace: "u8",
            unit: "u8",
            telegram_status: "u8",
            _reserved: "u8",
            flagged_beams: "u16",
            _reserved2: "[u8; 2]",
            reply_wait_us: "u32",
            ranges: format!("[u16; {MAX_BEAMS}]"),
            _pad: "[u8; 2]",
        )
    }
}

impl RawWire for TurntableState {
    const TOPIC: &'static str = RAW_TURNTABLE_STATE_TOPIC;
    fn layout() -> String {
        layout!(TurntableState,
            "Stamps CLOCK_MONOTONIC ns; pan/pitch degrees (pitch negative = looking down).",
            seq: "u64",
            stamp_ns: "u64",
            pan_deg: "f64",
            pitch_deg: "f64",
            pan_rate_dps: "f64",
            pitch_rate_dps: "f64",
            flags: "u32",
            fault_bits: "u32",
        )
    }
}

impl RawWire for PoseStamped {
    const TOPIC: &'static str = RAW_POSE_TOPIC;
    fn layout() -> String {
        layout!(PoseStamped,
            "World pose of the robot frame (Eq. 6): metres, degrees.",
            seq: "u64",
            stamp_ns: "u64",
            x_m: "f64",
            y_m: "f64",
            z_m: "f64",
            heading_deg: "f64",
            pitch_deg: "f64",
            roll_deg: "f64",
            linear_velocity_mps: "f64",
            angular_velocity_dps: "f64",
            position_sigma_m: "f64",
            heading_sigma_deg: "f64",
            flags: "u32",
            _reserved: "u32",
        )
    }
}

impl RawWire for GridTile {
    const TOPIC: &'static str = RAW_MAP_TILE_TOPIC;
    fn layout() -> String {
        layout!(GridTile,
            "Cell (a, b) = grid cell (origin_m + a, origin_n + b) at index a*100 + b; elevation in height steps, i16::MIN unknown; obstacle -1 unknown, 0 free, 1..9.",
            seq: "u64",
            stamp_ns: "u64",
            scan_seq: "u64",
            scan_receive_stamp_ns: "u64",
            origin_m: "i32",
            origin_n: "i32",
            robot_x_mm: "i32",
            robot_y_mm: "i32",
            robot_heading_cdeg: "i32",
            _reserved: "u32",
            elevation_steps: format!("[i16; {}]", TILE_CELLS * TILE_CELLS),
            obstacle: format!("[i8; {}]", TILE_CELLS * TILE_CELLS),
        )
    }
}

impl RawWire for FlatnessVerdict {
    const TOPIC: &'static str = RAW_FLATNESS_TOPIC;
    fn layout() -> String {
        layout!(FlatnessVerdict,
            "Front strip verdict; state 0 free, 1 obstacle, 2 unknown.",
            seq: "u64",
            stamp_ns: "u64",
            scan_seq: "u64",
            scan_receive_stamp_ns: "u64",
            worst_gradient_cm: "f32",
            obstacle_cells: "u16",
            unknown_cells: "u16",
            known_cells: "u16",
            state: "u8",
            degraded: "u8",
            _reserved: "[u8; 4]",
        )
    }
}

/// Decodes a raw channel's message: exactly `size_of::<T>()` bytes, any alignment.
pub fn decode<T: RawWire>(bytes: &[u8]) -> Option<T> {
    (bytes.len() == size_of::<T>()).then(|| bytemuck::pod_read_unaligned(bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schema_names_are_the_iceoryx_type_names() {
        let v = tilt3d_shared_types::WIRE_VERSION;
        assert_eq!(ScanPacket::schema_name(), format!("tilt3d.ScanPacket.v{v}"));
        assert_eq!(GridTile::schema_name(), format!("tilt3d.GridTile.v{v}"));
        assert_eq!(<FlatnessVerdict as RawWire>::TOPIC, "/tilt3d/raw/flatness");
    }

    #[test]
    fn layouts_name_every_field_with_its_offset() {
        let l = ScanPacket::layout();
        let head = format!("{}: #[repr(C)], little-endian, 864 bytes, align 8.", ScanPacket::schema_name());
        assert!(l.starts_with(&head), "{l}");
        assert!(l.contains("\nranges 60 [u16; 401]\n"), "{l}");
        assert!(GridTile::layout().contains("\nobstacle 20056 [i8; 10000]\n"));
        assert!(PoseStamped::layout().contains("\nflags 96 u32\n"));
    }

    #[test]
    fn decode_roundtrips_and_refuses_wrong_sizes() {
        let mut s = ScanPacket::zeroed();
        s.seq = 99;
        s.ranges[400] = 1234;
        let bytes = bytemuck::bytes_of(&s).to_vec();
        // An odd offset: MCAP data has no alignment guarantee.
        let mut shifted = vec![0u8];
        shifted.extend_from_slice(&bytes);
        assert_eq!(decode::<ScanPacket>(&shifted[1..]), Some(s));
        assert_eq!(decode::<ScanPacket>(&bytes[1..]), None);
    }
}
