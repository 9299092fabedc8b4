//! Faults injected into a rendered run (`axlewatch-sim faults`) and replayed: the pipeline
//! never panics, detects and counts every fault, flags what it cannot trust, and still finds
//! the defects.

mod common;
use common::bin;

use std::path::{Path, PathBuf};
use std::process::Command;

struct Faulted {
    counts: serde_json::Value,
    replay: serde_json::Value,
    /// The replay's log.
    log: String,
}

fn render_short(dir: &Path) -> PathBuf {
    let log = dir.join("run.log");
    common::render("simulator/scenarios/short.toml", &log);
    log
}

fn replay(log: &Path, dir: &Path, name: &str) -> serde_json::Value {
    replay_logged(log, dir, name).0
}

/// The replay's JSON and its log (at `info`).
fn replay_logged(log: &Path, dir: &Path, name: &str) -> (serde_json::Value, String) {
    let json = dir.join(format!("{name}.json"));
    let o = Command::new(bin("axlewatch"))
        .args(["replay", "--quiet", "--json"])
        .arg(&json)
        .arg("--journal")
        .arg(dir.join(format!("{name}.db")))
        .arg(log)
        .env("AXLEWATCH__ICEORYX2__ENABLED", "false")
        .env("RUST_LOG", "info")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "replay {name}: {stderr}");
    let json = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    common::assert_replay_records_valid(&json, name);
    (json, stderr)
}

fn faulted(log: &Path, dir: &Path, name: &str, args: &[&str]) -> Faulted {
    let out = dir.join(format!("{name}.log"));
    let o = Command::new(bin("axlewatch-sim"))
        .arg("faults")
        .arg(log)
        .arg("--out")
        .arg(&out)
        .args(args)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let counts = serde_json::from_slice(&o.stdout).unwrap();
    let (replay, log) = replay_logged(&out, dir, name);
    Faulted {
        counts,
        replay,
        log,
    }
}

fn u(v: &serde_json::Value) -> u64 {
    v.as_u64().unwrap()
}

/// Defects of a replay's score that an alarm found.
fn found(score: &serde_json::Value) -> usize {
    score["findings"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|x| !x["error_m"].is_null())
        .count()
}

