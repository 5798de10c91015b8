//! Every vector of `tests/data/lms-telegrams/lms2xx-vectors.txt` and the real B0 telegram
//! `tests/data/lms-telegrams/dtu_usick_sim361.hex`, read in place.

use std::path::PathBuf;

use tilt3d_scanner::codec::{
    Baud, DEFAULT_PASSWORD, MeasuringMode, ModeSwitch, ModeSwitchResult, Reply, Request, ScanGeometry, ValueUnit,
    Variant, parse_telegram,
};
use tilt3d_scanner::scan::{ScanFormat, fill_scan_packet};
use tilt3d_shared_types::{NO_ECHO_DAZZLE, NO_ECHO_INVALID, NO_ECHO_OUT_OF_RANGE, RangeUnit, ScanPacket};

fn test_data(rel: &str) -> PathBuf {
    // The workspace root is two levels up; the vendored data is in tests/data.
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/data").join(rel)
}

fn hex(s: &str) -> Vec<u8> {
    s.split_whitespace().map(|h| u8::from_str_radix(h, 16).unwrap_or_else(|_| panic!("bad hex {h:?}"))).collect()
}

/// (bytes, meaning) of each vector line.
fn vectors() -> Vec<(Vec<u8>, String)> {
    let path = test_data("lms-telegrams/lms2xx-vectors.txt");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .filter(|l| !l.trim_start().starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let (h, meaning) = l.split_once("->").unwrap_or_else(|| panic!("no '->' in {l:?}"));
            (hex(h), meaning.trim().to_string())
        })
        .collect()
}

/// What each request vector must decode to (and our encoder must produce).
fn expected_request(bytes: &[u8]) -> Option<Request<'static>> {
    let v = |a, r| Request::SetVariant(Variant { angle_deg: a, resolution_cdeg: r });
    Some(match bytes {
        [2, 0, 1, 0, 0x31, ..] => Request::Status,
        [2, 0, 2, 0, 0x20, 0x24, ..] => Request::SwitchMode(ModeSwitch::StreamAll),
        [2, 0, 2, 0, 0x20, 0x25, ..] => Request::SwitchMode(ModeSwitch::OnRequest),
        [2, 0, 2, 0, 0x20, 0x40, ..] => Request::SwitchMode(ModeSwitch::Baud(Baud::B38400)),
        [2, 0, 2, 0, 0x20, 0x41, ..] => Request::SwitchMode(ModeSwitch::Baud(Baud::B19200)),
        [2, 0, 2, 0, 0x20, 0x42, ..] => Request::SwitchMode(ModeSwitch::Baud(Baud::B9600)),
        [2, 0, 2, 0, 0x20, 0x48, ..] => Request::SwitchMode(ModeSwitch::Baud(Baud::B500000)),
        [2, 0, 0x0A, 0, 0x20, 0x00, ..] => Request::SwitchMode(ModeSwitch::Installation(DEFAULT_PASSWORD)),
        [2, 0, 5, 0, 0x3B, 0xB4, 0, 0x32, 0, ..] => v(180, 50),
        [2, 0, 5, 0, 0x3B, 0x64, 0, 0x19, 0, ..] => v(100, 25),
        [2, 0, 5, 0, 0x3B, 0xB4, 0, 0x64, 0, ..] => v(180, 100),
        [2, 0, 2, 0, 0x30, 0x01, ..] => Request::RequestScan,
        [2, 0, 1, 0, 0x74, ..] => Request::ReadConfig,
        [2, 0, 1, 0, 0x3A, ..] => Request::Type,
        [2, 0, 1, 0, 0x32, ..] => Request::Errors,
        [2, 0, 1, 0, 0x10, ..] => Request::Reset,
        _ => return None,
    })
}

#[test]
fn every_vector_has_a_valid_crc_and_decodes_to_its_meaning() {
    let vs = vectors();
    assert_eq!(vs.len(), 24, "the file lists 24 vectors (docs/lms2xx-protocol.md §1.2)");
    let mut requests = 0;
    let mut replies = 0;
    for (bytes, meaning) in &vs {
        let t = parse_telegram(bytes).unwrap_or_else(|e| panic!("{meaning}: {e}"));
        if t.is_reply() {
            replies += 1;
            let r = Reply::decode(&t).unwrap_or_else(|e| panic!("{meaning}: {e}"));
            check_reply(&r, bytes, meaning);
            // Our encoder reproduces the vector byte for byte.
            let mut out = [0u8; 1024];
            let n = r.encode(t.address() & 0x7F, &mut out).unwrap();
            assert_eq!(&out[..n], bytes.as_slice(), "{meaning}");
        } else {
            requests += 1;
            let want = expected_request(bytes).unwrap_or_else(|| panic!("no expectation for request {meaning}"));
            assert_eq!(Request::decode(&t).unwrap(), want, "{meaning}");
            assert_eq!(want.frame(0).unwrap().as_bytes(), bytes.as_slice(), "{meaning}");
        }
    }
    assert_eq!((requests, replies), (16, 8));
}

