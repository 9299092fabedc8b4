//! NumPy `.npy` files, written as a stream (format 1.0): records are appended as they are
//! made and the header, which holds the count, is written last over a fixed-size slot. The
//! crates that write `.npy` (ndarray-npy, npyz) take the whole array, or a length known
//! before the first record; a recording's windows are neither, so this writer is ours.
//! Reading is ndarray-npy's (`axlewatch eval`).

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

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{Array1, Array2, Array3};
    use ndarray_npy::read_npy;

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
        assert_eq!(read_npy::<_, Array3<f32>>(&p).unwrap().shape(), &[1, 2, 3]);
        let q = dir.path().join("c.npy");
        let mut w = NpyWriter::create(&q, Dtype::F64, Layout::Columns(4)).unwrap();
        assert!(w.push_f64(&[1.0; 3]).is_err());
        w.push_f64(&[1.0; 4]).unwrap();
    }

    /// An independent reader (ndarray-npy) reads back what was written, in both layouts.
    #[test]
    fn reads_back_what_it_writes_in_either_layout() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.npy");
        let mut w = NpyWriter::create(&p, Dtype::F32, Layout::Records(vec![2, 3])).unwrap();
        w.push_f32(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap();
        w.push_f32(&[-1.0; 6]).unwrap();
        w.finish().unwrap();
        let a: Array3<f32> = read_npy(&p).unwrap();
        assert_eq!(a.shape(), &[2, 2, 3]);
        assert_eq!(a[[0, 1, 0]], 4.0);
        assert_eq!(a[[1, 1, 2]], -1.0);
        let q = dir.path().join("b.npy");
        let mut w = NpyWriter::create(&q, Dtype::U8, Layout::Records(vec![])).unwrap();
        w.push_u8(&[7]).unwrap();
        w.push_u8(&[9]).unwrap();
        w.finish().unwrap();
        assert_eq!(read_npy::<_, Array1<u8>>(&q).unwrap().to_vec(), vec![7, 9]);
        // Columns: each push is one row of a (columns, rows) Fortran-order array, so column
        // k of the file is push k.
        let c = dir.path().join("c.npy");
        let mut w = NpyWriter::create(&c, Dtype::F64, Layout::Columns(3)).unwrap();
        w.push_f64(&[1.0, 2.0, 3.0]).unwrap();
        w.push_f64(&[4.0, 5.0, 6.0]).unwrap();
        w.finish().unwrap();
        let m: Array2<f64> = read_npy(&c).unwrap();
        assert_eq!(m.shape(), &[3, 2]);
        assert_eq!(m.column(1).to_vec(), vec![4.0, 5.0, 6.0]);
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
