//! Streaming telegram decoder: bytes in arbitrary chunks → telegrams, lone
//! ACK/NAK bytes and counted rejections, in a fixed buffer.
//!
//! Resynchronisation rule (docs/lms2xx-protocol.md §1.1, §6.1 of docs/system.md): a
//! candidate that fails (address of the wrong direction, LEN out of range,
//! CRC mismatch, or cut short by the caller's inter-byte timeout) is a false
//! STX. Only that one byte is dropped; the search for the next STX restarts
//! at the byte after it, over the bytes the false candidate had swallowed.
//! A real telegram hidden inside a false candidate's span is therefore still
//! found, exactly once. This makes the decoder equivalent to the reference
//! scan "at each offset, emit the telegram that starts here if it is
//! complete and valid and jump past it, else advance one byte", whatever
//! the chunking (the property tests check exactly this).
//!
//! No allocation: one [`MAX_TELEGRAM_BYTES`] buffer; input is consumed only
//! as far as the current candidate needs, so the buffer never overflows.

use crate::codec::{ACK, FRAME_OVERHEAD, MAX_LEN, MAX_TELEGRAM_BYTES, NAK, REPLY_ADDRESS_BIT, STX, Telegram, crc16};

/// Which side's telegrams the decoder accepts (by the address byte, §1.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// LMS→host: address bit 7 set, LEN ≥ 2 (CMD + status). The driver.
    FromDevice,
    /// host→LMS: address bit 7 clear, LEN ≥ 1. The virtual device.
    FromHost,
}

/// Why a candidate telegram was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RejectCause {
    /// STX followed by an address of the other direction.
    BadAddress,
    /// LEN below the minimum or above 812: a false STX.
    BadLength,
    /// Complete frame whose CRC does not match.
    BadCrc,
    /// The caller declared the partial candidate dead ([`StreamDecoder::abort_partial`]).
    Truncated,
}

/// One thing the decoder found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DecoderEvent<'a> {
    /// A lone 0x06 between telegrams while an ACK is awaited.
    Ack,
    /// A lone 0x15 between telegrams while an ACK is awaited.
    Nak,
    /// A framed, CRC-checked telegram. Valid until the next decoder call.
    Telegram(Telegram<'a>),
    /// A candidate that failed; already counted in [`DecoderStats`].
    Rejected(RejectCause),
}

/// What [`StreamDecoder::partial_telegram`] knows of a telegram still arriving.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PartialTelegram {
    pub command: u8,
    /// Bytes of it held so far.
    pub held: usize,
    /// Its whole length by its LEN field, STX to CRC.
    pub declared: usize,
}

/// Running totals since creation (or [`StreamDecoder::reset_stats`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecoderStats {
    pub telegrams: u64,
    pub acks: u64,
    pub naks: u64,
    pub bad_address: u64,
    pub bad_length: u64,
    pub bad_crc: u64,
    pub truncated: u64,
    /// Bytes outside any telegram (garbage, ACK/NAK nobody waited for).
    pub noise_bytes: u64,
}

impl DecoderStats {
    /// All rejected candidates.
    pub fn rejected(&self) -> u64 {
        self.bad_address + self.bad_length + self.bad_crc + self.truncated
    }
}

/// The streaming decoder. See the module docs.
pub struct StreamDecoder {
    buf: [u8; MAX_TELEGRAM_BYTES],
    /// Unprocessed bytes are `buf[head..tail]`; a candidate, if any, starts at `head`.
    head: usize,
    tail: usize,
    /// Length of the telegram handed out last; dropped at the next call.
    emitted: usize,
    direction: Direction,
    ack_wanted: bool,
    stats: DecoderStats,
}

impl StreamDecoder {
    pub fn new(direction: Direction) -> Self {
        Self {
            buf: [0; MAX_TELEGRAM_BYTES],
            head: 0,
            tail: 0,
            emitted: 0,
            direction,
            ack_wanted: false,
            stats: DecoderStats::default(),
        }
    }

