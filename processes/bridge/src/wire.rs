//! The group's wire types on Zenoh: which iceoryx2 service goes to which key
//! expression, and how a sample names its type.
//!
//! A payload is the wire type's bytes exactly as they sit in shared memory
//! (`#[repr(C)]`, little-endian, layout pinned by `tilt3d-shared-types` and
//! documented field by field in the README). The sample's encoding is
//! `application/octet-stream;<type name>`, where the type name is the one
//! iceoryx2 checks (`tilt3d.GridTile.v2`): it carries the wire version, so a
//! subscriber built from another version refuses the sample by name instead
//! of misreading its bytes.
//!
//! Keys put the robot's id after the first segment of the service name:
//! `tilt3d/map/tile` on robot `r1` is `tilt3d/r1/map/tile`, so
//! `tilt3d/*/map/tile` is every robot's tiles.

use bytemuck::Pod;
use iceoryx2::prelude::ZeroCopySend;
use tilt3d_shared_types::services;
use tilt3d_shared_types::{
    FlatnessVerdict, GridTile, Heartbeat, PoseStamped, ScanPacket, TurntableCommand, TurntableReply, TurntableState,
};

/// The encoding's MIME part; the schema after `;` names the type.
pub const MIME: &str = "application/octet-stream";

/// The iceoryx2 type name of `T` (`tilt3d.<Type>.v<WIRE_VERSION>`).
pub fn type_name<T: ZeroCopySend>() -> &'static str {
    // SAFETY: type_name() only returns the literal the derive generated.
    unsafe { <T as ZeroCopySend>::type_name() }
}

/// The full encoding string of `T`'s samples.
pub fn encoding_of<T: ZeroCopySend>() -> String {
    format!("{MIME};{}", type_name::<T>())
}

/// One stream of the group that the bridge can carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stream {
    /// Short name, used in counters and logs.
    pub name: &'static str,
    /// The iceoryx2 service it comes from.
    pub service: &'static str,
    /// The wire type's name (with its version) and size.
    pub type_name: &'static str,
    pub size: usize,
}

impl Stream {
    fn of<T: ZeroCopySend>(name: &'static str, service: &'static str) -> Self {
        Self { name, service, type_name: type_name::<T>(), size: core::mem::size_of::<T>() }
    }

    /// The stream's key on robot `robot`.
    pub fn key(&self, robot: &str) -> String {
        robot_key(robot, self.service)
    }

    /// Every robot's samples of this stream (`tilt3d/*/…`).
    pub fn key_all_robots(&self) -> String {
        robot_key("*", self.service)
    }
}

/// The streams, by name.
pub fn tile() -> Stream {
    Stream::of::<GridTile>("tile", services::MAP_TILE)
}
pub fn flatness() -> Stream {
    Stream::of::<FlatnessVerdict>("flatness", services::FLATNESS)
}
pub fn pose() -> Stream {
    Stream::of::<PoseStamped>("pose", services::POSE)
}
pub fn turntable() -> Stream {
    Stream::of::<TurntableState>("turntable", services::TURNTABLE_STATE)
}
pub fn heartbeat() -> Stream {
    Stream::of::<Heartbeat>("heartbeat", services::HEARTBEAT)
}
pub fn scan() -> Stream {
    Stream::of::<ScanPacket>("scan", services::SCAN)
}

/// The turntable command queryable: a query carries a `TurntableCommand`,
/// the reply a `TurntableReply`.
pub fn command_key(robot: &str) -> String {
    robot_key(robot, services::TURNTABLE_COMMAND)
}
pub fn command_type() -> &'static str {
    type_name::<TurntableCommand>()
}
pub fn reply_type() -> &'static str {
    type_name::<TurntableReply>()
}

/// `tilt3d/<rest>` → `tilt3d/<robot>/<rest>`.
pub fn robot_key(robot: &str, service: &str) -> String {
    match service.split_once('/') {
        Some((head, rest)) => format!("{head}/{robot}/{rest}"),
        None => format!("{service}/{robot}"),
    }
}

/// The robot id of a key `tilt3d/<robot>/…`, if it is a valid id.
pub fn robot_of_key(key: &str) -> Option<&str> {
    let mut parts = key.split('/');
    let (Some("tilt3d"), Some(robot), Some(_)) = (parts.next(), parts.next(), parts.next()) else {
        return None;
    };
    tilt3d_config::check_robot_id(robot).is_ok().then_some(robot)
}

