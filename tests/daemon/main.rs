//! End to end through the daemon's pipeline: rendered runs replayed, alarms journalled,
//! published over iceoryx2 to the Python subscriber, a kill -9 survived, bad set-ups refused.
//!
//! Delivery and the journal here; the bus in `bus.rs`, the commands' behaviour in `cli.rs`,
//! the demo run in `demo.rs`.

#[path = "../common/mod.rs"]
mod common;

mod bus;
mod cli;
mod demo;

use common::{bin, repo, walk};

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn python() -> String {
    std::env::var("AXLEWATCH_PYTHON").unwrap_or_else(|_| "python3".into())
}

/// An iceoryx2 service name of this test alone (tests run in parallel).
fn service(test: &str) -> String {
    format!("axlewatch-test/{}/{test}", std::process::id())
}

/// The journal's track alarm ids in commit order, every record of it checked against the
/// published schema on the way.
fn journal_ids(db: &Path) -> Vec<String> {
    common::assert_journal_valid(db)
        .into_iter()
        .map(|a| a.id)
        .collect()
}

/// The alarm ids of a JSON-lines file, in order (its coverage lines left out).
fn jsonl_ids(p: &Path) -> Vec<String> {
    std::fs::read_to_string(p)
        .unwrap_or_default()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|r| r["target"] != "coverage")
        .map(|r| r["id"].as_str().unwrap().to_string())
        .collect()
}

/// Starts the Python subscriber on `svc`, appending alarms to `out`, with `extra` options;
/// returns once subscribed.
fn python_subscriber(svc: &str, out: &Path, idle_s: f64, extra: &[&str]) -> Child {
    let ready = out.with_extension("ready");
    let mut child = Command::new(python())
        .arg(repo().join("examples/subscriber.py"))
        .args(["--service", svc, "--buffer", "1024", "--max-s", "300"])
        .args(extra)
        .arg("--idle-s")
        .arg(idle_s.to_string())
        .arg("--out")
        .arg(out)
        .arg("--ready")
        .arg(&ready)
        .spawn()
        .expect("run the Python subscriber (scripts/test.sh sets AXLEWATCH_PYTHON)");
    wait_ready(&mut child, &ready);
    child
}

