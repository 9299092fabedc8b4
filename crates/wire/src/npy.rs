//! NumPy `.npy` files: a streaming writer (format 1.0), so runs of any length are written
//! without holding them in memory, and a reader for the arrays the tools exchange (C order,
//! little-endian `f32`, `f64` or `u8`).

use crate::atomic_file::AtomicFile;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// Element types written.
#[derive(Debug, Clone, Copy)]
pub enum Dtype {
    /// Little-endian f32.
    F32,
    /// Little-endian f64.
    F64,
    /// Unsigned bytes.
    U8,
}

impl Dtype {
    fn descr(self) -> &'static str {
        match self {
            Dtype::F32 => "<f4",
            Dtype::F64 => "<f8",
            Dtype::U8 => "|u1",
        }
    }
}

/// Fixed header size: room for any shape we write, a multiple of 64 as the format asks.
const HEADER_LEN: usize = 128;

/// How pushed records form the array.
#[derive(Debug, Clone, PartialEq)]
pub enum Layout {
    /// Each push appends one record of this shape: the array is `[records, ..shape]`
    /// (C order). An empty shape gives a 1-D array of scalars.
    Records(Vec<usize>),
    /// Each push appends one value per column: the array is `[columns, records]` in Fortran
    /// order, so interleaved time steps stream to disk and NumPy loads `[channels, samples]`.
    Columns(usize),
}

/// An `.npy` file being written record by record; the header is finalised by
/// [`NpyWriter::finish`].
pub struct NpyWriter {
    out: BufWriter<AtomicFile>,
    path: PathBuf,
    dtype: Dtype,
    layout: Layout,
    rows: u64,
}

impl NpyWriter {
    /// Starts writing `path` (as an [`AtomicFile`]: it appears when finished, whole).
    pub fn create(path: &Path, dtype: Dtype, layout: Layout) -> std::io::Result<NpyWriter> {
        let mut out = BufWriter::new(AtomicFile::create(path)?);
        out.write_all(&[0u8; HEADER_LEN])?;
        Ok(NpyWriter {
            out,
            path: path.to_path_buf(),
            dtype,
            layout,
            rows: 0,
        })
    }

    /// Refuses a record whose type or length disagrees with the declared array, which would
    /// otherwise leave a file whose header does not describe its data.
    fn check_record(&self, dtype: Dtype, len: usize) -> std::io::Result<()> {
        let expected = match &self.layout {
            Layout::Columns(c) => *c,
            Layout::Records(shape) => shape.iter().product(),
        };
        if dtype.descr() != self.dtype.descr() || len != expected {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!(
                    "{}: record {} is {len} values of {}, the array takes {expected} of {}",
                    self.path.display(),
                    self.rows,
                    dtype.descr(),
                    self.dtype.descr()
                ),
            ));
        }
        Ok(())
    }

    /// Appends one record of f32 values.
    pub fn push_f32(&mut self, v: &[f32]) -> std::io::Result<()> {
        self.check_record(Dtype::F32, v.len())?;
        let out = &mut self.out;
        for x in v {
            out.write_all(&x.to_le_bytes())?;
        }
        self.rows += 1;
        Ok(())
    }

    /// Appends one record of bytes.
    pub fn push_u8(&mut self, v: &[u8]) -> std::io::Result<()> {
        self.check_record(Dtype::U8, v.len())?;
        self.out.write_all(v)?;
        self.rows += 1;
        Ok(())
    }

    /// Appends one record of f64 values.
    pub fn push_f64(&mut self, v: &[f64]) -> std::io::Result<()> {
        self.check_record(Dtype::F64, v.len())?;
        let out = &mut self.out;
        for x in v {
            out.write_all(&x.to_le_bytes())?;
        }
        self.rows += 1;
        Ok(())
    }

    /// Writes the header and moves the file into place.
    pub fn finish(self) -> std::io::Result<()> {
        let (shape, fortran) = match &self.layout {
            Layout::Columns(c) => (format!("({}, {})", c, self.rows), true),
            Layout::Records(r) if r.is_empty() => (format!("({},)", self.rows), false),
            Layout::Records(r) => {
                let dims: Vec<String> = r.iter().map(|d| d.to_string()).collect();
                (format!("({}, {})", self.rows, dims.join(", ")), false)
            }
        };
        let dict = format!(
            "{{'descr': '{}', 'fortran_order': {}, 'shape': {}, }}",
            self.dtype.descr(),
            if fortran { "True" } else { "False" },
            shape
        );
        let mut header = Vec::with_capacity(HEADER_LEN);
        header.extend_from_slice(b"\x93NUMPY\x01\x00");
        let len = (HEADER_LEN - 10) as u16;
        header.extend_from_slice(&len.to_le_bytes());
        header.extend_from_slice(dict.as_bytes());
        if header.len() >= HEADER_LEN {
            return Err(std::io::Error::other("npy header too long"));
        }
        header.resize(HEADER_LEN - 1, b' ');
        header.push(b'\n');
        let mut f = self.out.into_inner().map_err(|e| e.into_error())?;
        f.seek(SeekFrom::Start(0))?;
        f.write_all(&header)?;
        // An unfinished writer, dropped, leaves nothing behind: the AtomicFile removes it.
        f.commit()
    }
}