/// Why a sample was refused. Each one is a counted drop on the receiving side.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("encoding {got:?} is not {MIME};<type>")]
    NotOurs { got: String },
    #[error("carries {got}, built for {want}: sender and receiver come from different wire versions")]
    WrongVersion { got: String, want: &'static str },
    #[error("carries {got}, expected {want}")]
    WrongType { got: String, want: &'static str },
    #[error("{type_name} payload of {got} bytes, expected {want}")]
    WrongSize { type_name: &'static str, got: usize, want: usize },
}

/// Checks an encoding string names `T` at this build's wire version.
pub fn check_encoding<T: ZeroCopySend>(encoding: &str) -> Result<(), DecodeError> {
    let want = type_name::<T>();
    let Some(schema) = encoding.strip_prefix(MIME).and_then(|s| s.strip_prefix(';')) else {
        return Err(DecodeError::NotOurs { got: encoding.chars().take(80).collect() });
    };
    if schema == want {
        return Ok(());
    }
    // Same type, other version: `tilt3d.GridTile.v1` against `tilt3d.GridTile.v2`.
    let base = |n: &str| n.rsplit_once(".v").map(|(b, _)| b.to_string());
    let got: String = schema.chars().take(80).collect();
    if base(schema).is_some() && base(schema) == base(want) {
        Err(DecodeError::WrongVersion { got, want })
    } else {
        Err(DecodeError::WrongType { got, want })
    }
}

/// A `T` read from a payload, after checking its encoding and size.
pub fn decode<T: ZeroCopySend + Pod>(encoding: &str, payload: &[u8]) -> Result<T, DecodeError> {
    check_encoding::<T>(encoding)?;
    let want = core::mem::size_of::<T>();
    if payload.len() != want {
        return Err(DecodeError::WrongSize { type_name: type_name::<T>(), got: payload.len(), want });
    }
    // Received bytes carry no alignment promise: an unaligned read copies.
    Ok(bytemuck::pod_read_unaligned(payload))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_carry_the_robot_after_the_first_segment() {
        assert_eq!(tile().key("r1"), "tilt3d/r1/map/tile");
        assert_eq!(heartbeat().key("r1"), "tilt3d/r1/heartbeat");
        assert_eq!(tile().key_all_robots(), "tilt3d/*/map/tile");
        assert_eq!(command_key("r1"), "tilt3d/r1/turntable/command");
        assert_eq!(robot_of_key("tilt3d/r1/map/tile"), Some("r1"));
        for bad in ["tilt3d/r1", "other/r1/map/tile", "tilt3d/r*1/map/tile", "tilt3d//map/tile"] {
            assert_eq!(robot_of_key(bad), None, "{bad}");
        }
    }

    #[test]
    fn a_sample_decodes_only_as_its_own_type_version_and_size() {
        let mut v = FlatnessVerdict::zeroed();
        v.seq = 77;
        v.worst_gradient_cm = 4.5;
        let bytes = bytemuck::bytes_of(&v);
        let enc = encoding_of::<FlatnessVerdict>();
        assert_eq!(
            enc,
            format!("application/octet-stream;tilt3d.FlatnessVerdict.v{}", tilt3d_shared_types::WIRE_VERSION)
        );
        assert_eq!(decode::<FlatnessVerdict>(&enc, bytes), Ok(v));
        // Misaligned receive buffers are read, not trusted to be aligned.
        let mut shifted = vec![0u8; bytes.len() + 1];
        shifted[1..].copy_from_slice(bytes);
        assert_eq!(decode::<FlatnessVerdict>(&enc, &shifted[1..]), Ok(v));

        let old = enc.replace(&format!(".v{}", tilt3d_shared_types::WIRE_VERSION), ".v1");
        assert!(matches!(decode::<FlatnessVerdict>(&old, bytes), Err(DecodeError::WrongVersion { .. })));
        let other = encoding_of::<GridTile>();
        assert!(matches!(decode::<FlatnessVerdict>(&other, bytes), Err(DecodeError::WrongType { .. })));
        assert!(matches!(decode::<FlatnessVerdict>("text/plain", bytes), Err(DecodeError::NotOurs { .. })));
        assert!(matches!(decode::<FlatnessVerdict>("zenoh/bytes", bytes), Err(DecodeError::NotOurs { .. })));
        let e = decode::<FlatnessVerdict>(&enc, &bytes[..47]).unwrap_err();
        assert_eq!(e, DecodeError::WrongSize { type_name: type_name::<FlatnessVerdict>(), got: 47, want: 48 });
        assert!(e.to_string().contains("47") && e.to_string().contains("FlatnessVerdict"), "{e}");
    }

    use bytemuck::Zeroable as _;
}