#[test]
fn every_fault_is_survived_detected_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let log = render_short(d);
    let clean = replay(&log, d, "clean");
    let cs = &clean["summary"];
    assert_eq!(u(&cs["lost_blocks"]), 0);
    assert_eq!(u(&cs["decode_errors"]), 0);

    // Loss: every missing accelerometer block is seen as a sequence gap.
    let f = faulted(&log, d, "loss", &["--loss", "0.02", "--seed", "4"]);
    let s = &f.replay["summary"];
    assert!(u(&s["lost_blocks"]) > 0, "{s}");
    assert!(
        u(&s["lost_blocks"]) <= u(&f.counts["lost"]),
        "{s} {}",
        f.counts
    );
    assert!(u(&s["frames"]) == u(&f.counts["frames_out"]), "{s}");

    // Truncated frames and unknown identifiers are decode errors, each one counted.
    let f = faulted(
        &log,
        d,
        "garbled",
        &["--truncate", "0.01", "--unknown-id", "0.01", "--seed", "5"],
    );
    let s = &f.replay["summary"];
    let injected = u(&f.counts["truncated"]) + u(&f.counts["unknown_id"]);
    assert!(injected > 100);
    assert!(
        u(&s["decode_errors"]) <= injected
            && u(&s["decode_errors"]) >= u(&f.counts["truncated"]).max(u(&f.counts["unknown_id"])),
        "{s} {}",
        f.counts
    );

    // Duplicates and reordering: dropped, never counted twice.
    let f = faulted(
        &log,
        d,
        "dup",
        &["--duplicate", "0.01", "--reorder", "0.01", "--seed", "6"],
    );
    let s = &f.replay["summary"];
    assert_eq!(u(&s["decode_errors"]), 0);
    assert_eq!(u(&s["windows"]), u(&cs["windows"]), "{s}");

    // A sensor silent for 3 s: its gap is filled, marked lost, and those windows flagged.
    let f = faulted(&log, d, "silent", &["--silent", "2:4:3"]);
    let s = &f.replay["summary"];
    assert!(u(&f.counts["silenced"]) > 1000, "{}", f.counts);
    assert!(
        u(&s["lost_blocks"]) > 0 && u(&s["flagged_windows"]) > 0,
        "{s}"
    );
    for a in f.replay["alarms"].as_array().unwrap() {
        assert!(a["lat"].as_f64().unwrap().is_finite());
    }
    // … and the log names the sensor when it falls silent and when it is heard again.
    assert!(
        f.log
            .contains("accelerometer channel 2 (axle 2, left) silent for")
            && f.log
                .contains("accelerometer channel 2 (axle 2, left) back after 3"),
        "{}",
        f.log
    );
    assert!(u(&s["silences"]) >= 1, "{s}");
    // The other axles of that side inspected what axle 2 missed.
    let not_inspected = |f: &Faulted, rail: &str| -> f64 {
        let stretches = f.replay["coverage"].as_array().unwrap();
        assert!(!stretches.is_empty(), "{}", f.replay);
        stretches
            .iter()
            .filter(|c| c["rail"] == rail && c["state"] != "inspected")
            .map(|c| c["to_m"].as_f64().unwrap() - c["from_m"].as_f64().unwrap())
            .sum()
    };
    assert_eq!(not_inspected(&f, "left") + not_inspected(&f, "right"), 0.0);
    // Every sensor of the left side silent for 3 s: that stretch of the left rail was not
    // inspected (the windows there are degraded), and is recorded so; the right rail was.
    let f = faulted(
        &log,
        d,
        "left-silent",
        &[
            "--silent", "0:4:3", "--silent", "2:4:3", "--silent", "4:4:3", "--silent", "6:4:3",
        ],
    );
    let left = not_inspected(&f, "left");
    assert!(
        left >= 20.0,
        "{left} m of the left rail not inspected: {}",
        f.replay["coverage"]
    );
    assert_eq!(not_inspected(&f, "right"), 0.0, "{}", f.replay["coverage"]);

    // GNSS outage (a tunnel) and odometry dropout: the run goes on, alarms stay geo-tagged.
    let f = faulted(
        &log,
        d,
        "outage",
        &["--gnss-outage", "3:6", "--odometry-dropout", "8:0.5"],
    );
    assert!(u(&f.counts["gnss_dropped"]) > 0 && u(&f.counts["odometry_dropped"]) > 0);
    assert!(f.log.contains("GNSS fix lost for 5"), "{}", f.log);
    assert!(
        !f.log.contains("odometry silent"),
        "half a second is a gap: {}",
        f.log
    );
    // The half second without odometry: those windows have no trustworthy chainage.
    assert!(
        u(&f.replay["summary"]["flagged_windows"]) > 0,
        "{}",
        f.replay["summary"]
    );
    for a in f.replay["alarms"].as_array().unwrap() {
        assert!(a["lat"].as_f64().unwrap().is_finite(), "{a}");
    }
}

