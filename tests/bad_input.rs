//! Bad input to every command that reads a file: empty, binary, garbage text, truncated and
//! huge inputs each give exit status 2, an error naming the file (and the line, for line
//! formats), no panic, and nothing written.

mod common;

use common::{bin, repo, walk};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The kinds of bad file every reader meets.
struct BadFiles {
    empty: PathBuf,
    binary: PathBuf,
    garbage: PathBuf,
    /// A sparse 1 GiB file of NUL bytes: refused without being read into memory.
    huge: PathBuf,
}

impl BadFiles {
    fn make(dir: &Path, ext: &str) -> BadFiles {
        let p = |n: &str| dir.join(format!("{n}.{ext}"));
        let b = BadFiles {
            empty: p("empty"),
            binary: p("binary"),
            garbage: p("garbage"),
            huge: p("huge"),
        };
        std::fs::write(&b.empty, "").unwrap();
        // Deterministic bytes with NULs, high bytes and an occasional newline.
        let mut x = 0x2545_f491_u32;
        let bytes: Vec<u8> = (0..4096)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 17;
                x ^= x << 5;
                (x >> 7) as u8
            })
            .collect();
        std::fs::write(&b.binary, bytes).unwrap();
        std::fs::write(&b.garbage, "hello world\nthis is not it = [\n").unwrap();
        std::fs::File::create(&b.huge)
            .unwrap()
            .set_len(1 << 30)
            .unwrap();
        b
    }

    fn all(&self) -> [(&'static str, &Path); 4] {
        [
            ("empty", &self.empty),
            ("binary", &self.binary),
            ("garbage", &self.garbage),
            ("huge", &self.huge),
        ]
    }
}

/// Runs `exe args` in `dir`: exit status 2, every needle in stderr, no panic, no new file.
fn refused(dir: &Path, exe: &str, args: &[&str], needles: &[&str]) {
    let before = walk(dir);
    let o = Command::new(bin(exe))
        .args(args)
        .env(
            "AXLEWATCH__MODEL__PATH",
            repo().join("models/axlewatch-compact.onnx"),
        )
        .current_dir(dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    let what = format!("{exe} {}", args.join(" "));
    assert_eq!(
        o.status.code(),
        Some(2),
        "{what}: status {:?}\n{err}",
        o.status
    );
    assert!(!err.contains("panicked"), "{what} panicked:\n{err}");
    for n in needles {
        assert!(err.contains(n), "{what}: {n:?} not in:\n{err}");
    }
    assert!(err.lines().count() <= 12, "{what}: error too long:\n{err}");
    let after = walk(dir);
    let new: Vec<_> = after.difference(&before).collect();
    assert!(new.is_empty(), "{what} wrote {new:?}");
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn name(p: &Path) -> &str {
    p.file_name().unwrap().to_str().unwrap()
}

/// A valid log of two accelerometer blocks, then a third cut in the middle of its line.
fn truncated_log(dir: &Path) -> PathBuf {
    let p = dir.join("truncated.log");
    let data = "00".repeat(64);
    std::fs::write(
        &p,
        format!(
            "(1767225600.000300) can0 200##5{data}\n(1767225600.003100) can0 200##5{data}\n(1767225600.005900) can0 200##5{}",
            &data[..37]
        ),
    )
    .unwrap();
    p
}

/// `src` (a file of the repository) cut in the middle of its n-th non-empty quoted string.
fn truncated_toml(dir: &Path, src: &str, nth_quote: usize, out: &str) -> PathBuf {
    let text = std::fs::read_to_string(repo().join(src)).unwrap();
    // Inside the nth non-empty string value: an unterminated string.
    let cut = text
        .match_indices(" = \"")
        .filter(|(i, _)| !text[i + 4..].starts_with('"'))
        .nth(nth_quote)
        .unwrap()
        .0
        + 6;
    let p = dir.join(out);
    std::fs::write(&p, &text[..cut]).unwrap();
    p
}

#[test]
fn every_log_reader_refuses_bad_logs_naming_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let bad = BadFiles::make(d, "log");
    let trunc = truncated_log(d);
    let mut cases: Vec<(&str, &Path, String)> =
        vec![("truncated", &trunc, "truncated.log:3".into())];
    for (kind, p) in bad.all() {
        let needle = match kind {
            "empty" => format!("{}: no frames", name(p)),
            _ => format!("{}:1", name(p)),
        };
        cases.push((kind, p, needle));
    }
    for (kind, log, needle) in &cases {
        let j = d.join("j.db");
        let out = d.join("features");
        let faulty = d.join("faulty.log");
        // A last line cut short is the end of a recording unless --strict.
        let strict: &[&str] = if *kind == "truncated" {
            &["--strict"]
        } else {
            &[]
        };
        let runs: Vec<(&str, Vec<&str>)> = vec![
            (
                "axlewatch",
                [&["replay", s(log), "--journal", s(&j), "--quiet"], strict].concat(),
            ),
            (
                "axlewatch",
                [&["features", s(log), "--out", s(&out), "--quiet"], strict].concat(),
            ),
            (
                "axlewatch-sim",
                vec!["faults", s(log), "--out", s(&faulty), "--loss", "0.01"],
            ),
            (
                "axlewatch-sim",
                vec!["play", s(log), "--iface", "vcan9", "--rate", "0"],
            ),
        ];
        for (exe, args) in runs {
            // An empty log is a valid (if useless) input to the fault injector and the player.
            if *kind == "empty" && exe == "axlewatch-sim" {
                continue;
            }
            let needle = if *kind == "empty" {
                name(log)
            } else {
                needle.as_str()
            };
            refused(d, exe, &args, &[needle]);
        }
    }
    // Without --strict, the frames before the cut are a (short) recording.
    let o = Command::new(bin("axlewatch"))
        .args([
            "replay",
            s(&trunc),
            "--quiet",
            "--journal",
            s(&d.join("t.db")),
        ])
        .env(
            "AXLEWATCH__MODEL__PATH",
            repo().join("models/axlewatch-compact.onnx"),
        )
        .env("AXLEWATCH__ICEORYX2__ENABLED", "false")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("the last line is cut short"), "{err}");
    common::assert_journal_valid(&d.join("t.db"));
}

