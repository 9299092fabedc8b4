//! Recorded runs: candump log files as `candump -l` writes them and `canplayer` reads them.
//!
//! One frame per line: `(SSSSSSSSSS.UUUUUU) IFACE FRAME`, where FRAME is
//! `<id>#<hex>` for classic CAN (3 hex digits for an 11-bit id, 8 for 29-bit), `<id>#R` for a
//! remote frame, and `<id>##<flags><hex>` for CAN FD (flags: one hex nibble, BRS = 1,
//! ESI = 2). Reading never panics; a bad line is a [`LogError`] naming its line number.
//!
//! Recordings from the field have damaged lines (a flipped bit, a line cut by a power loss):
//! [`LogReader::skip_damaged`] reads past them, counting them in a [`Damage`], and takes a
//! last line cut short for the end of the recording.

use crate::protocol::{RawFrame, FD_PAYLOAD_LENGTHS as FD_LENGTHS};
use std::fmt::Write as _;
use std::io::{BufRead, Write};

/// A timestamped frame on an interface.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogRecord {
    /// Seconds part of the timestamp.
    pub sec: u64,
    /// Microseconds part (0..1_000_000).
    pub usec: u32,
    /// Interface name, e.g. `can0`.
    pub iface: String,
    /// The frame.
    pub frame: RawFrame,
}

impl LogRecord {
    /// Timestamp in seconds.
    pub fn time_s(&self) -> f64 {
        self.sec as f64 + self.usec as f64 * 1e-6
    }
}

/// Why a log line could not be read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LogError {
    /// Reading failed.
    #[error("{origin}: {source}")]
    Io {
        /// File or stream name.
        origin: String,
        /// The cause.
        source: std::io::Error,
    },
    /// Lines are skipped as damaged, and none so far was a record: not a candump log.
    #[error(
        "{origin}: not a candump log: its first {lines} lines are no records (the first: {first})"
    )]
    NotALog {
        /// File or stream name.
        origin: String,
        /// Lines read.
        lines: u64,
        /// The first line's error.
        first: String,
    },
    /// A line is not a candump log record.
    #[error("{origin}:{line}: {reason}: {text:?}")]
    Syntax {
        /// File or stream name.
        origin: String,
        /// 1-based line number.
        line: u64,
        /// What is wrong.
        reason: &'static str,
        /// The line (cut to 120 characters).
        text: String,
    },
}

/// Damaged lines reported one by one ([`Damage::first`]); the rest are counted.
pub const DAMAGE_REPORTED: usize = 5;

/// Lines with no record among them after which a lenient read gives up: not a log at all.
pub const NOT_A_LOG_AFTER_LINES: u64 = 1000;

/// What a lenient read ([`LogReader::skip_damaged`]) went past.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct Damage {
    /// Lines skipped: not candump records.
    pub skipped_lines: u64,
    /// The first [`DAMAGE_REPORTED`] of them, as `FILE:LINE: reason: "text"`.
    pub first: Vec<String>,
    /// The last line was cut short (no newline, not a record): what a power loss leaves; taken
    /// for the end of the recording, not counted as skipped.
    pub cut_last_line: bool,
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} damaged lines skipped", self.skipped_lines)?;
        if self.cut_last_line {
            write!(f, ", the last line cut short")?;
        }
        Ok(())
    }
}

/// Maximum line length accepted (a 64-byte FD frame with a long interface name is ~170).
const MAX_LINE: usize = 512;