/// Why an `.npy` file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum NpyError {
    /// The file could not be read.
    #[error("cannot read {path}: {cause}")]
    Io {
        /// The file.
        path: String,
        /// The cause (in the message, so not also a `source`).
        cause: std::io::Error,
    },
    /// The file is not an array this reader understands.
    #[error("{path}: {what}")]
    Format {
        /// The file.
        path: String,
        /// What is wrong, with the offending value.
        what: String,
    },
}

/// The values of an array read from disk.
#[derive(Debug, Clone, PartialEq)]
pub enum NpyData {
    /// `<f4`.
    F32(Vec<f32>),
    /// `<f8`.
    F64(Vec<f64>),
    /// `|u1`.
    U8(Vec<u8>),
}

/// An array read from an `.npy` file, C order.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyArray {
    /// Its shape.
    pub shape: Vec<usize>,
    /// Its values.
    pub data: NpyData,
}

/// The value of `key` in an npy header dict, as written (`'<f4'`, `False`, `(3, 4)`).
fn header_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let rest = &header[header.find(&format!("'{key}'"))? + key.len() + 2..];
    let rest = rest.trim_start().strip_prefix(':')?.trim_start();
    let end = if rest.starts_with('(') {
        rest.find(')')? + 1
    } else {
        rest.find(',').or_else(|| rest.find('}'))?
    };
    Some(rest[..end].trim())
}

