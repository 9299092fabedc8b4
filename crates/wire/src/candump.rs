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
            Ok(()) => self.frames += 1,
            Err(e) => self.fail(e),
        }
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
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn parses_and_formats_candump_lines_byte_for_byte() {
        for line in [
            "(1700000000.123456) can0 123#DEADBEEF",
            "(0000000001.000001) vcan0 12345678#00",
            "(1700000000.000000) can1 7FF#R",
            "(1700000000.000000) can0 100##5000102030405060708090A0B0C0D0E0F",
            "(1700000000.000000) can0 100##7",
            "(1700000000.999999) can0 000#",
        ] {
            let r = parse_line(line).unwrap_or_else(|e| panic!("{line}: {e}"));
            assert_eq!(format_line(&r), line);
        }
        let r = parse_line("(1700000000.123456) can0 100##1AABB").unwrap();
        assert!(r.frame.fd && r.frame.brs && !r.frame.esi);
        assert_eq!(r.frame.data, vec![0xAA, 0xBB]);
        // Older kernels' logs (no FDF) read the same and are written the modern way.
        assert_eq!(format_line(&r), "(1700000000.123456) can0 100##5AABB");
        assert_eq!(
            parse_line("(1.000000) can0 100##8").unwrap_err(),
            "unknown CAN FD flag"
        );
        assert!((r.time_s() - 1_700_000_000.123456).abs() < 1e-6);
    }

    #[test]
    fn malformed_lines_are_errors_with_line_numbers() {
        let bad = [
            ("", None),
            ("garbage", Some("expected '(' timestamp")),
            (
                "(17.12) can0 123#00",
                Some("timestamp must be SEC.USEC with 6 digits of microseconds"),
            ),
            (
                "(1.000000) can0 1234#00",
                Some("id must have 3 (standard) or 8 (extended) hex digits"),
            ),
            (
                "(1.000000) can0 123#0",
                Some("odd number of hex digits in data"),
            ),
            (
                "(1.000000) can0 123#001122334455667788",
                Some("classic CAN payload longer than 8 bytes"),
            ),
            (
                "(1.000000) can0 123##1001122334455667788",
                Some("not a valid CAN FD payload length"),
            ),
            (
                "(1.000000) can0 123##",
                Some("CAN FD frame needs a flags nibble"),
            ),
            ("(1.000000) can0 800#00", Some("id out of range")),
            ("(1.000000) can0 12G#00", Some("bad hex digit in id")),
            ("(1.000000) can0 +7F#00", Some("bad hex digit in id")),
            // Found by fuzzing: a multi-byte character in the data used to panic.
            (
                "(1.000000) can0 123#0\u{43d}9",
                Some("bad hex digit in data"),
            ),
            ("(1.000000) can0 123#+A", Some("bad hex digit in data")),
            (
                "(1.000000) can0 123#Rxy",
                Some("odd number of hex digits in data"),
            ),
            ("(1.000000) can0", Some("expected 'IFACE FRAME'")),
        ];
        for (line, want) in bad {
            match want {
                None => assert!(parse_line(line).is_err()),
                Some(w) => assert_eq!(parse_line(line).unwrap_err(), w, "{line}"),
            }
        }
        let text = b"(1.000000) can0 123#00\n\n(2.000000) can0 12x#00\n";
        let recs: Vec<_> = LogReader::new(&text[..], "run.log").collect();
        assert!(recs[0].is_ok());
        let e = recs[1].as_ref().unwrap_err().to_string();
        assert!(e.starts_with("run.log:3: bad hex digit in id"), "{e}");
    }

    #[test]
    fn a_lenient_read_skips_damaged_lines_and_ends_at_a_cut_one() {
        let d = "00".repeat(64);
        let text = format!(
            "(1.000000) can0 200##5{d}\n\
             (1.002800) can0 200##5{}G\n\
             (1.005600) can0 200##G{d}\n\
             (1.0084x0) can0 200##5{d}\n\
             ~~~ a line of garbage ~~~\n\
             (1.011200) can0 200##5{d}\n\
             (1.014000) can0 200##5{}",
            &d[..127],
            &d[..37]
        );
        let strict: Vec<_> = LogReader::new(text.as_bytes(), "run.log").collect();
        assert!(strict[1]
            .as_ref()
            .unwrap_err()
            .to_string()
            .starts_with("run.log:2: "));
        let mut r = LogReader::new(text.as_bytes(), "run.log").skip_damaged();
        let recs: Vec<_> = r.by_ref().collect::<Result<_, _>>().unwrap();
        assert_eq!(recs.iter().map(|x| x.usec).collect::<Vec<_>>(), [0, 11200]);
        let dmg = r.damage();
        assert_eq!(dmg.skipped_lines, 4);
        assert!(dmg.cut_last_line);
        assert_eq!(dmg.first.len(), 4);
        for (k, e) in dmg.first.iter().enumerate() {
            assert!(e.starts_with(&format!("run.log:{}: ", k + 2)), "{e}");
        }
        assert!(
            dmg.first[0].contains("bad hex digit in data"),
            "{}",
            dmg.first[0]
        );
        assert!(dmg.first[1].contains("flags nibble"), "{}", dmg.first[1]);
        assert!(dmg.first[2].contains("timestamp"), "{}", dmg.first[2]);
        // A line too long is skipped whole: the reader resynchronises at its newline.
        let long = format!(
            "(1.000000) can0 200##5{d}\n{}\n(1.002800) can0 200##5{d}\n",
            "7".repeat(3000)
        );
        let mut r = LogReader::new(long.as_bytes(), "long.log").skip_damaged();
        assert_eq!(r.by_ref().filter(Result::is_ok).count(), 2);
        assert_eq!(r.damage().skipped_lines, 1);
    }

    #[test]
    fn a_lenient_read_of_no_log_at_all_gives_up_naming_the_first_line() {
        let junk = "this is not a log\n".repeat(2000);
        let r: Vec<_> = LogReader::new(junk.as_bytes(), "junk.txt")
            .skip_damaged()
            .collect();
        assert_eq!(r.len(), 1);
        let e = r[0].as_ref().unwrap_err().to_string();
        assert!(
            e.starts_with("junk.txt: not a candump log") && e.contains("junk.txt:1: "),
            "{e}"
        );
        // Valid frames first: damage later is only damage.
        let mixed = format!("(1.000000) can0 123#00\n{junk}");
        let mut r = LogReader::new(mixed.as_bytes(), "mixed.log").skip_damaged();
        assert_eq!(r.by_ref().filter(Result::is_ok).count(), 1);
        assert_eq!(r.damage().skipped_lines, 2000);
    }

    #[test]
    fn binary_and_huge_input_is_rejected_without_panic() {
        let bin: Vec<u8> = (0..5000u32).map(|i| (i * 7 % 256) as u8).collect();
        let r: Vec<_> = LogReader::new(&bin[..], "bin").take(20).collect();
        assert!(r.iter().all(|x| x.is_err()));
        let huge = vec![b'('; 1 << 20];
        let r: Vec<_> = LogReader::new(&huge[..], "huge").take(3).collect();
        assert!(r[0]
            .as_ref()
            .unwrap_err()
            .to_string()
            .contains("line too long"));
    }

    fn record_at(sec: u64, usec: u32, byte: u8) -> LogRecord {
        LogRecord {
            sec,
            usec,
            iface: "vcan1".into(),
            frame: RawFrame::fd(0x123, vec![byte; 12]),
        }
    }

    #[test]
    fn a_recording_reads_back_as_the_frames_recorded() {
        let recs: Vec<LogRecord> = (0..500u32)
            .map(|i| {
                record_at(
                    1_700_000_000 + u64::from(i / 200),
                    i * 997 % 1_000_000,
                    i as u8,
                )
            })
            .collect();
        let mut file = Vec::new();
        let mut rec = Recorder::new(&mut file, "mem");
        for r in &recs {
            rec.record(r);
        }
        assert_eq!(rec.finish(), Ok(500));
        let back: Vec<LogRecord> = LogReader::new(&file[..], "mem")
            .map(Result::unwrap)
            .collect();
        assert_eq!(back, recs);
    }

    /// Accepts `room` bytes, then fails every write; counts the flushes that reached it.
    struct FailingDisk {
        written: Vec<u8>,
        room: usize,
        flushes: usize,
    }

    impl Write for FailingDisk {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            if self.written.len() + buf.len() > self.room {
                return Err(std::io::Error::other("disk full"));
            }
            self.written.extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            self.flushes += 1;
            Ok(())
        }
    }

    #[test]
    fn a_failing_disk_stops_the_recording_in_whole_lines_and_says_why() {
        let mut disk = FailingDisk {
            written: Vec::new(),
            room: 50_000,
            flushes: 0,
        };
        let mut rec = Recorder::new(&mut disk, "rec/run-1.log");
        // A new second flushes: the first 100 frames are in the file before the disk fills.
        for i in 0..2000u32 {
            rec.record(&record_at(10 + u64::from(i / 100), i, 7));
        }
        let e = rec.finish().unwrap_err();
        assert!(
            e.contains("rec/run-1.log")
                && e.contains("disk full")
                && e.contains("recording stopped"),
            "{e}"
        );
        assert!(disk.flushes >= 1);
        let text = std::str::from_utf8(&disk.written).unwrap();
        assert!(
            text.ends_with('\n') && text.len() > 5000,
            "{} bytes",
            text.len()
        );
        for (i, l) in text.lines().enumerate() {
            assert_eq!(
                parse_line(l).unwrap(),
                record_at(10 + i as u64 / 100, i as u32, 7)
            );
        }
    }

    proptest! {
        #[test]
        fn records_round_trip(sec in 0u64..10_000_000_000, usec in 0u32..1_000_000, ext: bool, fd: bool, brs: bool, esi: bool,
                              id in 0u32..0x1FFF_FFFF, len_i in 0usize..16, seed: u8) {
            let id = if ext { id } else { id & 0x7FF };
            let len = if fd { FD_LENGTHS[len_i] } else { len_i.min(8) };
            let data: Vec<u8> = (0..len).map(|i| (i as u8).wrapping_mul(31).wrapping_add(seed)).collect();
            let frame = RawFrame { id, extended: ext, fd, brs: fd && brs, esi: fd && esi, rtr: false, data };
            let r = LogRecord { sec, usec, iface: "can0".into(), frame };
            prop_assert_eq!(parse_line(&format_line(&r)).unwrap(), r);
        }

        #[test]
        fn arbitrary_text_never_panics(s in "\\PC{0,200}") {
            let _ = parse_line(&s);
        }
    }
}
