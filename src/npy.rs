//! Streaming writer of NumPy `.npy` files (format 1.0), so runs of any length are written
//! without holding them in memory.

use std::fs::File;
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
    /// `None` once finished.
    out: Option<BufWriter<File>>,
    tmp: PathBuf,
    path: PathBuf,
    dtype: Dtype,
    layout: Layout,
    rows: u64,
}

impl NpyWriter {
    /// Starts writing `path` (via a temporary file renamed on finish).
    pub fn create(path: &Path, dtype: Dtype, layout: Layout) -> std::io::Result<NpyWriter> {
        let tmp = path.with_extension("npy.partial");
        let mut out = BufWriter::new(File::create(&tmp)?);
        out.write_all(&[0u8; HEADER_LEN])?;
        Ok(NpyWriter {
            out: Some(out),
            tmp,
            path: path.to_path_buf(),
            dtype,
            layout,
            rows: 0,
        })
    }

    /// Appends one record of f32 values.
    pub fn push_f32(&mut self, v: &[f32]) -> std::io::Result<()> {
        let out = self.out.as_mut().expect("not finished");
        for x in v {
            out.write_all(&x.to_le_bytes())?;
        }
        self.rows += 1;
        Ok(())
    }

    /// Appends one record of bytes.
    pub fn push_u8(&mut self, v: &[u8]) -> std::io::Result<()> {
        self.out.as_mut().expect("not finished").write_all(v)?;
        self.rows += 1;
        Ok(())
    }

    /// Appends one record of f64 values.
    pub fn push_f64(&mut self, v: &[f64]) -> std::io::Result<()> {
        let out = self.out.as_mut().expect("not finished");
        for x in v {
            out.write_all(&x.to_le_bytes())?;
        }
        self.rows += 1;
        Ok(())
    }

    /// Writes the header and moves the file into place.
    pub fn finish(mut self) -> std::io::Result<()> {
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
        let mut out = self.out.take().expect("finished once");
        out.flush()?;
        let mut f = out.into_inner().map_err(|e| e.into_error())?;
        f.seek(SeekFrom::Start(0))?;
        f.write_all(&header)?;
        f.sync_all()?;
        std::fs::rename(&self.tmp, &self.path)
    }
}

impl Drop for NpyWriter {
    /// An unfinished file (an error or panic on the way) leaves nothing behind.
    fn drop(&mut self) {
        if self.out.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        assert!(!p.with_extension("npy.partial").exists());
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