/// Parses one log line (without its newline).
pub fn parse_line(line: &str) -> Result<LogRecord, &'static str> {
    let line = line.trim_end_matches('\r');
    if line.len() > MAX_LINE {
        return Err("line too long");
    }
    let rest = line.strip_prefix('(').ok_or("expected '(' timestamp")?;
    let (ts, rest) = rest.split_once(')').ok_or("expected ')' after timestamp")?;
    let (sec, usec) = ts.split_once('.').ok_or("timestamp must be SEC.USEC")?;
    if sec.is_empty()
        || usec.len() != 6
        || !sec.bytes().all(|b| b.is_ascii_digit())
        || !usec.bytes().all(|b| b.is_ascii_digit())
    {
        return Err("timestamp must be SEC.USEC with 6 digits of microseconds");
    }
    let sec: u64 = sec.parse().map_err(|_| "timestamp seconds out of range")?;
    let usec: u32 = usec.parse().map_err(|_| "bad microseconds")?;
    let rest = rest
        .strip_prefix(' ')
        .ok_or("expected ' ' after timestamp")?;
    let (iface, frame) = rest.split_once(' ').ok_or("expected 'IFACE FRAME'")?;
    if iface.is_empty() || iface.len() > 15 || !iface.bytes().all(|b| b.is_ascii_graphic()) {
        return Err("bad interface name");
    }
    let frame = frame.split_whitespace().next().ok_or("missing frame")?;
    Ok(LogRecord {
        sec,
        usec,
        iface: iface.to_string(),
        frame: parse_frame(frame)?,
    })
}

fn hex_digit(b: u8) -> Option<u8> {
    (b as char).to_digit(16).map(|d| d as u8)
}

// On bytes, not str slices: a non-ASCII character must be an error, not a slicing panic (found
// by fuzzing), and `from_str_radix` would also take a sign.
fn parse_hex_bytes(s: &str) -> Result<Vec<u8>, &'static str> {
    if !s.len().is_multiple_of(2) {
        return Err("odd number of hex digits in data");
    }
    s.as_bytes()
        .chunks_exact(2)
        .map(|p| match (hex_digit(p[0]), hex_digit(p[1])) {
            (Some(h), Some(l)) => Ok(h << 4 | l),
            _ => Err("bad hex digit in data"),
        })
        .collect()
}

/// Parses the `id#data` / `id##Fdata` part.
pub fn parse_frame(s: &str) -> Result<RawFrame, &'static str> {
    let (id_s, body) = s.split_once('#').ok_or("frame must be ID#DATA")?;
    let extended = match id_s.len() {
        3 => false,
        8 => true,
        _ => return Err("id must have 3 (standard) or 8 (extended) hex digits"),
    };
    if !id_s.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err("bad hex digit in id");
    }
    let id = u32::from_str_radix(id_s, 16).map_err(|_| "bad hex digit in id")?;
    if (!extended && id > 0x7FF) || id > 0x1FFF_FFFF {
        return Err("id out of range");
    }
    let mut f = RawFrame {
        id,
        extended,
        fd: false,
        brs: false,
        esi: false,
        rtr: false,
        data: Vec::new(),
    };
    if let Some(fd) = body.strip_prefix('#') {
        let mut chars = fd.chars();
        let flags = chars
            .next()
            .and_then(|c| c.to_digit(16))
            .ok_or("CAN FD frame needs a flags nibble")?;
        if flags > 7 {
            return Err("unknown CAN FD flag");
        }
        f.fd = true;
        f.brs = flags & 1 != 0;
        f.esi = flags & 2 != 0;
        f.data = parse_hex_bytes(chars.as_str())?;
        if !FD_LENGTHS.contains(&f.data.len()) {
            return Err("not a valid CAN FD payload length");
        }
    } else if body == "R" {
        f.rtr = true;
    } else {
        f.data = parse_hex_bytes(body)?;
        if f.data.len() > 8 {
            return Err("classic CAN payload longer than 8 bytes");
        }
    }
    Ok(f)
}

/// The FD-format flag in candump's flags nibble.
const FDF: u8 = 4;

/// Formats a record exactly as `candump -l` does.
pub fn format_line(r: &LogRecord) -> String {
    let mut s = String::with_capacity(40 + 2 * r.frame.data.len());
    format_into(&mut s, r);
    s
}

fn format_into(s: &mut String, r: &LogRecord) {
    let _ = write!(s, "({:010}.{:06}) {} ", r.sec, r.usec, r.iface);
    let f = &r.frame;
    if f.extended {
        let _ = write!(s, "{:08X}", f.id);
    } else {
        let _ = write!(s, "{:03X}", f.id);
    }
    if f.fd {
        let flags = (f.brs as u8) | ((f.esi as u8) << 1) | FDF;
        let _ = write!(s, "##{flags:X}");
    } else {
        s.push('#');
        if f.rtr {
            s.push('R');
        }
    }
    for b in &f.data {
        let _ = write!(s, "{b:02X}");
    }
}

