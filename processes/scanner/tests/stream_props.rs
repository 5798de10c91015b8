//! Properties of the streaming decoder (docs/lms2xx-protocol.md §1.1 resync rule).
//!
//! 1. Ground truth: valid telegrams with ACK bytes, garbage and faulted
//!    telegrams between them, fed in random chunks → every intact telegram
//!    exactly once, in order, no faulted one, every ACK surfaced. The faults
//!    are built so that no false candidate can pass the CRC by chance (see
//!    `ground_truth_stream`), which keeps the property exact instead of
//!    "true with probability 1 − 2⁻¹⁶ per false frame".
//! 2. Reference equivalence: on arbitrary byte soup, the decoder's output
//!    equals the by-definition scan (at each offset: a complete valid telegram
//!    starting here is emitted and skipped, else advance one byte), for any
//!    chunking. No panic on any input.

use proptest::prelude::*;
use tilt3d_scanner::codec::{STX, crc16, encode_telegram};
use tilt3d_scanner::stream::{DecoderEvent, Direction, StreamDecoder};

/// Telegram with random command and body; body bytes are never STX so that
/// the only STX bytes inside a telegram are its own and those in LEN/CRC,
/// and never ACK/NAK, which in the body of a rejected telegram are
/// indistinguishable from lone ACK/NAK bytes once the search resumes there.
fn telegram() -> impl Strategy<Value = Vec<u8>> {
    let body_byte = any::<u8>().prop_filter("no STX/ACK/NAK", |b| ![STX, 0x06, 0x15].contains(b));
    (any::<u8>(), prop::collection::vec(body_byte, 1..120)).prop_map(|(cmd, body)| {
        let mut out = vec![0u8; body.len() + 7];
        let n = encode_telegram(0x80, cmd, &body, &mut out).unwrap();
        out.truncate(n);
        out
    })
}

#[derive(Debug, Clone)]
enum Fault {
    None,
    /// Replace one byte at offset ≥ 4 (CMD … CRC) by a different non-STX value.
    /// The SICK CRC detects every single-byte error: the error polynomial is
    /// d(x)·x^k·(1 + x⁷) and 0x8005 = (x+1)(x¹⁵+x+1) cannot divide it for deg d < 8.
    Corrupt {
        offset: usize,
        value: u8,
    },
    /// Cut the telegram after `keep` bytes, followed by a silence the reader
    /// notices (inter-byte timeout → `abort_partial`).
    Truncate {
        keep: usize,
    },
}

#[derive(Debug, Clone)]
enum Gap {
    Nothing,
    Ack,
    /// Bytes 0xF0..=0xFF: never STX, and as a false LEN always > 812.
    Garbage(Vec<u8>),
    /// A false STX whose LEN is > 812.
    FalseLongStx,
    /// A false STX with a host address.
    FalseAddressStx,
}

fn gap() -> impl Strategy<Value = Gap> {
    prop_oneof![
        3 => Just(Gap::Nothing),
        2 => Just(Gap::Ack),
        2 => prop::collection::vec(0xF0u8..=0xFF, 1..20).prop_map(Gap::Garbage),
        1 => Just(Gap::FalseLongStx),
        1 => Just(Gap::FalseAddressStx),
    ]
}

fn fault() -> impl Strategy<Value = Fault> {
    prop_oneof![
        6 => Just(Fault::None),
        2 => (any::<prop::sample::Index>(), any::<u8>()).prop_map(|(i, v)| Fault::Corrupt { offset: i.index(1 << 16), value: v }),
        1 => any::<prop::sample::Index>().prop_map(|i| Fault::Truncate { keep: i.index(1 << 16) }),
    ]
}

/// One piece of the stream; `pause_after` marks a silence (reader aborts the partial).
struct Piece {
    bytes: Vec<u8>,
    pause_after: bool,
}

fn ground_truth_stream(items: &[(Gap, Vec<u8>, Fault)]) -> (Vec<Piece>, Vec<Vec<u8>>, usize, usize) {
    let mut pieces = Vec::new();
    let mut intact = Vec::new();
    let mut acks = 0;
    let mut faulted = 0;
    for (g, t, f) in items {
        let gb = match g {
            Gap::Nothing => vec![],
            Gap::Ack => {
                acks += 1;
                vec![0x06]
            }
            Gap::Garbage(b) => b.clone(),
            Gap::FalseLongStx => vec![0x02, 0x80, 0xFF, 0xFF],
            Gap::FalseAddressStx => vec![0x02, 0x00],
        };
        pieces.push(Piece { bytes: gb, pause_after: false });
        match f {
            Fault::None => {
                intact.push(t.clone());
                pieces.push(Piece { bytes: t.clone(), pause_after: false });
            }
            Fault::Corrupt { offset, value } => {
                faulted += 1;
                let mut c = t.clone();
                let o = 4 + offset % (c.len() - 4);
                let mut v = *value;
                while v == c[o] || [STX, 0x06, 0x15].contains(&v) {
                    v = v.wrapping_add(0x41);
                }
                c[o] = v;
                pieces.push(Piece { bytes: c, pause_after: false });
            }
            Fault::Truncate { keep } => {
                faulted += 1;
                let k = 1 + keep % (t.len() - 1);
                pieces.push(Piece { bytes: t[..k].to_vec(), pause_after: true });
            }
        }
    }
    (pieces, intact, acks, faulted)
}

