//! The daemon's recordings of what it received (`[can] record_dir`): candump logs a run writes
//! as frames arrive, a new file once one holds `record_file_mb` (`run-<ms>.log`, then
//! `run-<ms>.2.log`, …), and the oldest recordings of the directory deleted whenever a file is
//! started and they together pass `record_max_gb` — a train that records keeps its most recent
//! hours and never fills the disk the journal lives on. A write failure ends the recording,
//! never the run.

use axlewatch_wire::candump::{LogRecord, Recorder};
use std::path::{Path, PathBuf};

/// A run's recording, in files of at most about `file_max_bytes`.
pub struct Recordings {
    dir: PathBuf,
    source: String,
    file_max_bytes: u64,
    total_max_bytes: u64,
    part: u32,
    current: Option<(PathBuf, Recorder<std::fs::File>)>,
    frames: u64,
    error: Option<String>,
}

impl Recordings {
    /// Starts the recording of run `source` in `dir` (created if missing). An error here
    /// (the directory or the first file cannot be made) is the caller's to refuse the start.
    pub fn start(
        dir: &Path,
        source: &str,
        file_max_bytes: u64,
        total_max_bytes: u64,
    ) -> std::io::Result<Recordings> {
        std::fs::create_dir_all(dir)?;
        let mut r = Recordings {
            dir: dir.to_path_buf(),
            source: source.to_string(),
            file_max_bytes: file_max_bytes.max(1),
            total_max_bytes,
            part: 0,
            current: None,
            frames: 0,
            error: None,
        };
        r.next_file()?;
        Ok(r)
    }

    /// The file being written.
    pub fn path(&self) -> Option<&Path> {
        self.current.as_ref().map(|(p, _)| p.as_path())
    }

    fn next_file(&mut self) -> std::io::Result<()> {
        self.part += 1;
        let name = match self.part {
            1 => format!("{}.log", self.source),
            n => format!("{}.{n}.log", self.source),
        };
        let path = self.dir.join(name);
        // The new file counts as one of the recordings to keep room for.
        prune(
            &self.dir,
            self.total_max_bytes.saturating_sub(self.file_max_bytes),
        )?;
        let file = std::fs::File::options()
            .write(true)
            .create_new(true)
            .open(&path)?;
        tracing::info!(path = %path.display(), "recording the received frames");
        let origin = path.display().to_string();
        self.current = Some((path, Recorder::new(file, origin)));
        Ok(())
    }

    /// Appends one frame; starts the next file when this one is full.
    pub fn record(&mut self, rec: &LogRecord) {
        let Some((_, r)) = self.current.as_mut() else {
            return;
        };
        r.record(rec);
        if r.failed() || r.bytes() >= self.file_max_bytes {
            if let Err(e) = self.close_file() {
                self.error = Some(e);
                return;
            }
            if let Err(e) = self.next_file() {
                let msg = format!("{}: {e}; recording stopped", self.dir.display());
                tracing::error!("{msg}");
                self.error = Some(msg);
            }
        }
    }

    fn close_file(&mut self) -> Result<(), String> {
        let Some((path, r)) = self.current.take() else {
            return Ok(());
        };
        let n = r.finish()?;
        self.frames += n;
        tracing::info!(path = %path.display(), frames = n, "recording file closed");
        Ok(())
    }

    /// Closes the file being written; the frames recorded in all files, or why the recording
    /// stopped.
    pub fn finish(mut self) -> Result<u64, String> {
        self.close_file()?;
        match self.error {
            Some(e) => Err(e),
            None => Ok(self.frames),
        }
    }
}

/// Where a file named like a recording (`run-<ms>.log`, `run-<ms>.<part>.log`) comes in time:
/// its run's start and its part; None for any other file, which is never deleted.
fn recording_order(name: &str) -> Option<(u128, u32)> {
    let stem = name.strip_prefix("run-")?.strip_suffix(".log")?;
    let (ms, part) = match stem.split_once('.') {
        Some((ms, part)) => (ms, part.parse().ok()?),
        None => (stem, 1),
    };
    Some((ms.parse().ok()?, part))
}

/// Deletes the oldest recordings in `dir` (by their names: the run's start, then the part)
/// until those left hold at most `keep_bytes`.
fn prune(dir: &Path, keep_bytes: u64) -> std::io::Result<()> {
    let mut files = Vec::new();
    for e in std::fs::read_dir(dir)? {
        let e = e?;
        let meta = e.metadata()?;
        if let Some(order) = recording_order(&e.file_name().to_string_lossy()) {
            if meta.is_file() {
                files.push((order, e.path(), meta.len()));
            }
        }
    }
    files.sort();
    let mut total: u64 = files.iter().map(|f| f.2).sum();
    for (_, path, len) in files {
        if total <= keep_bytes {
            break;
        }
        std::fs::remove_file(&path)?;
        tracing::info!(path = %path.display(), bytes = len, "oldest recording deleted (can.record_max_gb)");
        total -= len;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use axlewatch_wire::candump::parse_line;

    #[test]
    fn a_recording_goes_on_in_new_files_and_the_oldest_are_deleted() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        // Someone else's file and an older run's recording.
        std::fs::write(d.join("notes.log"), "keep me").unwrap();
        std::fs::write(d.join("run-1.log"), vec![b'x'; 900]).unwrap();
        std::fs::write(d.join("run-x.log"), vec![b'x'; 2000]).unwrap();
        let line = "(1767225600.000300) can0 200##00000000000000000";
        let rec = parse_line(line).unwrap();
        // Lines of 48 bytes, files of ~500 bytes, 1200 bytes in all.
        let mut r = Recordings::start(d, "run-2", 500, 1200).unwrap();
        for _ in 0..40 {
            r.record(&rec);
        }
        assert_eq!(r.finish(), Ok(40));
        let mut names: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        // 11 lines (528 bytes) a file: parts 1–3 full, part 4 with 7. Each new file leaves
        // room for itself (1200 − 500 = 700 bytes for the rest): the older run went when part 1
        // began, part 1 when part 3 did, part 2 when part 4 did. Files not named like a
        // recording stay.
        assert_eq!(
            names,
            ["notes.log", "run-2.3.log", "run-2.4.log", "run-x.log"],
            "{names:?}"
        );
        let lines = |n: &str| std::fs::read_to_string(d.join(n)).unwrap().lines().count();
        assert_eq!((lines("run-2.3.log"), lines("run-2.4.log")), (11, 7));
    }
}