#[test]
fn every_scenario_reader_refuses_bad_scenarios_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let bad = BadFiles::make(d, "toml");
    let trunc = truncated_toml(d, "simulator/scenarios/demo.toml", 3, "truncated.toml");
    let mut files: Vec<(&str, &Path)> = bad.all().to_vec();
    files.push(("truncated", &trunc));
    for (kind, sc) in files {
        let out = d.join("out");
        let log = d.join("r.log");
        let mut needles = vec![name(sc)];
        match kind {
            "huge" => needles.push("limit"),
            "empty" => needles.push("missing field"),
            "binary" | "garbage" | "truncated" => needles.push("line"),
            _ => {}
        }
        for (exe, args) in [
            (
                "axlewatch-sim",
                vec!["signals", s(sc), "--out", s(&out), "--quiet"],
            ),
            (
                "axlewatch-sim",
                vec!["render", s(sc), "--out", s(&log), "--quiet"],
            ),
            ("axlewatch-sim", vec!["live", s(sc), "--iface", "vcan9"]),
            (
                "axlewatch",
                vec!["demo", "--scenario", s(sc), "--out", s(&out)],
            ),
        ] {
            refused(d, exe, &args, &needles);
        }
    }
}

#[test]
fn the_daemon_refuses_bad_configurations_and_journals_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let bad = BadFiles::make(d, "toml");
    let trunc = truncated_toml(d, "deploy/axlewatch.toml", 2, "truncated.toml");
    let mut files: Vec<(&str, &Path)> = bad.all().to_vec();
    files.push(("truncated", &trunc));
    for (kind, cfg) in files {
        // An empty configuration is valid (the defaults): `run` waits for can0 (tests/daemon
        // `a_missing_interface_is_waited_for`).
        if kind == "empty" {
            continue;
        }
        let needles: Vec<&str> = match kind {
            "huge" => vec![name(cfg), "limit"],
            _ => vec![name(cfg), "line"],
        };
        refused(
            d,
            "axlewatch",
            &["run", "--config", s(cfg), "--max-s", "1"],
            &needles,
        );
        let log = truncated_log(d);
        refused(d, "axlewatch", &["check", "--config", s(cfg)], &needles);
        refused(
            d,
            "axlewatch",
            &["replay", s(&log), "--config", s(cfg), "--quiet"],
            &needles,
        );
        std::fs::remove_file(log).unwrap();
    }
    let bad = BadFiles::make(d, "db");
    for (kind, db) in bad.all() {
        let needle = match kind {
            "empty" => "not an alarm journal",
            _ => "not a database",
        };
        refused(
            d,
            "axlewatch",
            &["alarms", "--db", s(db)],
            &[name(db), needle],
        );
    }
    // A dataset directory whose description is bad.
    for (kind, p) in BadFiles::make(d, "json").all() {
        let ds = d.join(format!("ds-{kind}"));
        std::fs::create_dir(&ds).unwrap();
        std::fs::rename(p, ds.join("dataset.json")).unwrap();
        let model = repo().join("models/axlewatch-compact.onnx");
        refused(
            d,
            "axlewatch",
            &["eval", s(&ds), "--model", s(&model), "--quiet"],
            &["dataset.json"],
        );
    }
}
