//! A small, strict `.npy` writer and reader (NumPy format v1.0: magic
//! `\x93NUMPY`, version 1.0, little-endian u16 header length, a Python dict
//! literal header padded with spaces and `\n` so the data starts at a
//! multiple of 64 bytes; data little-endian, C order). The reader also
//! accepts v2.0/v3.0 headers (u32 length) and refuses what it cannot read
//! exactly (Fortran order, big-endian, another dtype than asked) with an
//! error naming the file and the problem.

use std::io::Write;
use std::path::{Path, PathBuf};

/// Element types with a `.npy` descr.
pub trait NpyElement: bytemuck::Pod {
    /// The little-endian descr, e.g. `<f4`.
    const DESCR: &'static str;
}

macro_rules! npy_elem {
    ($t:ty, $d:literal) => {
        impl NpyElement for $t {
            const DESCR: &'static str = $d;
        }
    };
}
npy_elem!(f32, "<f4");
npy_elem!(f64, "<f8");
npy_elem!(i8, "|i1");
npy_elem!(u8, "|u1");
npy_elem!(i16, "<i2");
npy_elem!(u16, "<u2");
npy_elem!(i32, "<i4");
npy_elem!(u32, "<u4");
npy_elem!(i64, "<i8");
npy_elem!(u64, "<u8");

/// What can go wrong reading or writing a `.npy` file.
#[derive(Debug, thiserror::Error)]
pub enum NpyError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    File(#[from] tilt3d_files::FileError),
    #[error("{path}: not a .npy file (bad magic)")]
    BadMagic { path: PathBuf },
    #[error("{path}: unsupported .npy version {major}.{minor}")]
    Version { path: PathBuf, major: u8, minor: u8 },
    #[error("{path}: truncated: {what}")]
    Truncated { path: PathBuf, what: String },
    #[error("{path}: bad header: {what}")]
    Header { path: PathBuf, what: String },
    #[error("{path}: dtype {found} where {expected} was expected")]
    Dtype { path: PathBuf, found: String, expected: &'static str },
    #[error("shape {shape:?} has {expected} elements but {got} were given")]
    ShapeMismatch { shape: Vec<usize>, expected: usize, got: usize },
}

/// An array read from a `.npy` file.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyArray<T> {
    pub shape: Vec<usize>,
    pub data: Vec<T>,
}

fn shape_literal(shape: &[usize]) -> String {
    match shape {
        [] => "()".to_string(),
        [n] => format!("({n},)"),
        _ => format!("({})", shape.iter().map(ToString::to_string).collect::<Vec<_>>().join(", ")),
    }
}

/// The v1.0 header of an array of `T` with `shape` holding `len` elements.
fn header<T: NpyElement>(shape: &[usize], len: usize) -> Result<Vec<u8>, NpyError> {
    let expected = element_count(shape);
    if expected != Some(len) {
        return Err(NpyError::ShapeMismatch {
            shape: shape.to_vec(),
            expected: expected.unwrap_or(usize::MAX),
            got: len,
        });
    }
    let dict = format!("{{'descr': '{}', 'fortran_order': False, 'shape': {}, }}", T::DESCR, shape_literal(shape));
    // 6 magic + 2 version + 2 length + header (incl. the final '\n') ≡ 0 mod 64.
    let unpadded = 10 + dict.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    let header_len = dict.len() + pad + 1;
    let mut out = Vec::with_capacity(10 + header_len);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header_len as u16).to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out.extend(std::iter::repeat_n(b' ', pad));
    out.push(b'\n');
    Ok(out)
}

/// The number of elements of `shape`, `None` when it overflows.
fn element_count(shape: &[usize]) -> Option<usize> {
    shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d))
}

// Pod types on a little-endian host are their own little-endian image.
#[cfg(target_endian = "big")]
compile_error!("the npy writer assumes a little-endian host");

/// The complete v1.0 file image of `data` with `shape`.
pub fn to_bytes<T: NpyElement>(shape: &[usize], data: &[T]) -> Result<Vec<u8>, NpyError> {
    let mut out = header::<T>(shape, data.len())?;
    out.extend_from_slice(bytemuck::cast_slice(data));
    Ok(out)
}