    /// While set, lone 0x06 / 0x15 bytes between telegrams are reported as
    /// [`DecoderEvent::Ack`] / [`DecoderEvent::Nak`]; otherwise they are noise.
    pub fn set_ack_wanted(&mut self, wanted: bool) {
        self.ack_wanted = wanted;
    }

    pub fn stats(&self) -> &DecoderStats {
        &self.stats
    }

    pub fn reset_stats(&mut self) {
        self.stats = DecoderStats::default();
    }

    /// Forgets all buffered bytes (after the caller flushed the port).
    pub fn reset(&mut self) {
        self.head = 0;
        self.tail = 0;
        self.emitted = 0;
    }

    /// Bytes held that belong to no emitted telegram yet.
    pub fn buffered(&self) -> usize {
        self.tail - self.head - self.emitted
    }

    /// Whether a candidate telegram is partly received.
    pub fn has_partial(&self) -> bool {
        self.buffered() > 0
    }

    /// Forgets every held byte but the last `n`, which are searched again
    /// from their first (counted as noise, the rest). For a caller that
    /// knows where the bytes that still matter begin: after a request sent
    /// while a reply was arriving, only what came after it holds its ACK.
    pub fn keep_last(&mut self, n: usize) {
        self.release_emitted();
        let held = self.tail - self.head;
        let dropped = held.saturating_sub(n);
        self.head += dropped;
        self.stats.noise_bytes += dropped as u64;
        if self.head == self.tail {
            self.head = 0;
            self.tail = 0;
        }
    }

    /// A candidate telegram partly received whose header is in: its
    /// command, the bytes held and the bytes its LEN declares (frame
    /// included). Not yet CRC-checked: a prediction, not a telegram.
    pub fn partial_telegram(&self) -> Option<PartialTelegram> {
        let held = &self.buf[self.head + self.emitted..self.tail];
        if held.len() < 5 || held[0] != STX {
            return None;
        }
        let len = usize::from(u16::from_le_bytes([held[2], held[3]]));
        (self.min_len()..=MAX_LEN).contains(&len).then_some(PartialTelegram {
            command: held[4],
            held: held.len(),
            declared: len + FRAME_OVERHEAD,
        })
    }

    fn release_emitted(&mut self) {
        if self.emitted > 0 {
            self.head += self.emitted;
            self.emitted = 0;
            if self.head == self.tail {
                self.head = 0;
                self.tail = 0;
            }
        }
    }

    /// The caller's inter-byte timeout expired: the partial candidate is
    /// dead. It is counted as [`RejectCause::Truncated`] and the bytes after
    /// its STX are searched again by the next [`Self::decode`] call (which
    /// may be given an empty input).
    pub fn abort_partial(&mut self) -> Option<RejectCause> {
        self.release_emitted();
        if self.head == self.tail || self.buf[self.head] != STX {
            // Nothing, or left-over bytes that `decode` has yet to search.
            return None;
        }
        self.stats.truncated += 1;
        self.drop_front(1);
        Some(RejectCause::Truncated)
    }

    fn drop_front(&mut self, n: usize) {
        self.head += n;
        if self.head >= self.tail {
            self.head = 0;
            self.tail = 0;
        }
    }

    fn min_len(&self) -> usize {
        match self.direction {
            Direction::FromDevice => 2,
            Direction::FromHost => 1,
        }
    }

    fn address_ok(&self, adr: u8) -> bool {
        match self.direction {
            Direction::FromDevice => adr & REPLY_ADDRESS_BIT != 0,
            Direction::FromHost => adr & REPLY_ADDRESS_BIT == 0,
        }
    }