/// 2% loss + 1% duplicates + 1% corruption, five fault seeds: ≥ 90% of the defects found
/// over all of them (one seed alone is 9 defects, where one miss is 88.9%) and no alarm on
/// healthy track in any.
#[test]
fn detection_survives_loss_duplicates_and_corruption() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let log = render_short(d);
    let clean = replay(&log, d, "clean");
    let defects = clean["score"]["findings"].as_array().unwrap().len();
    eprintln!(
        "clean: found {} of {defects}, false {}",
        found(&clean["score"]),
        clean["score"]["false_alarms"]
    );
    let (mut total, mut hits) = (0, 0);
    for seed in 7..=11 {
        let name = format!("mixed{seed}");
        let f = faulted(
            &log,
            d,
            &name,
            &[
                "--loss",
                "0.02",
                "--duplicate",
                "0.01",
                "--corrupt",
                "0.01",
                "--seed",
                &seed.to_string(),
            ],
        );
        let s = &f.replay["summary"];
        // Corruption is seen: inconsistent headers dropped, spikes repaired, positions refused.
        assert!(
            u(&s["corrupt_blocks"]) + u(&s["repaired_samples"]) + u(&s["rejected_position"]) > 0,
            "{s}"
        );
        let m = &f.replay["score"];
        eprintln!(
            "seed {seed}: found {} false {}",
            found(m),
            m["false_alarms"]
        );
        assert_eq!(
            u(&m["false_alarms"]),
            0,
            "seed {seed}: alarms on healthy track: {m}"
        );
        total += defects;
        hits += found(m);
    }
    assert!(
        hits * 10 >= total * 9,
        "found {hits} of {total} defects under faults (< 90%)"
    );
}

/// Axles 2 and 3 dead on both rails for the whole run: no defect can reach three
/// confirmations, so what is found is found through one window's `high_confidence`
/// (`alarms.high_confidence = 1.0` finds none of them). Most defects must still be found, and
/// nothing raised on healthy track.
#[test]
fn two_dead_axles_leave_most_defects_found() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let log = render_short(d);
    // Channels 2..=5: axles 2 and 3, left and right.
    let f = faulted(
        &log,
        d,
        "dead",
        &[
            "--silent",
            "2:0:100000",
            "--silent",
            "3:0:100000",
            "--silent",
            "4:0:100000",
            "--silent",
            "5:0:100000",
        ],
    );
    let m = &f.replay["score"];
    let defects = m["findings"].as_array().unwrap().len();
    assert_eq!(u(&m["false_alarms"]), 0, "alarms on healthy track: {m}");
    assert!(
        found(m) * 2 > defects,
        "found {} of {defects} with axles 2 and 3 dead: {m}",
        found(m)
    );
}

#[test]
fn bad_fault_options_are_refused_naming_the_option() {
    let run = |args: &[&str]| {
        let o = Command::new(bin("axlewatch-sim"))
            .args([
                "faults",
                "/nonexistent/run.log",
                "--out",
                "/nonexistent/out.log",
            ])
            .args(args)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    assert!(run(&["--loss", "2"]).contains("--loss 2"));
    assert!(run(&["--silent", "1:2"]).contains("--silent \"1:2\""));
    assert!(run(&["--clock-jump", "a:b:c"]).contains("--clock-jump"));
    assert!(run(&[]).contains("/nonexistent/run.log"));
}

/// A recording from the field: lines with a flipped hex digit, a bad flags nibble or a
/// mangled timestamp, garbage lines between the records, and the last line cut by a power
/// loss. The replay skips and counts them, names the first ones, and finds what it finds on
/// the clean recording; `--strict` refuses the file at its first damaged line.
/// A run replayed again into the journal that holds it adds nothing twice, and says so.
#[test]
fn a_run_replayed_again_into_its_journal_adds_nothing_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let log = render_short(d);
    let (first, said) = replay_logged(&log, d, "run");
    let alarms = u(&first["summary"]["alarms"]);
    assert!(alarms > 0, "{}", first["summary"]);
    assert!(!said.contains("in the journal already"), "{said}");
    let (again, said) = replay_logged(&log, d, "run");
    assert_eq!(u(&again["summary"]["alarms"]), 0, "{}", again["summary"]);
    assert_eq!(u(&again["summary"]["duplicate_alarms"]), alarms);
    assert!(
        said.contains(&format!(
            "{alarms} alarms of this run were in the journal already"
        )),
        "{said}"
    );
}

