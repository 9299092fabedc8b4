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
        e.contains("rec/run-1.log") && e.contains("disk full") && e.contains("recording stopped"),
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
