//! CDR as ROS 2 puts it on the wire: the 4-byte encapsulation header for
//! little-endian plain CDR (XCDR1, what Fast-DDS, rmw_zenoh and rosbag2's
//! `cdr` encoding carry), then each field aligned to its own size counted
//! from the end of that header. Strings are a u32 length that counts the
//! terminating NUL, the bytes, the NUL; sequences a u32 count, the elements.

/// Writes one message into a buffer that is reused from message to message:
/// once it has grown to the largest message, encoding allocates nothing.
pub struct CdrWriter<'a> {
    buf: &'a mut Vec<u8>,
}

/// Little-endian plain CDR (`CDR_LE`), options 0.
const ENCAPSULATION_CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

impl<'a> CdrWriter<'a> {
    /// Clears `buf` and writes the encapsulation header.
    pub fn new(buf: &'a mut Vec<u8>) -> Self {
        buf.clear();
        buf.extend_from_slice(&ENCAPSULATION_CDR_LE);
        Self { buf }
    }

    fn align(&mut self, n: usize) {
        let pos = self.buf.len() - ENCAPSULATION_CDR_LE.len();
        let pad = (n - pos % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.buf.push(v);
        self
    }

    pub fn bool(&mut self, v: bool) -> &mut Self {
        self.u8(u8::from(v))
    }

    pub fn u16(&mut self, v: u16) -> &mut Self {
        self.align(2);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn i32(&mut self, v: i32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn f32(&mut self, v: f32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn u64(&mut self, v: u64) -> &mut Self {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn string(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
        self
    }

    /// The count of a sequence; its elements follow.
    pub fn sequence_len(&mut self, n: usize) -> &mut Self {
        self.u32(n as u32)
    }

    /// An `int8[]` / `uint8[]` sequence whose elements are written by `fill`
    /// straight into the buffer (no staging copy).
    pub fn byte_sequence(&mut self, n: usize, fill: impl FnOnce(&mut [u8])) -> &mut Self {
        self.sequence_len(n);
        let start = self.buf.len();
        self.buf.resize(start + n, 0);
        fill(&mut self.buf[start..]);
        self
    }

    /// A `float32[]` sequence of `n` values from `value(i)`.
    pub fn f32_sequence(&mut self, n: usize, value: impl Fn(usize) -> f32) -> &mut Self {
        self.sequence_len(n);
        for i in 0..n {
            self.buf.extend_from_slice(&value(i).to_le_bytes());
        }
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_align_from_the_end_of_the_header() {
        let mut buf = Vec::new();
        CdrWriter::new(&mut buf).u8(7).u32(1).u8(2).f64(1.0).string("ab");
        assert_eq!(&buf[..4], &ENCAPSULATION_CDR_LE);
        let body = &buf[4..];
        assert_eq!(body[0], 7);
        assert_eq!(&body[1..4], &[0, 0, 0], "u32 aligned to 4");
        assert_eq!(&body[4..8], &1u32.to_le_bytes());
        assert_eq!(body[8], 2);
        assert_eq!(&body[9..16], &[0; 7], "f64 aligned to 8");
        assert_eq!(&body[16..24], &1.0f64.to_le_bytes());
        assert_eq!(&body[24..28], &3u32.to_le_bytes(), "length counts the NUL");
        assert_eq!(&body[28..], b"ab\0");
    }

    #[test]
    fn a_reused_buffer_does_not_grow_again() {
        let mut buf = Vec::new();
        CdrWriter::new(&mut buf).byte_sequence(10_000, |b| b.fill(1));
        let cap = buf.capacity();
        let ptr = buf.as_ptr();
        CdrWriter::new(&mut buf).byte_sequence(10_000, |b| b.fill(2));
        assert_eq!((buf.capacity(), buf.as_ptr()), (cap, ptr));
        assert_eq!(buf.len(), 4 + 4 + 10_000);
    }
}
