//! Decoding throughput for 732-byte B0 telegrams (361 values, the system's
//! 180°/0.5° scan): one telegram through framing + CRC + B0 decode +
//! ScanPacket conversion, and a stream of telegrams through the streaming
//! decoder in 64-byte reads. Criterion reports telegrams/s (elements) and
//! bytes/s.

use criterion::{BenchmarkId, Criterion, Throughput, black_box, criterion_group, criterion_main};
use tilt3d_scanner::codec::{MAX_TELEGRAM_BYTES, Reply, ValueUnit, crc16, encode_scan_reply, parse_telegram};
use tilt3d_scanner::scan::{ScanFormat, fill_scan_packet};
use tilt3d_scanner::stream::{DecoderEvent, Direction, StreamDecoder};
use tilt3d_shared_types::ScanPacket;

fn b0(seed: u16) -> Vec<u8> {
    let values: Vec<u16> = (0..361u16).map(|j| 100 + (j.wrapping_mul(37).wrapping_add(seed)) % 4000).collect();
    let mut out = vec![0u8; MAX_TELEGRAM_BYTES];
    let n = encode_scan_reply(0, ValueUnit::Cm, &values, None, 0x10, &mut out).unwrap();
    out.truncate(n);
    assert_eq!(n, 732);
    out
}

fn bench(c: &mut Criterion) {
    let t = b0(7);
    let fmt = ScanFormat::default();

    let mut g = c.benchmark_group("b0_732");
    g.throughput(Throughput::Bytes(t.len() as u64));
    g.bench_function("crc16", |b| b.iter(|| crc16(black_box(&t[..730]))));
    g.bench_function("parse_decode_convert", |b| {
        let mut p = ScanPacket::zeroed();
        b.iter(|| {
            let tel = parse_telegram(black_box(&t)).unwrap();
            let Reply::Scan(s) = Reply::decode(&tel).unwrap() else { unreachable!() };
            fill_scan_packet(&s, &fmt, &mut p).unwrap();
            black_box(p.ranges[180])
        })
    });
    g.finish();

    // 100 telegrams back to back, with the ACK byte a query reply carries.
    let mut stream = Vec::new();
    for i in 0..100u16 {
        stream.push(0x06);
        stream.extend(b0(i));
    }
    let mut g = c.benchmark_group("stream_decoder");
    g.throughput(Throughput::Elements(100));
    for chunk in [64usize, 4096] {
        g.bench_with_input(BenchmarkId::new("100_telegrams_chunk", chunk), &chunk, |b, &chunk| {
            let mut dec = StreamDecoder::new(Direction::FromDevice);
            b.iter(|| {
                let mut n = 0;
                for c in stream.chunks(chunk) {
                    let mut input = c;
                    while let Some(ev) = dec.decode(&mut input) {
                        if let DecoderEvent::Telegram(t) = ev {
                            n += t.bytes().len();
                        }
                    }
                }
                assert_eq!(n, 73_200);
            })
        });
    }
    g.finish();

    let mut g = c.benchmark_group("stream_decoder_bytes");
    g.throughput(Throughput::Bytes(stream.len() as u64));
    g.bench_function("100_telegrams_chunk_64", |b| {
        let mut dec = StreamDecoder::new(Direction::FromDevice);
        b.iter(|| {
            for c in stream.chunks(64) {
                let mut input = c;
                while dec.decode(&mut input).is_some() {}
            }
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
