//! The commands as an operator meets them: `alarms` output formats, set-ups refused with
//! what is wrong named, JSON log lines, `replay --model`, a failing log, a stop signal.

use super::*;

#[test]
fn alarms_command_prints_table_json_and_geojson() {
    let dir = tempfile::tempdir().unwrap();
    let log = rendered(dir.path(), "simulator/scenarios/short.toml");
    let svc = service("alarms");
    let db = dir.path().join("j.db");
    assert!(replay(&log, &svc, &db, &[]).status().unwrap().success());
    let n = journal_ids(&db).len();
    let run = |args: &[&str]| {
        let o = Command::new(bin("axlewatch"))
            .args(["alarms", "--db", db.to_str().unwrap()])
            .args(args)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8(o.stdout).unwrap()
    };
    // A closed standard output (`axlewatch alarms … | head`) ends it by SIGPIPE, no panic.
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let o = Command::new(bin("axlewatch"))
        .args(["alarms", "--db", db.to_str().unwrap()])
        .stdout(writer)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(
        std::os::unix::process::ExitStatusExt::signal(&o.status),
        Some(13),
        "{:?} {stderr}",
        o.status
    );
    let geo: serde_json::Value = serde_json::from_str(&run(&["--format", "geojson"])).unwrap();
    assert_eq!(geo["type"], "FeatureCollection");
    let f = geo["features"].as_array().unwrap();
    assert_eq!(f.len(), n);
    let c = &f[0]["geometry"]["coordinates"];
    // RFC 7946: [lon, lat]; the bundled scenarios are near 121.4 E, 31.2 N.
    assert!((c[0].as_f64().unwrap() - 121.4).abs() < 0.1, "{c}");
    assert!((c[1].as_f64().unwrap() - 31.2).abs() < 0.1, "{c}");
    for k in [
        "chainage_m",
        "tss",
        "confidence",
        "confirmations",
        "rail",
        "probabilities",
        "model",
    ] {
        assert!(!f[0]["properties"][k].is_null(), "{k}");
    }
    let all: Vec<serde_json::Value> = serde_json::from_str(&run(&["--format", "json"])).unwrap();
    common::assert_json_records_valid(&all, "alarms --format json");
    assert_eq!(all.len(), n);
    let t = all[n / 2]["time_utc"].as_str().unwrap().to_string();
    let later: Vec<serde_json::Value> =
        serde_json::from_str(&run(&["--format", "json", "--since", &t])).unwrap();
    assert!(
        later.len() < n && !later.is_empty(),
        "{} of {n}",
        later.len()
    );
    let table = run(&[]);
    assert!(table.contains(&format!("{n} alarms in")), "{table}");
    let o = Command::new(bin("axlewatch"))
        .args(["alarms", "--db", "/nonexistent/j.db"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent/j.db"));
}

/// Runs `axlewatch ARGS` in `dir`; asserts it fails naming every `needle` and writes nothing.
fn refused(dir: &Path, args: &[&str], env: &[(&str, &str)], needles: &[&str]) {
    let before: BTreeSet<PathBuf> = walk(dir);
    let o = Command::new(bin("axlewatch"))
        .args(args)
        .envs(env.iter().copied())
        .current_dir(dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_ne!(o.status.code(), Some(0), "{args:?} succeeded");
    for n in needles {
        assert!(err.contains(n), "{args:?}: {n:?} not in {err}");
    }
    assert_eq!(walk(dir), before, "{args:?} wrote files");
}

#[test]
fn bad_config_missing_or_mismatched_model_and_impossible_interface_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let model = repo().join("models/axlewatch-compact.onnx");
    let write = |name: &str, body: &str| {
        let p = d.join(name);
        std::fs::write(&p, body).unwrap();
        p.to_str().unwrap().to_string()
    };
    let base = format!(
        "[model]\npath = \"{}\"\n[journal]\npath = \"out/j.db\"\n[iceoryx2]\nenabled = false\n",
        model.display()
    );
    let typo = write(
        "typo.toml",
        &format!("{base}[alarms]\nmin_confirmation = 2\n"),
    );
    refused(
        d,
        &["run", "--config", &typo],
        &[],
        &["typo.toml", "min_confirmation"],
    );
    let range = write(
        "range.toml",
        &format!("{base}[alarms]\nhigh_confidence = 1.5\n"),
    );
    refused(
        d,
        &["run", "--config", &range],
        &[],
        &["range.toml", "alarms.high_confidence = 1.5"],
    );
    refused(
        d,
        &["run", "--config", &typo.replace("typo", "nothere")],
        &[],
        &["nothere.toml"],
    );
    let env = write("env.toml", &base);
    refused(
        d,
        &["run", "--config", &env],
        &[("AXLEWATCH__ALARMS__MIN_CONFIRMATIONS", "9")],
        &["alarms.min_confirmations = 9"],
    );
    let nomodel = write(
        "nomodel.toml",
        &base.replace(&model.display().to_string(), "/nonexistent/model.onnx"),
    );
    refused(
        d,
        &["run", "--config", &nomodel],
        &[],
        &["/nonexistent/model.onnx", "model.path", "nomodel.toml"],
    );
    let pinned = write(
        "pinned.toml",
        &base.replace(
            "[journal]",
            &format!("sha256 = \"{}\"\n[journal]", "0".repeat(64)),
        ),
    );
    // The error names the model's actual digest.
    let actual: String = {
        use sha2::{Digest, Sha256};
        let digest = Sha256::digest(std::fs::read(&model).unwrap());
        digest.iter().map(|b| format!("{b:02x}")).collect()
    };
    refused(
        d,
        &["run", "--config", &pinned],
        &[],
        &["SHA-256", &actual, &"0".repeat(64)],
    );
    let other = write(
        "other.toml",
        &format!("{base}[features]\nf_max_hz = 1900.0\n"),
    );
    refused(
        d,
        &["run", "--config", &other],
        &[],
        &["feature", "db71fa8e3daea5ab"],
    );
    // A name no interface can have is refused; one that merely does not exist is waited for
    // (`a_missing_interface_is_waited_for`).
    let iface = write(
        "iface.toml",
        &format!("{base}[can]\ninterfaces = [\"no/such/can7\"]\n"),
    );
    refused(
        d,
        &["run", "--config", &iface],
        &[],
        &["no/such/can7", "iface.toml", "can.interfaces"],
    );
    let none = write("none.toml", &format!("{base}[can]\ninterfaces = []\n"));
    for cmd in ["run", "check"] {
        refused(
            d,
            &[cmd, "--config", &none],
            &[],
            &["no interface given", "none.toml"],
        );
    }
    // Replay refuses the same way, before touching its journal: missing, binary, empty logs.
    let garbage = d.join("garbage.log");
    std::fs::write(&garbage, [0x93u8, 0, 0xff, 0x13, b'\n', 7, 7]).unwrap();
    refused(
        d,
        &["replay", garbage.to_str().unwrap(), "--config", &env],
        &[],
        &["garbage.log:1"],
    );
    let empty = d.join("empty.log");
    std::fs::write(&empty, "").unwrap();
    refused(
        d,
        &["replay", empty.to_str().unwrap(), "--config", &env],
        &[],
        &["empty.log", "no frames"],
    );
    let log = d.join("missing.log");
    refused(
        d,
        &["replay", log.to_str().unwrap(), "--config", &env],
        &[],
        &["missing.log"],
    );
}

/// `--log-format json`: every log line is one JSON object with a level and the event's
/// fields (a log collector on the train parses them); the default stays text.
#[test]
fn log_lines_are_json_objects_when_asked() {
    let dir = tempfile::tempdir().unwrap();
    let log = rendered(dir.path(), "simulator/scenarios/short.toml");
    let svc = service("json-logs");
    let o = replay(
        &log,
        &svc,
        &dir.path().join("j.db"),
        &["--log-format", "json"],
    )
    .env("RUST_LOG", "axlewatch=debug")
    .env("AXLEWATCH__ICEORYX2__ENABLED", "false")
    .output()
    .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert!(lines.len() > 10, "debug events expected: {err}");
    for l in &lines {
        let v: serde_json::Value =
            serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}"));
        assert!(v["level"].is_string() && v["fields"].is_object(), "{l}");
    }
    assert!(
        lines.iter().any(|l| l.contains("\"defect closed\"")),
        "the alarm logic's events are there"
    );
    assert!(!journal_ids(&dir.path().join("j.db")).is_empty());
    let o = replay(&log, &svc, &dir.path().join("k.db"), &[])
        .env("RUST_LOG", "axlewatch=debug")
        .env("AXLEWATCH__ICEORYX2__ENABLED", "false")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.lines()
            .any(|l| l.contains("defect closed") && !l.starts_with('{')),
        "{err}"
    );
}

