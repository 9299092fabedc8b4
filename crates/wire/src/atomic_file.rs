//! Output files that appear whole or not at all: written to a uniquely named
//! `NAME.XXXXXX.partial` beside the target, synced and renamed into place on
//! [`AtomicFile::commit`], and the directory synced so that the rename survives a power loss;
//! dropped uncommitted (an error or a panic on the way), the partial file is removed.
//! `tempfile` provides the unique name and the removal; the syncs are ours.

use std::fs::{File, Permissions};
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use tempfile::NamedTempFile;

/// A file being written; see the module docs.
pub struct AtomicFile {
    out: BufWriter<NamedTempFile>,
    path: PathBuf,
}

impl AtomicFile {
    /// Starts writing `path` (as `path.XXXXXX.partial` in the same directory).
    pub fn create(path: &Path) -> std::io::Result<AtomicFile> {
        let name = path.file_name().ok_or_else(|| {
            std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                format!("{}: not a file name", path.display()),
            )
        })?;
        let mut prefix = name.to_owned();
        prefix.push(".");
        let partial = tempfile::Builder::new()
            .prefix(&prefix)
            .suffix(".partial")
            // As `File::create` would (the umask applies), not tempfile's owner-only default.
            .permissions(Permissions::from_mode(0o666))
            .tempfile_in(parent_dir(path))?;
        Ok(AtomicFile {
            out: BufWriter::new(partial),
            path: path.to_path_buf(),
        })
    }

    /// Where the data goes until [`commit`](Self::commit).
    pub fn partial_path(&self) -> &Path {
        self.out.get_ref().path()
    }

    /// Flushes, syncs and moves the file into place, then syncs its directory.
    pub fn commit(self) -> std::io::Result<()> {
        let partial = self.out.into_inner().map_err(|e| e.into_error())?;
        partial.as_file().sync_all()?;
        partial.persist(&self.path).map_err(|e| e.error)?;
        File::open(parent_dir(&self.path))?.sync_all()
    }
}

/// The directory `path` is in (`.` for a bare file name).
fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.out.write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

impl Seek for AtomicFile {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.out.seek(pos)
    }
}

/// Writes `bytes` to `path` atomically.
pub fn write(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes)?;
    f.commit()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn appears_only_on_commit_and_leaves_nothing_when_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.log");
        let mut f = AtomicFile::create(&p).unwrap();
        f.write_all(b"half").unwrap();
        assert!(!p.exists());
        let partial = f.partial_path().to_path_buf();
        assert_eq!(partial.parent(), Some(dir.path()));
        let name = partial.file_name().unwrap().to_str().unwrap();
        assert!(
            name.starts_with("out.log.") && name.ends_with(".partial"),
            "{name}"
        );
        drop(f);
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
        let mut f = AtomicFile::create(&p).unwrap();
        f.write_all(b"whole").unwrap();
        f.commit().unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"whole");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn write_replaces_an_existing_file_whole() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.json");
        write(&p, b"old").unwrap();
        write(&p, b"new").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
    }

    #[test]
    fn outputs_are_readable_as_a_plain_create_leaves_them() {
        let dir = tempfile::tempdir().unwrap();
        let (ours, plain) = (dir.path().join("ours"), dir.path().join("plain"));
        write(&ours, b"x").unwrap();
        std::fs::write(&plain, b"x").unwrap();
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode(&ours), mode(&plain));
    }

    #[test]
    fn a_bare_file_name_is_written_in_the_working_directory() {
        assert_eq!(parent_dir(Path::new("run.log")), Path::new("."));
        assert_eq!(parent_dir(Path::new("out/run.log")), Path::new("out"));
    }
}
