//! The inputs tilt3d reads from outside, as fuzz targets: each function
//! takes arbitrary bytes and must return (an error is fine) without a
//! panic, an abort, a hang or an allocation the input size does not
//! justify. `fuzz/fuzz_targets/*.rs` call them under libFuzzer (cargo fuzz,
//! nightly); `tests/corpus.rs` replays every file of `fuzz/corpus/<target>/`
//! and `fuzz/regressions/<target>/` through them on stable, in CI.

use std::path::Path;

/// A fuzz target: arbitrary bytes in, nothing out.
pub type Target = fn(&[u8]);

/// Every target, by the name of its corpus directory.
pub const TARGETS: [(&str, Target); 8] = [
    ("telegram_stream", telegram_stream),
    ("checkpoint", checkpoint),
    ("npy", npy),
    ("map_export_meta", map_export_meta),
    ("mcap", mcap),
    ("carmen", carmen),
    ("tdtk", tdtk),
    ("toml_configs", toml_configs),
];

/// The scanner's receive path: the stream decoder over arbitrary bytes (in
/// arbitrary chunks), and every telegram it frames through `Reply::decode`
/// and `Request::decode`.
pub fn telegram_stream(data: &[u8]) {
    use tilt3d_scanner::codec::{Reply, Request};
    use tilt3d_scanner::stream::{DecoderEvent, Direction, StreamDecoder};
    let split = data.first().map_or(1, |&b| usize::from(b % 64) + 1);
    for direction in [Direction::FromDevice, Direction::FromHost] {
        let mut d = StreamDecoder::new(direction);
        for chunk in data.chunks(split) {
            let mut input = chunk;
            while let Some(ev) = d.decode(&mut input) {
                if let DecoderEvent::Telegram(t) = ev {
                    let _ = Reply::decode(&t);
                    let _ = Request::decode(&t);
                }
            }
        }
    }
    if let Ok(t) = tilt3d_scanner::codec::parse_telegram(data) {
        let _ = Reply::decode(&t);
        let _ = Request::decode(&t);
    }
    crc_fixed_telegrams(data);
}

/// Random bytes almost never pass the CRC, so by themselves they stop at the
/// frame check and never reach the decoders of each command's payload. Here
/// the input is a telegram's address, command and data, framed with a
/// correct LEN and CRC (docs/lms2xx-protocol.md §1), once as the device
/// would send it and once as the host would, through the stream decoder in
/// two chunks and through `parse_telegram`.
fn crc_fixed_telegrams(data: &[u8]) {
    use tilt3d_scanner::codec::{MAX_LEN, MAX_TELEGRAM_BYTES, REPLY_ADDRESS_BIT, Reply, Request, STX, crc16};
    use tilt3d_scanner::stream::{DecoderEvent, Direction, StreamDecoder};
    let Some((&address, body)) = data.split_first() else { return };
    if body.is_empty() || body.len() > MAX_LEN {
        return;
    }
    let mut frame = [0u8; MAX_TELEGRAM_BYTES];
    for (direction, adr) in
        [(Direction::FromDevice, address | REPLY_ADDRESS_BIT), (Direction::FromHost, address & !REPLY_ADDRESS_BIT)]
    {
        let n = body.len() + 6;
        frame[0] = STX;
        frame[1] = adr;
        frame[2..4].copy_from_slice(&(body.len() as u16).to_le_bytes());
        frame[4..4 + body.len()].copy_from_slice(body);
        let crc = crc16(&frame[..n - 2]);
        frame[n - 2..n].copy_from_slice(&crc.to_le_bytes());
        let bytes = &frame[..n];
        if let Ok(t) = tilt3d_scanner::codec::parse_telegram(bytes) {
            let _ = Reply::decode(&t);
            let _ = Request::decode(&t);
        }
        let mut d = StreamDecoder::new(direction);
        let (a, b) = bytes.split_at(n / 2);
        for chunk in [a, b] {
            let mut input = chunk;
            while let Some(ev) = d.decode(&mut input) {
                if let DecoderEvent::Telegram(t) = ev {
                    let _ = Reply::decode(&t);
                    let _ = Request::decode(&t);
                }
            }
        }
    }
}

/// The map checkpoint reader.
pub fn checkpoint(data: &[u8]) {
    let cfg = tilt3d_config::RobotConfig::default();
    if let Ok(mut m) = tilt3d_mapper::Mapper::new(&cfg) {
        let _ = m.restore_checkpoint_bytes(data);
    }
}

/// The `.npy` reader, for every element type the exports use.
pub fn npy(data: &[u8]) {
    use tilt3d_mapper::npy::from_bytes;
    let p = Path::new("fuzz.npy");
    let _ = from_bytes::<f32>(data, p);
    let _ = from_bytes::<i8>(data, p);
    let _ = from_bytes::<u16>(data, p);
    let _ = from_bytes::<u32>(data, p);
}

/// A map export directory whose `meta.json` is the input (with small valid
/// arrays), read and rendered as `tilt3d-render` does.
pub fn map_export_meta(data: &[u8]) {
    let dir = std::env::temp_dir().join(format!("tilt3d-fuzz-meta-{}", std::process::id()));
    if std::fs::create_dir_all(&dir).is_err() {
        return;
    }
    if std::fs::write(dir.join("meta.json"), data).is_err() {
        return;
    }
    // The arrays are the same for every input: written once (fsynced writes
    // would dominate the fuzzer's time).
    if !dir.join("obstacle.npy").exists() {
        let _ = tilt3d_mapper::npy::write(&dir.join("elevation.npy"), &[2, 3], &[0.1f32; 6]);
        let _ = tilt3d_mapper::npy::write(&dir.join("obstacle.npy"), &[2, 3], &[0i8; 6]);
    }
    if let Ok(export) = tilt3d_mapper::read_map_export(&dir) {
        let layers = tilt3d_render::MapLayers::from(&export);
        let overlay = tilt3d_render::Overlay { robot: Some(export.meta.robot), ..Default::default() };
        let _ = tilt3d_render::render(&layers, &overlay);
    }
}

/// The MCAP replay input.
pub fn mcap(data: &[u8]) {
    let _ = tilt3d_replay::mcap::parse_recording(data, "fuzz.mcap");
}

/// The CARMEN log parser.
pub fn carmen(data: &[u8]) {
    let _ = tilt3d_replay::carmen::parse(data, "fuzz.log");
}

/// The 3DTK slice parser.
pub fn tdtk(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = tilt3d_mapper::datasets::tdtk::parse(text, "fuzz.txt");
    }
}

/// The robot configuration and the scenario file.
pub fn toml_configs(data: &[u8]) {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = tilt3d_config::RobotConfig::from_toml_str(text, "fuzz.toml");
        let _ = tilt3d_sim::Scenario::from_toml_str(text, "fuzz.toml");
    }
}