/// `replay --model` replays with another model, and a missing one is refused naming it.
#[test]
fn replay_takes_the_model_to_use() {
    let dir = tempfile::tempdir().unwrap();
    let log = rendered(dir.path(), "simulator/scenarios/short.toml");
    let svc = service("model-flag");
    let copy = dir.path().join("other.onnx");
    std::fs::copy(repo().join("models/axlewatch-compact.onnx"), &copy).unwrap();
    let json = dir.path().join("r.json");
    let o = replay(
        &log,
        &svc,
        &dir.path().join("j.db"),
        &[
            "--model",
            copy.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
        ],
    )
    .env("AXLEWATCH__ICEORYX2__ENABLED", "false")
    .output()
    .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    common::assert_replay_records_valid(&doc, "replay --model --json");
    assert!(!doc["alarms"].as_array().unwrap().is_empty());
    let missing = dir.path().join("missing.onnx");
    let o = replay(
        &log,
        &svc,
        &dir.path().join("k.db"),
        &["--model", missing.to_str().unwrap()],
    )
    .env("AXLEWATCH__ICEORYX2__ENABLED", "false")
    .output()
    .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--model") && err.contains("missing.onnx"),
        "{err}"
    );
}

/// The JSON-lines log is an optional sink: when writing it fails (a full disk), detection
/// goes on — every alarm is journalled and published — and the command says so and exits
/// with status 3 (the work started and could not finish whole), not 2 (refused).
#[test]
fn a_failing_alarm_log_is_reported_and_detection_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let log = rendered(dir.path(), "simulator/scenarios/short.toml");
    let svc = service("full-log");
    let whole = dir.path().join("whole.db");
    assert!(replay(&log, &svc, &whole, &[]).status().unwrap().success());
    let db = dir.path().join("j.db");
    let json = dir.path().join("replay.json");
    let out = replay(
        &log,
        &svc,
        &db,
        &["--alarms", "/dev/full", "--json", json.to_str().unwrap()],
    )
    .output()
    .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert!(
        stderr.contains("cannot write the JSON-lines alarm log")
            && stderr.contains("missing from the alarm log"),
        "{stderr}"
    );
    let journal = journal_ids(&db);
    assert!(!journal.is_empty());
    assert_eq!(journal, journal_ids(&whole), "every alarm is journalled");
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let s = &doc["summary"];
    let delivered = s["alarms"].as_u64().unwrap()
        + s["alarm_revisions"].as_u64().unwrap()
        + s["vehicle_alarms"].as_u64().unwrap();
    assert_eq!(s["alarms"].as_u64().unwrap() as usize, journal.len());
    assert_eq!(s["unlogged_alarms"].as_u64().unwrap(), delivered, "{s}");
}