    fn reject(&mut self, cause: RejectCause) -> Option<DecoderEvent<'_>> {
        match cause {
            RejectCause::BadAddress => self.stats.bad_address += 1,
            RejectCause::BadLength => self.stats.bad_length += 1,
            RejectCause::BadCrc => self.stats.bad_crc += 1,
            RejectCause::Truncated => self.stats.truncated += 1,
        }
        // Drop only the false STX: the next search starts at the byte after it.
        self.drop_front(1);
        Some(DecoderEvent::Rejected(cause))
    }

    /// Consumes bytes from the front of `input` until one event is found,
    /// and returns it; returns `None` when `input` is used up (and the
    /// buffered bytes cannot make progress without more). Call it in a loop
    /// until it returns `None`; a returned telegram borrows the decoder and
    /// stays valid until the next call.
    pub fn decode<'s>(&'s mut self, input: &mut &[u8]) -> Option<DecoderEvent<'s>> {
        self.release_emitted();
        loop {
            // 1. Bytes before a candidate: noise, or the awaited ACK/NAK.
            if self.head == self.tail {
                self.head = 0;
                self.tail = 0;
                let found = if self.ack_wanted {
                    input.iter().position(|&b| b == STX || b == ACK || b == NAK)
                } else {
                    input.iter().position(|&b| b == STX)
                };
                let Some(i) = found else {
                    self.stats.noise_bytes += input.len() as u64;
                    *input = &input[input.len()..];
                    return None;
                };
                self.stats.noise_bytes += i as u64;
                let b = input[i];
                *input = &input[i + 1..];
                match b {
                    ACK => {
                        self.stats.acks += 1;
                        return Some(DecoderEvent::Ack);
                    }
                    NAK => {
                        self.stats.naks += 1;
                        return Some(DecoderEvent::Nak);
                    }
                    _ => {
                        self.buf[0] = STX;
                        self.tail = 1;
                    }
                }
            } else if self.buf[self.head] != STX {
                // Left-over bytes after a rejection: same search inside the buffer.
                let pending = &self.buf[self.head..self.tail];
                let found = if self.ack_wanted {
                    pending.iter().position(|&b| b == STX || b == ACK || b == NAK)
                } else {
                    pending.iter().position(|&b| b == STX)
                };
                match found {
                    None => {
                        self.stats.noise_bytes += pending.len() as u64;
                        self.head = 0;
                        self.tail = 0;
                        continue;
                    }
                    Some(i) => {
                        self.stats.noise_bytes += i as u64;
                        let b = pending[i];
                        self.head += i;
                        match b {
                            ACK | NAK => {
                                self.drop_front(1);
                                if b == ACK {
                                    self.stats.acks += 1;
                                    return Some(DecoderEvent::Ack);
                                }
                                self.stats.naks += 1;
                                return Some(DecoderEvent::Nak);
                            }
                            _ => {}
                        }
                    }
                }
            }

            // 2. A candidate starts at `head`: validate the header as soon as
            //    its bytes are present, so a false STX is given up early.
            let have = self.tail - self.head;
            if have >= 2 && !self.address_ok(self.buf[self.head + 1]) {
                return self.reject(RejectCause::BadAddress);
            }
            let need = if have >= 4 {
                let len = usize::from(u16::from_le_bytes([self.buf[self.head + 2], self.buf[self.head + 3]]));
                if len < self.min_len() || len > MAX_LEN {
                    return self.reject(RejectCause::BadLength);
                }
                len + FRAME_OVERHEAD
            } else {
                4
            };
            if have < need {
                if input.is_empty() {
                    return None;
                }
                if self.head + need > self.buf.len() {
                    self.buf.copy_within(self.head..self.tail, 0);
                    self.tail -= self.head;
                    self.head = 0;
                }
                let take = (need - have).min(input.len());
                self.buf[self.tail..self.tail + take].copy_from_slice(&input[..take]);
                self.tail += take;
                *input = &input[take..];
                continue;
            }

            // 3. Complete: check the CRC (§1.2).
            let frame = &self.buf[self.head..self.head + need];
            let stored = u16::from_le_bytes([frame[need - 2], frame[need - 1]]);
            if crc16(&frame[..need - 2]) != stored {
                return self.reject(RejectCause::BadCrc);
            }
            self.stats.telegrams += 1;
            self.emitted = need;
            let start = self.head;
            return Some(DecoderEvent::Telegram(Telegram::from_checked(&self.buf[start..start + need])));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::{Reply, ValueUnit, encode_scan_reply, encode_telegram};

    /// Collects every event of feeding `chunks`, then aborting whatever is left.
    fn run(dec: &mut StreamDecoder, chunks: &[&[u8]]) -> (Vec<Vec<u8>>, Vec<RejectCause>, usize) {
        let mut telegrams = Vec::new();
        let mut rejected = Vec::new();
        let mut acks = 0;
        let mut on = |ev: DecoderEvent<'_>| match ev {
            DecoderEvent::Telegram(t) => telegrams.push(t.bytes().to_vec()),
            DecoderEvent::Rejected(c) => rejected.push(c),
            DecoderEvent::Ack => acks += 1,
            DecoderEvent::Nak => {}
        };
        for c in chunks {
            let mut input: &[u8] = c;
            while let Some(ev) = dec.decode(&mut input) {
                on(ev);
            }
        }
        while let Some(c) = dec.abort_partial() {
            on(DecoderEvent::Rejected(c));
            let mut empty: &[u8] = &[];
            while let Some(ev) = dec.decode(&mut empty) {
                on(ev);
            }
        }
        (telegrams, rejected, acks)
    }

    fn a0() -> Vec<u8> {
        vec![0x02, 0x80, 0x03, 0x00, 0xA0, 0x00, 0x10, 0x16, 0x0A]
    }

    #[test]
    fn one_byte_at_a_time() {
        let t = a0();
        let chunks: Vec<&[u8]> = t.chunks(1).collect();
        let mut d = StreamDecoder::new(Direction::FromDevice);
        let (tg, rej, _) = run(&mut d, &chunks);
        assert_eq!(tg, vec![t.clone()]);
        assert!(rej.is_empty());
    }

    #[test]
    fn keep_last_searches_only_the_newest_bytes_again() {
        // A B0 that lost a byte swallows the ACK and the next A0 that follow it.
        let mut dead = a0();
        dead[2] = 0x20; // LEN 32: waits for more than the stream brings
        let mut stream = dead.clone();
        stream.push(ACK);
        stream.extend(a0());
        let mut d = StreamDecoder::new(Direction::FromDevice);
        d.set_ack_wanted(true);
        let mut input: &[u8] = &stream;
        assert!(d.decode(&mut input).is_none(), "all swallowed by the dead candidate");
        assert!(d.has_partial());
        // Only the ACK and the A0 came after the caller's request.
        d.keep_last(1 + a0().len());
        let mut input: &[u8] = &[];
        assert_eq!(d.decode(&mut input), Some(DecoderEvent::Ack));
        assert!(matches!(d.decode(&mut input), Some(DecoderEvent::Telegram(t)) if t.bytes() == a0().as_slice()));
        assert_eq!(d.stats().noise_bytes, dead.len() as u64);
    }

    #[test]
    fn a_partial_telegram_tells_its_command_and_declared_length() {
        let t = a0();
        let mut d = StreamDecoder::new(Direction::FromDevice);
        // Until CMD is in, nothing is claimed.
        let mut input: &[u8] = &t[..4];
        assert!(d.decode(&mut input).is_none());
        assert_eq!(d.partial_telegram(), None);
        let mut input: &[u8] = &t[4..t.len() - 1];
        assert!(d.decode(&mut input).is_none());
        let p = d.partial_telegram().unwrap();
        assert_eq!((p.command, p.held, p.declared), (t[4], t.len() - 1, t.len()));
        // Complete: emitted, nothing partial any more.
        let mut input: &[u8] = &t[t.len() - 1..];
        assert!(matches!(d.decode(&mut input), Some(DecoderEvent::Telegram(_))));
        assert_eq!(d.partial_telegram(), None);
    }

    #[test]
    fn bad_crc_then_resync_finds_telegram_inside_the_false_frame() {
        // A false STX whose claimed length (5 → 11 bytes) swallows a real A0.
        let mut s = vec![0x02, 0x80, 0x05, 0x00];
        s.extend(a0());
        let mut d = StreamDecoder::new(Direction::FromDevice);
        let (tg, rej, _) = run(&mut d, &[&s]);
        assert_eq!(tg, vec![a0()]);
        assert_eq!(rej, vec![RejectCause::BadCrc]);
        assert_eq!(d.stats().telegrams, 1);
    }

    #[test]
    fn length_over_812_is_a_false_stx() {
        let mut s = vec![0x02, 0x80, 0x2D, 0x03]; // LEN 813
        s.extend(a0());
        let mut d = StreamDecoder::new(Direction::FromDevice);
        let (tg, rej, _) = run(&mut d, &[&s]);
        assert_eq!(tg, vec![a0()]);
        assert_eq!(rej, vec![RejectCause::BadLength]);
    }

    #[test]
    fn wrong_direction_address_is_rejected_early() {
        let mut s = vec![0x02, 0x00];
        s.extend(a0());
        let mut d = StreamDecoder::new(Direction::FromDevice);
        let (tg, rej, _) = run(&mut d, &[&s]);
        assert_eq!(tg, vec![a0()]);
        assert_eq!(rej, vec![RejectCause::BadAddress]);
    }

    #[test]
    fn truncated_telegram_then_good_one() {
        // First B0 loses its tail; the next A0 ends up inside the first's span.
        let mut b0 = [0u8; 64];
        let n = encode_scan_reply(0, ValueUnit::Cm, &[1000; 20], None, 0x10, &mut b0).unwrap();
        let mut s = b0[..n - 10].to_vec();
        s.extend(a0());
        let mut d = StreamDecoder::new(Direction::FromDevice);
        let (tg, rej, _) = run(&mut d, &[&s]);
        assert_eq!(tg, vec![a0()]);
        assert_eq!(rej, vec![RejectCause::Truncated]);
    }

    #[test]
    fn ack_is_surfaced_only_when_wanted() {
        let mut s = vec![0x06];
        s.extend(a0());
        let mut d = StreamDecoder::new(Direction::FromDevice);
        let (_, _, acks) = run(&mut d, &[&s]);
        assert_eq!(acks, 0);
        assert_eq!(d.stats().noise_bytes, 1);
        let mut d = StreamDecoder::new(Direction::FromDevice);
        d.set_ack_wanted(true);
        let (tg, _, acks) = run(&mut d, &[&s]);
        assert_eq!((tg.len(), acks), (1, 1));
    }

    #[test]
    fn ack_swallowed_by_a_false_frame_is_still_found() {
        // Garbage STX + reply address + short LEN makes the 06 that follows part of a candidate.
        let mut s = vec![0x02, 0x80, 0x02, 0x00, 0x06];
        s.extend(a0());
        let mut d = StreamDecoder::new(Direction::FromDevice);
        d.set_ack_wanted(true);
        let (tg, rej, acks) = run(&mut d, &[&s]);
        // The false frame fails its CRC; the rescan then meets the `02` of its
        // own LEN field (followed by 00: a host address) before the ACK.
        assert_eq!(rej, vec![RejectCause::BadCrc, RejectCause::BadAddress]);
        assert_eq!(acks, 1);
        assert_eq!(tg, vec![a0()]);
    }

    #[test]
    fn longest_telegram_fits_and_decodes() {
        let values = [0x0123u16; 401];
        let mut out = [0u8; MAX_TELEGRAM_BYTES];
        let n = encode_scan_reply(0, ValueUnit::Mm, &values, None, 0x10, &mut out).unwrap();
        assert_eq!(n, 812);
        // Prefix with garbage so the compaction path runs.
        let mut s = vec![0x55u8; 300];
        s.push(0x02);
        s.extend_from_slice(&[0x80, 0x01]);
        s.extend_from_slice(&out[..n]);
        let mut d = StreamDecoder::new(Direction::FromDevice);
        let (tg, _, _) = run(&mut d, &[&s[..500], &s[500..]]);
        assert_eq!(tg.len(), 1);
        let t = crate::codec::parse_telegram(&tg[0]).unwrap();
        assert!(matches!(Reply::decode(&t), Ok(Reply::Scan(s)) if s.value_count() == 401));
    }

    #[test]
    fn host_direction_accepts_requests() {
        let mut out = [0u8; 16];
        let n = encode_telegram(0x00, 0x31, &[], &mut out).unwrap();
        let mut d = StreamDecoder::new(Direction::FromHost);
        let (tg, rej, _) = run(&mut d, &[&out[..n]]);
        assert_eq!(tg.len(), 1);
        assert!(rej.is_empty());
    }
}