/// Polls `ready` every 50 ms; fails with `what` once `deadline` has passed.
fn wait_until(deadline: Instant, what: &str, mut ready: impl FnMut() -> bool) {
    while !ready() {
        assert!(Instant::now() < deadline, "{what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Waits until a Python subscriber has created its `ready` file (it is subscribed).
fn wait_ready(child: &mut Child, ready: &Path) {
    let deadline = Instant::now() + Duration::from_secs(60);
    wait_until(deadline, "subscriber never ready", || {
        if ready.exists() {
            return true;
        }
        if let Some(st) = child.try_wait().unwrap() {
            panic!(
                "the Python subscriber ({}) exited {st} before subscribing: \
                 is iceoryx2 installed for it? (scripts/test.sh sets AXLEWATCH_PYTHON)",
                python()
            );
        }
        false
    });
}

fn replay(log: &Path, svc: &str, journal: &Path, extra: &[&str]) -> Command {
    let mut c = Command::new(bin("axlewatch"));
    c.arg("replay")
        .arg(log)
        .arg("--quiet")
        .arg("--journal")
        .arg(journal)
        .args(extra)
        .current_dir(repo())
        .env("AXLEWATCH__ICEORYX2__ALARM_SERVICE", svc)
        .env(
            "AXLEWATCH__ICEORYX2__STATUS_SERVICE",
            format!("{svc}-status"),
        )
        .env(
            "AXLEWATCH__ICEORYX2__VEHICLE_SERVICE",
            format!("{svc}-vehicle"),
        );
    c
}

fn rendered(dir: &Path, scenario: &str) -> PathBuf {
    let log = dir.join("run.log");
    common::render(scenario, &log);
    log
}

#[test]
fn every_alarm_reaches_journal_log_and_python_subscriber_exactly_once() {
    let dir = tempfile::tempdir().unwrap();
    let log = rendered(dir.path(), "simulator/scenarios/short.toml");
    let svc = service("once");
    let py_out = dir.path().join("python.jsonl");
    let mut sub = python_subscriber(&svc, &py_out, 4.0, &[]);
    // The Rust example subscriber (examples/subscriber.rs, built by `cargo test`) alongside.
    let rust_example = bin("examples/subscriber");
    let rs_out = dir.path().join("rust.jsonl");
    let mut rs_sub = Command::new(&rust_example)
        .args([svc.as_str(), "1024", "4"])
        .stdout(std::fs::File::create(&rs_out).unwrap())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // It says "subscribed" on stderr once its port exists; the rest of stderr is drained.
    let (tx, rx) = std::sync::mpsc::channel();
    let err = rs_sub.stderr.take().unwrap();
    std::thread::spawn(move || {
        use std::io::BufRead;
        for line in std::io::BufReader::new(err).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let first = rx.recv_timeout(Duration::from_secs(60)).unwrap();
    assert!(first.starts_with("subscribed"), "{first}");
    let db = dir.path().join("j.db");
    let jsonl = dir.path().join("alarms.jsonl");
    let st = replay(&log, &svc, &db, &["--alarms", jsonl.to_str().unwrap()])
        .status()
        .unwrap();
    assert!(st.success());
    assert!(sub.wait().unwrap().success());
    let journal = journal_ids(&db);
    assert!(
        !journal.is_empty(),
        "the short run has defects: expected alarms"
    );
    let unique: BTreeSet<&String> = journal.iter().collect();
    assert_eq!(unique.len(), journal.len(), "duplicate ids in the journal");
    assert_eq!(jsonl_ids(&jsonl), journal, "JSON-lines log vs journal");
    assert!(common::assert_records_valid(&jsonl).contains(&"track".to_string()));
    // The subscribers got every alarm the journal holds, and nothing else.
    assert_eq!(jsonl_ids(&py_out), journal, "Python subscriber vs journal");
    assert!(rs_sub.wait().unwrap().success());
    assert_eq!(
        jsonl_ids(&rs_out),
        journal,
        "Rust example subscriber vs journal"
    );

    // Replaying the same run again adds nothing: the ids are the run's.
    let out = replay(&log, &svc, &db, &[]).output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains(&format!(
            "→ 0 alarms ({} already journalled)",
            journal.len()
        )),
        "{text}"
    );
    assert_eq!(journal_ids(&db), journal);
}

#[test]
fn kill_9_mid_run_then_restart_loses_and_duplicates_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let log = rendered(dir.path(), "simulator/scenarios/short.toml");
    let svc = service("kill9");
    // Reference: the alarms of an uninterrupted replay.
    let reference_db = dir.path().join("reference.db");
    assert!(replay(&log, &svc, &reference_db, &[])
        .status()
        .unwrap()
        .success());
    let reference = journal_ids(&reference_db);
    assert!(reference.len() >= 4, "{reference:?}");

    let py_out = dir.path().join("python.jsonl");
    let mut sub = python_subscriber(&svc, &py_out, 6.0, &[]);
    let db = dir.path().join("j.db");
    // At the recording's pace the run takes ~16 s; kill it after some alarms are out.
    let mut first = replay(&log, &svc, &db, &["--realtime"])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while jsonl_ids(&py_out).len() < 2 {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "no alarm before the kill"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    first.kill().unwrap(); // SIGKILL
    first.wait().unwrap();
    let before: Vec<String> = journal_ids(&db);
    assert!(
        before.len() < reference.len(),
        "killed too late to test anything: {} of {} alarms",
        before.len(),
        reference.len()
    );
    let st = replay(&log, &svc, &db, &[]).status().unwrap();
    assert!(st.success());
    assert!(sub.wait().unwrap().success());
    let after = journal_ids(&db);
    // Exactly the uninterrupted run's alarms, each once.
    assert_eq!(after.len(), after.iter().collect::<BTreeSet<_>>().len());
    assert_eq!(
        after.iter().collect::<BTreeSet<_>>(),
        reference.iter().collect::<BTreeSet<_>>()
    );
    // Everything published (received) is journalled.
    let received = jsonl_ids(&py_out);
    for id in &received {
        assert!(after.contains(id), "published but not journalled: {id}");
    }
    // And every journalled alarm was published at least once across the two runs.
    for id in &after {
        assert!(
            received.contains(id),
            "journalled but never published: {id}"
        );
    }
}

/// Power cuts: kill -9 at pseudo-random points of a replay writing the journal, many times;
/// after each, the journal opens and passes SQLite's integrity check, and a final complete
/// run leaves exactly the uninterrupted run's alarms, each once.
#[test]
fn repeated_kill_9_leaves_a_consistent_journal() {
    let dir = tempfile::tempdir().unwrap();
    let log = rendered(dir.path(), "simulator/scenarios/short.toml");
    let svc = service("powercut");
    let reference_db = dir.path().join("reference.db");
    assert!(replay(&log, &svc, &reference_db, &[])
        .status()
        .unwrap()
        .success());
    let reference: BTreeSet<String> = journal_ids(&reference_db).into_iter().collect();
    let db = dir.path().join("j.db");
    let mut lcg = 0x5eed_u64;
    for _ in 0..6 {
        lcg = lcg
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let delay_ms = 500 + (lcg >> 33) % 3500;
        let mut child = replay(&log, &svc, &db, &[])
            .stdout(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(delay_ms));
        let _ = child.kill();
        child.wait().unwrap();
        if db.exists() {
            let c = rusqlite::Connection::open(&db).unwrap();
            let ok: String = c
                .query_row("PRAGMA integrity_check", [], |r| r.get(0))
                .unwrap();
            assert_eq!(ok, "ok", "after a kill at {delay_ms} ms");
            let ids = journal_ids(&db);
            let unique: BTreeSet<String> = ids.iter().cloned().collect();
            assert_eq!(
                unique.len(),
                ids.len(),
                "duplicates after a kill at {delay_ms} ms"
            );
            assert!(unique.is_subset(&reference), "alarms no clean run makes");
        }
    }
    assert!(replay(&log, &svc, &db, &[]).status().unwrap().success());
    let after = journal_ids(&db);
    assert_eq!(after.len(), reference.len());
    assert_eq!(after.into_iter().collect::<BTreeSet<_>>(), reference);
}