/// Reads every record of a log, stopping at the first bad line (or, with
/// [`Self::skip_damaged`], past it).
pub struct LogReader<R> {
    input: R,
    origin: String,
    line: u64,
    skip_damaged: bool,
    damage: Damage,
    records: u64,
    gave_up: bool,
}

impl<R: BufRead> LogReader<R> {
    /// A reader of `input`, called `origin` in errors.
    pub fn new(input: R, origin: impl Into<String>) -> Self {
        LogReader {
            input,
            origin: origin.into(),
            line: 0,
            skip_damaged: false,
            damage: Damage::default(),
            records: 0,
            gave_up: false,
        }
    }

    /// Skips lines that are not records (counted in [`Self::damage`]) and ends at a last line
    /// cut short; I/O errors still end the read, and so does a file whose first
    /// [`NOT_A_LOG_AFTER_LINES`] lines hold no record.
    pub fn skip_damaged(mut self) -> Self {
        self.skip_damaged = true;
        self
    }

    /// What was skipped so far.
    pub fn damage(&self) -> &Damage {
        &self.damage
    }

    /// The next line: `Ok(None)` at its end, `Err((error, cut))` for a line that is no
    /// record, `cut` when it is the last and has no newline.
    #[allow(clippy::type_complexity)]
    fn line(&mut self) -> Option<Result<LogRecord, (LogError, bool)>> {
        loop {
            self.line += 1;
            // Bound the read so a binary file without newlines cannot exhaust memory.
            let mut limited = std::io::Read::take(&mut self.input, MAX_LINE as u64 + 2);
            let mut bytes = Vec::new();
            match limited.read_until(b'\n', &mut bytes) {
                Ok(0) => return None,
                Ok(_) => {}
                Err(source) => {
                    let origin = self.origin.clone();
                    return Some(Err((LogError::Io { origin, source }, false)));
                }
            }
            let (origin, line) = (&self.origin, self.line);
            let syntax = |reason, text: &[u8]| LogError::Syntax {
                origin: origin.clone(),
                line,
                reason,
                text: String::from_utf8_lossy(&text[..text.len().min(120)]).into_owned(),
            };
            let terminated = bytes.last() == Some(&b'\n');
            if !terminated && bytes.len() > MAX_LINE {
                let e = syntax("line too long", &bytes);
                if self.skip_damaged {
                    // Resynchronise at the next newline.
                    let mut rest = Vec::new();
                    while let Ok(n) =
                        std::io::Read::take(&mut self.input, 1 << 16).read_until(b'\n', &mut rest)
                    {
                        if n == 0 || rest.last() == Some(&b'\n') {
                            break;
                        }
                        rest.clear();
                    }
                }
                return Some(Err((e, false)));
            }
            let Ok(text) = std::str::from_utf8(&bytes) else {
                return Some(Err((syntax("not text", &bytes), !terminated)));
            };
            let text = text.trim_end_matches('\n');
            if text.trim().is_empty() {
                continue;
            }
            return Some(
                parse_line(text).map_err(|reason| (syntax(reason, text.as_bytes()), !terminated)),
            );
        }
    }
}

impl<R: BufRead> Iterator for LogReader<R> {
    type Item = Result<LogRecord, LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.gave_up {
            return None;
        }
        loop {
            match self.line()? {
                Ok(r) => {
                    self.records += 1;
                    return Some(Ok(r));
                }
                Err((e, _)) if !self.skip_damaged || matches!(e, LogError::Io { .. }) => {
                    return Some(Err(e));
                }
                Err((_, true)) => {
                    self.damage.cut_last_line = true;
                    return None;
                }
                Err((e, false)) => {
                    self.damage.skipped_lines += 1;
                    if self.damage.first.len() < DAMAGE_REPORTED {
                        self.damage.first.push(e.to_string());
                    }
                    if self.records == 0 && self.damage.skipped_lines >= NOT_A_LOG_AFTER_LINES {
                        self.gave_up = true;
                        return Some(Err(LogError::NotALog {
                            origin: self.origin.clone(),
                            lines: self.line,
                            first: self.damage.first[0].clone(),
                        }));
                    }
                }
            }
        }
    }
}