/// Reads a whole `.npy` file (format 1.0 or 2.0, C order).
pub fn read_npy(path: &Path) -> Result<NpyArray, NpyError> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|cause| NpyError::Io {
        path: name.clone(),
        cause,
    })?;
    let bad = |what: String| NpyError::Format {
        path: name.clone(),
        what,
    };
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(bad("not an .npy file (no \\x93NUMPY magic)".into()));
    }
    let (len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => return Err(bad(format!("unsupported .npy format version {v}"))),
    };
    let header = bytes
        .get(start..start + len)
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or_else(|| bad("truncated or non-text header".into()))?;
    let descr =
        header_value(header, "descr").ok_or_else(|| bad(format!("no descr in {header:?}")))?;
    if header_value(header, "fortran_order") != Some("False") {
        return Err(bad(format!(
            "only C-order arrays are read, header {header:?}"
        )));
    }
    let shape_text =
        header_value(header, "shape").ok_or_else(|| bad(format!("no shape in {header:?}")))?;
    let shape = shape_text
        .trim_matches(|c| c == '(' || c == ')')
        .split(',')
        .map(str::trim)
        .filter(|d| !d.is_empty())
        .map(|d| d.parse::<usize>())
        .collect::<Result<Vec<usize>, _>>()
        .map_err(|_| bad(format!("bad shape {shape_text}")))?;
    let count: usize = shape.iter().product();
    let body = &bytes[start + len..];
    let size = match descr {
        "'<f4'" => 4,
        "'<f8'" => 8,
        "'|u1'" | "'<u1'" => 1,
        other => {
            return Err(bad(format!(
                "unsupported dtype {other} (want <f4, <f8 or |u1)"
            )))
        }
    };
    if body.len() != count * size {
        return Err(bad(format!(
            "shape {shape:?} needs {} bytes of data, the file has {}",
            count * size,
            body.len()
        )));
    }
    let data = match size {
        4 => NpyData::F32(
            body.chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
        ),
        8 => NpyData::F64(
            body.chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
                .collect(),
        ),
        _ => NpyData::U8(body.to_vec()),
    };
    Ok(NpyArray { shape, data })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_a_record_the_header_would_not_describe() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("w.npy");
        let mut w = NpyWriter::create(&p, Dtype::F32, Layout::Records(vec![2, 3])).unwrap();
        w.push_f32(&[0.0; 6]).unwrap();
        let e = w.push_f32(&[0.0; 5]).unwrap_err().to_string();
        assert!(
            e.contains("w.npy") && e.contains("record 1 is 5 values") && e.contains("takes 6"),
            "{e}"
        );
        let e = w.push_f64(&[0.0; 6]).unwrap_err().to_string();
        assert!(e.contains("<f8") && e.contains("<f4"), "{e}");
        // What was refused was not written: the file holds the one good record.
        w.finish().unwrap();
        assert_eq!(read_npy(&p).unwrap().shape, vec![1, 2, 3]);
        let q = dir.path().join("c.npy");
        let mut w = NpyWriter::create(&q, Dtype::F64, Layout::Columns(4)).unwrap();
        assert!(w.push_f64(&[1.0; 3]).is_err());
        w.push_f64(&[1.0; 4]).unwrap();
    }

    #[test]
    fn reads_back_what_it_writes_and_names_bad_files() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.npy");
        let mut w = NpyWriter::create(&p, Dtype::F32, Layout::Records(vec![2, 3])).unwrap();
        w.push_f32(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap();
        w.push_f32(&[-1.0; 6]).unwrap();
        w.finish().unwrap();
        let a = read_npy(&p).unwrap();
        assert_eq!(a.shape, vec![2, 2, 3]);
        match a.data {
            NpyData::F32(v) => assert_eq!(&v[..7], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, -1.0]),
            other => panic!("{other:?}"),
        }
        let q = dir.path().join("b.npy");
        let mut w = NpyWriter::create(&q, Dtype::U8, Layout::Records(vec![])).unwrap();
        w.push_u8(&[7]).unwrap();
        w.push_u8(&[9]).unwrap();
        w.finish().unwrap();
        assert_eq!(
            read_npy(&q).unwrap(),
            NpyArray {
                shape: vec![2],
                data: NpyData::U8(vec![7, 9])
            }
        );
        let mut b = std::fs::read(&p).unwrap();
        b.truncate(b.len() - 4);
        std::fs::write(&p, &b).unwrap();
        let e = read_npy(&p).unwrap_err().to_string();
        assert!(
            e.contains("a.npy") && e.contains("needs 48 bytes") && e.contains("44"),
            "{e}"
        );
        std::fs::write(&p, b"hello world").unwrap();
        assert!(read_npy(&p).unwrap_err().to_string().contains("magic"));
        let f = dir.path().join("f.npy");
        let mut w = NpyWriter::create(&f, Dtype::F32, Layout::Columns(2)).unwrap();
        w.push_f32(&[1.0, 2.0]).unwrap();
        w.finish().unwrap();
        assert!(read_npy(&f).unwrap_err().to_string().contains("C-order"));
    }

    #[test]
    fn header_is_valid_npy() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.npy");
        let mut w = NpyWriter::create(&p, Dtype::F32, Layout::Columns(2)).unwrap();
        w.push_f32(&[1.0, 2.0]).unwrap();
        w.push_f32(&[3.0, 4.0]).unwrap();
        w.finish().unwrap();
        let b = std::fs::read(&p).unwrap();
        assert_eq!(&b[..6], b"\x93NUMPY");
        assert_eq!(b.len(), 128 + 16);
        let h = String::from_utf8_lossy(&b[10..128]);
        assert!(
            h.contains("'shape': (2, 2)") && h.contains("'fortran_order': True"),
            "{h}"
        );
        assert_eq!(b[127], b'\n');
        assert_eq!(
            f32::from_le_bytes(b[128 + 4..128 + 8].try_into().unwrap()),
            2.0
        );
        // Nothing but the finished file (no partial file left beside it).
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
        let q = dir.path().join("b.npy");
        let mut w = NpyWriter::create(&q, Dtype::F32, Layout::Records(vec![2, 3])).unwrap();
        w.push_f32(&[0.0; 6]).unwrap();
        w.finish().unwrap();
        let b = std::fs::read(&q).unwrap();
        let h = String::from_utf8_lossy(&b[10..128]);
        assert!(
            h.contains("'shape': (1, 2, 3)") && h.contains("'fortran_order': False"),
            "{h}"
        );
    }
}