#[test]
fn a_damaged_recording_replays_past_its_damaged_lines() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let log = render_short(d);
    let clean = replay(&log, d, "clean");
    let text = std::fs::read_to_string(&log).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let n = lines.len();
    let mut damaged = Vec::new();
    for (k, i) in (1..=12).map(|k| (k, k * n / 14)) {
        let l = &mut lines[i];
        match k % 4 {
            // A hex digit of the data.
            0 => l.replace_range(l.len() - 3..l.len() - 2, "Z"),
            // The CAN FD flags nibble (the character after "##").
            1 => {
                let at = l.find("##").expect("CAN FD frames") + 2;
                l.replace_range(at..at + 1, "x");
            }
            // The timestamp's decimal point.
            2 => *l = l.replacen('.', ":", 1),
            _ => {}
        }
        if k % 4 == 3 {
            lines.insert(i, "### 0xDEADBEEF garbage on the serial console ###".into());
        }
        damaged.push(i + 1);
    }
    // Cut within the data, after an odd number of hex digits: cut after an even number, the
    // line could still be a valid (shorter) frame, which the frame decoder then refuses.
    let last = lines.last_mut().unwrap();
    let data_at = last.find("##").unwrap() + 3;
    last.truncate(data_at + 2 * ((last.len() - data_at) / 4) + 1);
    let bad = d.join("damaged.log");
    std::fs::write(&bad, lines.join("\n")).unwrap();
    std::fs::copy(d.join("run.truth.json"), d.join("damaged.truth.json")).unwrap();

    let json = d.join("damaged.json");
    let o = Command::new(bin("axlewatch"))
        .args(["replay", "--quiet", "--json"])
        .arg(&json)
        .arg("--journal")
        .arg(d.join("damaged.db"))
        .arg(&bad)
        .env("AXLEWATCH__ICEORYX2__ENABLED", "false")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    common::assert_replay_records_valid(&r, "damaged.json");
    assert_eq!(
        u(&r["recording"]["skipped_lines"]),
        12,
        "{}",
        r["recording"]
    );
    assert_eq!(r["recording"]["cut_last_line"], true);
    assert!(
        err.contains(&format!("damaged.log:{}: ", damaged[0])),
        "the first damaged line is named: {err}"
    );
    assert!(err.contains("7 more damaged lines skipped"), "{err}");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("12 damaged lines skipped"), "{stdout}");
    assert_eq!(found(&r["score"]), found(&clean["score"]));
    assert_eq!(r["score"]["false_alarms"], clean["score"]["false_alarms"]);
    // Alarm by alarm: the same rail, class and place as on the clean recording.
    let alarms = |doc: &serde_json::Value| {
        let mut v: Vec<(String, u64, f64)> = doc["alarms"]
            .as_array()
            .unwrap()
            .iter()
            .map(|a| {
                (
                    a["rail"].to_string(),
                    u(&a["tss"]),
                    a["chainage_m"].as_f64().unwrap(),
                )
            })
            .collect();
        v.sort_by(|a, b| a.partial_cmp(b).unwrap());
        v
    };
    let (damaged_alarms, clean_alarms) = (alarms(&r), alarms(&clean));
    assert_eq!(damaged_alarms.len(), clean_alarms.len());
    for (a, b) in damaged_alarms.iter().zip(&clean_alarms) {
        assert!(
            a.0 == b.0 && a.1 == b.1 && (a.2 - b.2).abs() < 0.25,
            "damaged {damaged_alarms:?}\nclean {clean_alarms:?}"
        );
    }

    let o = Command::new(bin("axlewatch"))
        .args(["replay", "--quiet", "--strict", "--journal"])
        .arg(d.join("strict.db"))
        .arg(&bad)
        .env("AXLEWATCH__ICEORYX2__ENABLED", "false")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("damaged.log:{}:", damaged[0])),
        "{err}"
    );
    assert!(!d.join("strict.db").exists(), "nothing written on refusal");
}