/// Writes `data` with `shape` to `path` atomically (tilt3d-files): a crash
/// or a full disk leaves the previous file, never a truncated one.
pub fn write<T: NpyElement>(path: &Path, shape: &[usize], data: &[T]) -> Result<(), NpyError> {
    let head = header::<T>(shape, data.len())?;
    tilt3d_files::write_atomic_with(path, |w| {
        w.write_all(&head)?;
        w.write_all(bytemuck::cast_slice(data))
    })
    .map_err(NpyError::from)
}

/// Parses a `.npy` image; `origin` names it in errors.
pub fn from_bytes<T: NpyElement>(bytes: &[u8], origin: &Path) -> Result<NpyArray<T>, NpyError> {
    let path = origin.to_path_buf();
    if bytes.len() < 10 {
        return Err(NpyError::Truncated { path, what: format!("{} bytes, no header", bytes.len()) });
    }
    if &bytes[..6] != b"\x93NUMPY" {
        return Err(NpyError::BadMagic { path });
    }
    let (major, minor) = (bytes[6], bytes[7]);
    let (hlen, hstart) = match major {
        1 => (usize::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10),
        2 | 3 if bytes.len() >= 12 => (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12),
        _ => return Err(NpyError::Version { path, major, minor }),
    };
    let Some(header) = bytes.get(hstart..hstart + hlen) else {
        return Err(NpyError::Truncated { path, what: format!("header of {hlen} bytes") });
    };
    let header =
        std::str::from_utf8(header).map_err(|_| NpyError::Header { path: path.clone(), what: "not UTF-8".into() })?;
    let field = |key: &str| -> Result<&str, NpyError> {
        let k = format!("'{key}':");
        let at = header.find(&k).ok_or_else(|| NpyError::Header { path: path.clone(), what: format!("no {key}") })?;
        Ok(header[at + k.len()..].trim_start())
    };
    let descr = field("descr")?;
    let descr = descr
        .strip_prefix('\'')
        .and_then(|d| d.split('\'').next())
        .ok_or_else(|| NpyError::Header { path: path.clone(), what: "descr is not a string".into() })?;
    // '<u1' and '|u1' are the same for one-byte types.
    // Compared as bytes: a descr of other (multi-byte) characters must be
    // refused, not sliced inside a character (found by the npy fuzz target).
    let (d, want) = (descr.as_bytes(), T::DESCR.as_bytes());
    let same =
        d == want || (want[0] == b'|' && d.len() == 3 && d[1..] == want[1..] && matches!(d[0], b'<' | b'>' | b'='));
    if !same {
        return Err(NpyError::Dtype { path, found: descr.to_string(), expected: T::DESCR });
    }
    if !field("fortran_order")?.starts_with("False") {
        return Err(NpyError::Header { path, what: "fortran_order must be False".into() });
    }
    let shape_text = field("shape")?;
    let shape_text = shape_text
        .strip_prefix('(')
        .and_then(|s| s.split(')').next())
        .ok_or_else(|| NpyError::Header { path: path.clone(), what: "shape is not a tuple".into() })?;
    let mut shape = Vec::new();
    for part in shape_text.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        shape.push(
            part.parse::<usize>()
                .map_err(|_| NpyError::Header { path: path.clone(), what: format!("shape entry {part:?}") })?,
        );
    }
    // Bound the declared size by the file before allocating: a header that
    // claims (2³², 2³²) is refused, not wrapped to 0 or allocated.
    let start = hstart + hlen;
    let need = element_count(&shape)
        .and_then(|count| count.checked_mul(std::mem::size_of::<T>()))
        .ok_or_else(|| NpyError::Header { path: path.clone(), what: format!("shape {shape:?} overflows") })?;
    let count = need / std::mem::size_of::<T>();
    let Some(raw) = start.checked_add(need).and_then(|end| bytes.get(start..end)) else {
        return Err(NpyError::Truncated {
            path,
            what: format!("{} data bytes of {need}", bytes.len().saturating_sub(start)),
        });
    };
    let mut data = vec![T::zeroed(); count];
    bytemuck::cast_slice_mut::<T, u8>(&mut data).copy_from_slice(raw);
    Ok(NpyArray { shape, data })
}