fn check_reply(r: &Reply<'_>, bytes: &[u8], meaning: &str) {
    match (bytes[1], bytes[4], *r) {
        (0x80, 0xA0, Reply::ModeSwitched { result, status }) if bytes[5] == 0 => {
            assert_eq!((result, status), (ModeSwitchResult::Accepted, 0x10), "{meaning}")
        }
        (0x80, 0xA0, Reply::ModeSwitched { result, .. }) => {
            assert_eq!(result, ModeSwitchResult::WrongPassword, "{meaning}")
        }
        (0x81, 0xA0, Reply::ModeSwitched { result, .. }) => assert_eq!(result, ModeSwitchResult::Accepted, "{meaning}"),
        (_, 0xBB, Reply::Variant { accepted, variant, status }) => {
            assert!(accepted, "{meaning}");
            assert_eq!(variant.geometry(), Some(ScanGeometry::DEFAULT), "{meaning}");
            assert_eq!(status, 0x10);
        }
        (_, 0x92, Reply::IncorrectCommand { status }) => assert_eq!(status, 0x10),
        (_, 0x91, Reply::ResetConfirmed { status }) => assert_eq!(status, 0x10),
        (_, 0xB2, Reply::Errors { entries, status }) => assert_eq!((entries.len(), status), (0, 0x10)),
        (_, 0xB0, Reply::Scan(s)) => {
            // "100 deg/1 deg, count word 0x4065 = 101 values, mm; v0 >max, v1 dazzle,
            //  v2 invalid, v3 = 1234 mm + bit 13, v50 = 2000 mm, rest 1500 mm; status 10"
            assert_eq!((s.count_word(), s.value_count(), s.unit(), s.status()), (0x4065, 101, ValueUnit::Mm, 0x10));
            let fmt =
                ScanFormat { geometry: ScanGeometry::new(100, 100).unwrap(), measuring_mode: MeasuringMode::DEFAULT };
            let mut p = ScanPacket::zeroed();
            let sum = fill_scan_packet(&s, &fmt, &mut p).unwrap();
            let r = p.ranges();
            assert_eq!(&r[..4], &[NO_ECHO_OUT_OF_RANGE, NO_ECHO_DAZZLE, NO_ECHO_INVALID, 1234]);
            assert_eq!(r[50], 2000);
            assert!(r.iter().enumerate().all(|(j, &v)| j < 4 || j == 50 || v == 1500));
            assert_eq!((p.unit, p.flagged_beams, sum.no_echo), (RangeUnit::Millimetre as u8, 1, 3));
            assert_eq!((p.start_angle_cdeg, p.resolution_cdeg, p.interlace), (-5000, 100, 1));
        }
        _ => panic!("unexpected decode {r:?} for {meaning}"),
    }
}

#[test]
fn real_dtu_telegram_decodes_to_the_readme_figures() {
    let path = test_data("lms-telegrams/dtu_usick_sim361.hex");
    let bytes = hex(&std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())));
    // README: 732 bytes, STX 02, address 80, LEN 0x02D6, count word 0x4169, status 0x10, CRC 0x4764.
    assert_eq!(bytes.len(), 732);
    let t = parse_telegram(&bytes).unwrap();
    assert_eq!((t.address(), t.crc()), (0x80, 0x4764));
    assert_eq!(u16::from_le_bytes([bytes[2], bytes[3]]), 0x02D6);
    let Reply::Scan(s) = Reply::decode(&t).unwrap() else { panic!("not a B0") };
    assert_eq!((s.count_word(), s.value_count(), s.unit(), s.status()), (0x4169, 361, ValueUnit::Mm, 0x10));
    assert!(!s.is_partial());
    // After masking with 0x1FFF: min 407, max 4769, v[0] 2251, v[180] 3289, sum 811 618; 89 with bit 13.
    let masked: Vec<u32> = s.raw_values().map(|v| u32::from(v & 0x1FFF)).collect();
    assert_eq!(masked.iter().min(), Some(&407));
    assert_eq!(masked.iter().max(), Some(&4769));
    assert_eq!((masked[0], masked[180]), (2251, 3289));
    assert_eq!(masked.iter().sum::<u32>(), 811_618);
    assert_eq!(s.raw_values().filter(|v| v & 0x2000 != 0).count(), 89);

    // The same figures survive the conversion into a ScanPacket (8 m mode 0x00).
    let mut p = ScanPacket::zeroed();
    let sum = fill_scan_packet(&s, &ScanFormat::default(), &mut p).unwrap();
    let r: Vec<u32> = p.ranges().iter().map(|&v| u32::from(v)).collect();
    assert_eq!(r, masked);
    assert_eq!((p.flagged_beams, sum.no_echo, p.value_count, p.interlace), (89, 0, 361, 2));
    assert_eq!(p.unit, RangeUnit::Millimetre as u8);
}

#[test]
fn every_peer_host_telegram_is_a_valid_request() {
    let path = test_data("lms-telegrams/peer_host_telegrams.txt");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut n = 0;
    for line in text.lines().filter(|l| !l.starts_with('#') && !l.trim().is_empty()) {
        let (_, h) = line.split_once(' ').unwrap();
        let bytes: Vec<u8> = (0..h.len()).step_by(2).map(|i| u8::from_str_radix(&h[i..i + 2], 16).unwrap()).collect();
        let t = parse_telegram(&bytes).unwrap_or_else(|e| panic!("{line}: {e}"));
        let r = Request::decode(&t).unwrap_or_else(|e| panic!("{line}: {e}"));
        assert!(!matches!(r, Request::Other { .. }), "{line} decoded as {r:?}");
        n += 1;
    }
    assert_eq!(n, 16);
}