/// SIGTERM (systemd's stop) or SIGINT during a replay stops the reading, drains the windows
/// in flight and exits 0 with the summary of what was read — the service's stop, on a file.
#[test]
fn sigterm_during_a_replay_drains_and_exits_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let log = rendered(dir.path(), "simulator/scenarios/short.toml");
    let frames_in_log = std::fs::read_to_string(&log).unwrap().lines().count() as u64;
    let svc = service("sigterm");
    let db = dir.path().join("j.db");
    let json = dir.path().join("replay.json");
    let child = replay(
        &log,
        &svc,
        &db,
        &["--realtime", "--json", json.to_str().unwrap()],
    )
    .stdout(Stdio::null())
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    std::thread::sleep(Duration::from_secs(4));
    let st = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{:?}: {stderr}", out.status);
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let read = doc["summary"]["frames"].as_u64().unwrap();
    assert!(
        read > 0 && read < frames_in_log,
        "stopped part way: {read} of {frames_in_log} frames"
    );
    // What was drained is whole: the summary's records and the journal's.
    common::assert_replay_records_valid(&doc, "replay --json after SIGTERM");
    journal_ids(&db);
}

/// A USB-CAN adapter may appear after the service started: `run` names the missing interface
/// once, keeps running and retrying (here until `--max-s`), and does not warn on every retry.
#[test]
fn a_missing_interface_is_waited_for() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("late.toml");
    std::fs::write(
        &cfg,
        format!(
            "[model]\npath = \"{}\"\n[journal]\npath = \"j.db\"\n[iceoryx2]\nenabled = false\n\
             [can]\ninterfaces = [\"axw-late0\"]\n",
            repo().join("models/axlewatch-compact.onnx").display()
        ),
    )
    .unwrap();
    let t0 = std::time::Instant::now();
    let o = Command::new(bin("axlewatch"))
        .args(["run", "--config", cfg.to_str().unwrap(), "--max-s", "5"])
        .env("RUST_LOG", "info")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(t0.elapsed().as_secs_f64() >= 4.5, "stopped early: {err}");
    assert!(
        err.contains("\"axw-late0\" does not exist yet; waiting for it"),
        "{err}"
    );
    // Retried every ≤ 2 s for 5 s, warned of once.
    let warnings = err.matches("cannot open CAN interface").count();
    assert_eq!(warnings, 1, "{err}");
}