struct Outcome {
    telegrams: Vec<Vec<u8>>,
    acks: usize,
    rejected: usize,
}

fn drain(dec: &mut StreamDecoder, mut input: &[u8], out: &mut Outcome) {
    while let Some(ev) = dec.decode(&mut input) {
        match ev {
            DecoderEvent::Telegram(t) => out.telegrams.push(t.bytes().to_vec()),
            DecoderEvent::Ack | DecoderEvent::Nak => out.acks += 1,
            DecoderEvent::Rejected(_) => out.rejected += 1,
        }
    }
}

fn abort_all(dec: &mut StreamDecoder, out: &mut Outcome) {
    while dec.abort_partial().is_some() {
        out.rejected += 1;
        drain(dec, &[], out);
    }
}

/// Feeds `bytes` split at `cuts` (positions modulo the length).
fn feed_split(dec: &mut StreamDecoder, bytes: &[u8], cuts: &[usize], out: &mut Outcome) {
    let mut pos: Vec<usize> = cuts.iter().map(|c| if bytes.is_empty() { 0 } else { c % bytes.len() }).collect();
    pos.push(0);
    pos.push(bytes.len());
    pos.sort_unstable();
    for w in pos.windows(2) {
        drain(dec, &bytes[w[0]..w[1]], out);
    }
}

/// The by-definition reference scan of a complete stream (reply direction).
fn reference(stream: &[u8]) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    let mut p = 0;
    while p < stream.len() {
        if stream[p] == STX && p + 4 <= stream.len() && stream[p + 1] & 0x80 != 0 {
            let len = usize::from(u16::from_le_bytes([stream[p + 2], stream[p + 3]]));
            let end = p + len + 6;
            if (2..=812).contains(&len) && end <= stream.len() {
                let crc = u16::from_le_bytes([stream[end - 2], stream[end - 1]]);
                if crc16(&stream[p..end - 2]) == crc {
                    out.push(stream[p..end].to_vec());
                    p = end;
                    continue;
                }
            }
        }
        p += 1;
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn every_intact_telegram_exactly_once_and_no_faulted_one(
        items in prop::collection::vec((gap(), telegram(), fault()), 1..25),
        cuts in prop::collection::vec(any::<usize>(), 0..40),
    ) {
        let (pieces, intact, acks, faulted) = ground_truth_stream(&items);
        let mut dec = StreamDecoder::new(Direction::FromDevice);
        // A rejected telegram's CMD/LEN/CRC bytes are searched again and may
        // hold 06/15, which then read as lone ACK/NAK: exact ACK counts are
        // only defined for streams without faulted telegrams.
        let ack_wanted = faulted == 0;
        dec.set_ack_wanted(ack_wanted);
        let mut out = Outcome { telegrams: vec![], acks: 0, rejected: 0 };
        // Pieces up to a pause form one contiguous run split at random points.
        let mut run = Vec::new();
        for p in &pieces {
            run.extend_from_slice(&p.bytes);
            if p.pause_after {
                feed_split(&mut dec, &run, &cuts, &mut out);
                run.clear();
                abort_all(&mut dec, &mut out);
            }
        }
        feed_split(&mut dec, &run, &cuts, &mut out);
        abort_all(&mut dec, &mut out);
        prop_assert_eq!(&out.telegrams, &intact);
        prop_assert_eq!(out.acks, if ack_wanted { acks } else { 0 });
        prop_assert!(out.rejected >= faulted, "{} rejections for {} faulted telegrams", out.rejected, faulted);
        prop_assert_eq!(dec.stats().telegrams as usize, intact.len());
        prop_assert_eq!(dec.stats().rejected() as usize, out.rejected);
    }

    #[test]
    fn matches_the_reference_scan_on_arbitrary_bytes(
        parts in prop::collection::vec(prop_oneof![
            telegram(),
            prop::collection::vec(any::<u8>(), 0..30),
            Just(vec![0x02, 0x80]),
            (0u16..900).prop_map(|l| { let b = l.to_le_bytes(); vec![0x02, 0x80, b[0], b[1]] }),
        ], 0..30),
        flips in prop::collection::vec((any::<usize>(), any::<u8>()), 0..8),
        cuts in prop::collection::vec(any::<usize>(), 0..60),
    ) {
        let mut stream: Vec<u8> = parts.concat();
        if !stream.is_empty() {
            for (i, v) in &flips {
                let n = stream.len();
                stream[i % n] = *v;
            }
        }
        let mut dec = StreamDecoder::new(Direction::FromDevice);
        let mut out = Outcome { telegrams: vec![], acks: 0, rejected: 0 };
        feed_split(&mut dec, &stream, &cuts, &mut out);
        abort_all(&mut dec, &mut out);
        prop_assert_eq!(out.telegrams, reference(&stream));
        prop_assert!(!dec.has_partial());
    }

    #[test]
    fn host_direction_never_panics(bytes in prop::collection::vec(any::<u8>(), 0..3000), cuts in prop::collection::vec(any::<usize>(), 0..20)) {
        let mut dec = StreamDecoder::new(Direction::FromHost);
        dec.set_ack_wanted(true);
        let mut out = Outcome { telegrams: vec![], acks: 0, rejected: 0 };
        feed_split(&mut dec, &bytes, &cuts, &mut out);
        abort_all(&mut dec, &mut out);
        for t in &out.telegrams {
            prop_assert!(tilt3d_scanner::codec::parse_telegram(t).is_ok());
        }
    }
}