/// Reads the whole log at `path` and returns how many records it holds, or the first bad
/// line: a recorded run is checked before anything is made from it, so a truncated or
/// corrupted log fails before any output exists.
pub fn check_log(path: &std::path::Path) -> Result<u64, LogError> {
    check_damaged_log(path, false).map(|(n, _)| n)
}

/// [`check_log`], or with `skip_damaged` the records and what [`LogReader::skip_damaged`]
/// would skip.
pub fn check_damaged_log(
    path: &std::path::Path,
    skip_damaged: bool,
) -> Result<(u64, Damage), LogError> {
    let origin = path.display().to_string();
    let file = std::fs::File::open(path).map_err(|source| LogError::Io {
        origin: origin.clone(),
        source,
    })?;
    let mut reader = LogReader::new(std::io::BufReader::new(file), origin);
    reader.skip_damaged = skip_damaged;
    let mut n = 0;
    for r in reader.by_ref() {
        r?;
        n += 1;
    }
    Ok((n, reader.damage))
}

/// Writes records in candump format.
pub fn write_record(out: &mut impl Write, r: &LogRecord) -> std::io::Result<()> {
    out.write_all(format_line(r).as_bytes())?;
    out.write_all(b"\n")
}

/// The frames a receiver passes on, written to a candump log as they arrive so the run can be
/// replayed later through the same pipeline. A write failure ends the recording (it is
/// reported once, by [`Recorder::finish`] and a log line) and never the caller's work.
pub struct Recorder<W: Write> {
    out: Option<std::io::BufWriter<W>>,
    origin: String,
    line: String,
    flushed_sec: u64,
    frames: u64,
    bytes: u64,
    error: Option<String>,
}

impl<W: Write> Recorder<W> {
    /// A recorder writing to `out`, called `origin` in its messages.
    pub fn new(out: W, origin: impl Into<String>) -> Self {
        Recorder {
            out: Some(std::io::BufWriter::new(out)),
            origin: origin.into(),
            line: String::with_capacity(200),
            flushed_sec: 0,
            frames: 0,
            bytes: 0,
            error: None,
        }
    }

    /// Appends one frame; flushed at least once per second of frame time.
    pub fn record(&mut self, r: &LogRecord) {
        let Some(w) = self.out.as_mut() else { return };
        self.line.clear();
        format_into(&mut self.line, r);
        self.line.push('\n');
        // One write per line: the buffer then only ever reaches the file in whole lines, so a
        // recording cut short by a power loss still replays up to its last line.
        let mut res = w.write_all(self.line.as_bytes());
        if res.is_ok() && r.sec != self.flushed_sec {
            self.flushed_sec = r.sec;
            res = w.flush();
        }
        match res {
            Ok(()) => {
                self.frames += 1;
                self.bytes += self.line.len() as u64;
            }
            Err(e) => self.fail(e),
        }
    }

    /// Bytes of the lines recorded so far.
    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    /// Whether a write failed (nothing more is recorded).
    pub fn failed(&self) -> bool {
        self.error.is_some()
    }

    fn fail(&mut self, e: std::io::Error) {
        let msg = format!(
            "{}: {e}; recording stopped after {} frames",
            self.origin, self.frames
        );
        tracing::error!("{msg}");
        self.error = Some(msg);
        // Taken apart, not dropped (a drop would flush again): the buffered lines are given up.
        if let Some(w) = self.out.take() {
            let _ = w.into_parts();
        }
    }

    /// Flushes; returns the frames recorded, or why the recording stopped.
    pub fn finish(mut self) -> Result<u64, String> {
        if let Some(w) = self.out.as_mut() {
            if let Err(e) = w.flush() {
                self.fail(e);
            }
        }
        match self.error {
            Some(e) => Err(e),
            None => Ok(self.frames),
        }
    }
}

#[cfg(test)]
mod tests;