/// Reads a `.npy` file of element type `T`.
pub fn read<T: NpyElement>(path: &Path) -> Result<NpyArray<T>, NpyError> {
    let bytes = std::fs::read(path).map_err(|e| NpyError::Io { path: path.to_path_buf(), source: e })?;
    from_bytes(&bytes, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_is_v1_padded_to_64_and_exact() {
        let b = to_bytes(&[2, 3], &[1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap();
        assert_eq!(&b[..8], b"\x93NUMPY\x01\x00");
        let hlen = usize::from(u16::from_le_bytes([b[8], b[9]]));
        assert_eq!((10 + hlen) % 64, 0);
        let h = std::str::from_utf8(&b[10..10 + hlen]).unwrap();
        assert!(h.starts_with("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }"), "{h}");
        assert!(h.ends_with('\n'));
        assert_eq!(b.len(), 10 + hlen + 24);
        // Known bytes: 1.0f32 little-endian is 00 00 80 3f.
        assert_eq!(&b[10 + hlen..10 + hlen + 4], &[0, 0, 0x80, 0x3f]);
    }

    #[test]
    fn one_dimensional_shape_has_the_trailing_comma() {
        let b = to_bytes(&[3], &[7u32, 8, 9]).unwrap();
        let h = String::from_utf8_lossy(&b[10..74]).to_string();
        assert!(h.contains("'shape': (3,)") && h.contains("'<u4'"), "{h}");
    }

    #[test]
    fn round_trips() {
        let p = Path::new("mem.npy");
        let v: Vec<i8> = vec![-1, 0, 9, 3];
        assert_eq!(
            from_bytes::<i8>(&to_bytes(&[2, 2], &v).unwrap(), p).unwrap(),
            NpyArray { shape: vec![2, 2], data: v }
        );
        let v: Vec<u16> = (0..361 * 2).map(|x| x as u16 * 7).collect();
        assert_eq!(from_bytes::<u16>(&to_bytes(&[2, 361], &v).unwrap(), p).unwrap().data, v);
        let nan = from_bytes::<f32>(&to_bytes(&[1], &[f32::NAN]).unwrap(), p).unwrap();
        assert!(nan.data[0].is_nan());
        let empty = from_bytes::<u8>(&to_bytes::<u8>(&[0, 361], &[]).unwrap(), p).unwrap();
        assert_eq!(empty.shape, vec![0, 361]);
    }

    #[test]
    fn bad_files_give_clear_errors() {
        let p = Path::new("x.npy");
        let good = to_bytes(&[4], &[1.0f32; 4]).unwrap();
        let e = from_bytes::<f32>(&good[..good.len() - 3], p).unwrap_err().to_string();
        assert!(e.contains("x.npy") && e.contains("truncated"), "{e}");
        let e = from_bytes::<f32>(&good[..20], p).unwrap_err().to_string();
        assert!(e.contains("truncated"), "{e}");
        let e = from_bytes::<u16>(&good, p).unwrap_err().to_string();
        assert!(e.contains("<f4") && e.contains("<u2"), "{e}");
        let e = from_bytes::<f32>(b"PK\x03\x04 not numpy at all", p).unwrap_err().to_string();
        assert!(e.contains("bad magic"), "{e}");
        assert!(matches!(to_bytes(&[2, 2], &[1u8; 3]), Err(NpyError::ShapeMismatch { .. })));
    }

    /// A v1.0 file with `dict` as its header and `data` after it.
    fn forged(dict: &str, data: &[u8]) -> Vec<u8> {
        let mut head = dict.to_string();
        while !(10 + head.len() + 1).is_multiple_of(64) {
            head.push(' ');
        }
        head.push('\n');
        [&b"\x93NUMPY\x01\x00"[..], &(head.len() as u16).to_le_bytes(), head.as_bytes(), data].concat()
    }

    #[test]
    fn declared_sizes_are_bounded_by_the_file_before_allocating() {
        let p = Path::new("o.npy");
        let dict = |shape: &str| format!("{{'descr': '|i1', 'fortran_order': False, 'shape': {shape}, }}");
        // The forging is right: a true shape reads.
        assert_eq!(from_bytes::<i8>(&forged(&dict("(1, 1)"), &[5]), p).unwrap().data, vec![5]);
        // 2³² × 2³² wraps to 0 in usize: refused, not read as an empty array.
        let e = from_bytes::<i8>(&forged(&dict("(4294967296, 4294967296)"), &[0]), p).unwrap_err().to_string();
        assert!(e.contains("overflows"), "{e}");
        // A huge but representable size is refused by the file's length, not allocated.
        let e = from_bytes::<i8>(&forged(&dict("(99999999999,)"), &[0]), p).unwrap_err().to_string();
        assert!(e.contains("truncated"), "{e}");
    }
}
