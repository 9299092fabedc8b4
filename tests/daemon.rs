//! End to end through the daemon's pipeline: rendered runs replayed, alarms journalled,
//! published over iceoryx2 to the Python subscriber, a kill -9 survived, bad set-ups refused.

mod common;
use common::{bin, repo, walk};

use axlewatch::journal::Journal;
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

fn journal_ids(db: &Path) -> Vec<String> {
    Journal::open_existing(db)
        .unwrap()
        .since(f64::MIN)
        .unwrap()
        .into_iter()
        .map(|a| a.id)
        .collect()
}

fn jsonl_ids(p: &Path) -> Vec<String> {
    std::fs::read_to_string(p)
        .unwrap_or_default()
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["id"]
                .as_str()
                .unwrap()
                .to_string()
        })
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

/// The states ("alive", "dead") of the iceoryx2 nodes called `name`.
fn node_states(name: &str) -> Vec<&'static str> {
    use iceoryx2::node::NodeView;
    use iceoryx2::prelude::*;
    let mut v = Vec::new();
    let named = |d: &Option<iceoryx2::node::NodeDetails>| {
        d.as_ref().is_some_and(|d| d.name().as_str() == name)
    };
    Node::<ipc::Service>::list(Config::global_config(), |state| {
        match &state {
            NodeState::Alive(n) if named(n.details()) => v.push("alive"),
            NodeState::Dead(n) if named(n.details()) => v.push("dead"),
            _ => {}
        }
        CallbackProgression::Continue
    })
    .unwrap();
    v
}

#[test]
fn stale_iceoryx2_resources_of_a_killed_daemon_are_removed_at_start() {
    let dir = tempfile::tempdir().unwrap();
    let log = rendered(dir.path(), "simulator/scenarios/short.toml");
    let svc = service("stale");
    let node = format!("axlewatch-{svc}");
    let db = dir.path().join("j.db");
    let mut first = replay(&log, &svc, &db, &["--realtime"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    wait_until(deadline, "the daemon's node never appeared", || {
        node_states(&node) == ["alive"]
    });
    first.kill().unwrap(); // SIGKILL: no chance to clean up
    first.wait().unwrap();
    assert_eq!(
        node_states(&node),
        ["dead"],
        "kill -9 left no stale node to test with"
    );
    let o = replay(&log, &svc, &db, &[]).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("removed the stale iceoryx2 resources of dead nodes"),
        "{err}"
    );
    // The dead node is gone, and the restarted daemon removed its own node on exit.
    assert!(node_states(&node).is_empty(), "{:?}", node_states(&node));
}

/// States of every node under `root_path`: alive, dead or other.
fn node_states_under(root_path: &Path) -> Vec<&'static str> {
    use iceoryx2::prelude::*;
    let mut config = Config::global_config().clone();
    config.global.set_root_path(
        &iceoryx2::prelude::Path::new(root_path.to_str().unwrap().as_bytes()).unwrap(),
    );
    let mut v = Vec::new();
    Node::<ipc::Service>::list(&config, |state| {
        v.push(match state {
            NodeState::Alive(_) => "alive",
            NodeState::Dead(_) => "dead",
            _ => "other",
        });
        CallbackProgression::Continue
    })
    .unwrap();
    v
}

/// Every path under `dir`, for failure messages.
fn paths_under(dir: &Path) -> Vec<String> {
    let mut v = Vec::new();
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        v.push(e.path().display().to_string());
        if e.path().is_dir() {
            v.extend(paths_under(&e.path()));
        }
    }
    v
}

#[test]
fn a_dead_node_tagging_a_removed_service_is_removed_at_start() {
    // What a node killed during a clean-up leaves (found on this machine after many killed
    // tests): a dead node still tagging services that are gone. iceoryx2 alone fails to remove
    // it at every start.
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("iox2");
    std::fs::create_dir_all(&root).unwrap();
    let log = rendered(dir.path(), "simulator/scenarios/short.toml");
    let svc = service("orphan");
    let db = dir.path().join("j.db");
    let with_root = |c: &mut Command| {
        c.env(
            "AXLEWATCH__ICEORYX2__ROOT_PATH",
            format!("{}/", root.display()),
        );
    };
    let mut cmd = replay(&log, &svc, &db, &["--realtime"]);
    with_root(&mut cmd);
    let mut first = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    wait_until(deadline, "the daemon's node never appeared", || {
        node_states_under(&root) == ["alive"]
    });
    // Its services must exist before it is killed, or there is nothing to orphan.
    let services = root.join("services");
    wait_until(deadline, "no services appeared", || {
        std::fs::read_dir(&services).map_or(0, |d| d.count()) >= 2
    });
    std::thread::sleep(Duration::from_millis(500));
    first.kill().unwrap();
    first.wait().unwrap();
    assert_eq!(node_states_under(&root), ["dead"]);
    // The state found: the node's details and its services removed, its tags left.
    std::fs::remove_dir_all(&services).unwrap();
    std::fs::create_dir_all(&services).unwrap();
    let mut tags = 0;
    for node_dir in std::fs::read_dir(root.join("nodes")).unwrap().flatten() {
        if !node_dir.path().is_dir() {
            continue;
        }
        for f in std::fs::read_dir(node_dir.path()).unwrap().flatten() {
            let name = f.file_name().to_string_lossy().into_owned();
            if name.ends_with(".details") {
                std::fs::remove_file(f.path()).unwrap();
            }
            tags += usize::from(name.ends_with(".service_tag"));
        }
    }
    assert!(tags >= 1, "the killed node tagged no service");
    let mut cmd = replay(&log, &svc, &db, &[]);
    with_root(&mut cmd);
    let o = cmd.output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        !err.contains('\x1b'),
        "no colour codes in a log that is not a terminal: {err:?}"
    );
    assert!(
        err.contains("removed the stale iceoryx2 resources of dead nodes")
            && err.contains("failed=0"),
        "{err}"
    );
    let left: Vec<_> = paths_under(&root.join("nodes"));
    assert!(
        node_states_under(&root).is_empty(),
        "{:?}: {left:?}\n{err}",
        node_states_under(&root)
    );
}

/// Names of the iceoryx2 services under `root_path` ("": the default root).
fn services_under(root_path: &str) -> Vec<String> {
    use iceoryx2::prelude::*;
    let mut config = Config::global_config().clone();
    if !root_path.is_empty() {
        config
            .global
            .set_root_path(&Path::new(root_path.as_bytes()).unwrap());
    }
    let mut v = Vec::new();
    ipc::Service::list(&config, |s| {
        v.push(s.static_details.name().as_str().to_string());
        CallbackProgression::Continue
    })
    .unwrap();
    v
}

#[test]
fn a_custom_iceoryx2_root_path_is_where_daemon_and_subscriber_meet() {
    // How the systemd unit runs it (PrivateTmp=yes, root path under /run/axlewatch).
    let dir = tempfile::tempdir().unwrap();
    let log = rendered(dir.path(), "simulator/scenarios/short.toml");
    let svc = service("root");
    let root = format!("{}/iox/", dir.path().display());
    let py_out = dir.path().join("python.jsonl");
    let mut sub = python_subscriber(&svc, &py_out, 6.0, &["--root-path", &root]);
    let db = dir.path().join("j.db");
    let o = replay(&log, &svc, &db, &[])
        .env("AXLEWATCH__ICEORYX2__ROOT_PATH", &root)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The subscriber still holds the service: it is listed under the custom root only.
    assert!(
        services_under(&root).contains(&svc),
        "{:?}",
        services_under(&root)
    );
    assert!(
        !services_under("").contains(&svc),
        "also under the default root"
    );
    assert!(sub.wait().unwrap().success());
    let journal = journal_ids(&db);
    assert!(!journal.is_empty());
    assert_eq!(jsonl_ids(&py_out), journal, "subscriber vs journal");
}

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
fn bad_config_missing_or_mismatched_model_and_unknown_interface_are_refused() {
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
    let iface = write(
        "iface.toml",
        &format!("{base}[can]\ninterfaces = [\"nosuchcan7\"]\n"),
    );
    refused(
        d,
        &["run", "--config", &iface],
        &[],
        &["nosuchcan7", "iface.toml"],
    );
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

#[test]
fn the_demo_runs_the_whole_chain() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let svc = service("demo");
    let o = Command::new(bin("axlewatch"))
        .args(["demo", "--out", out.to_str().unwrap()])
        .current_dir(repo())
        .env("AXLEWATCH__ICEORYX2__ALARM_SERVICE", &svc)
        .env(
            "AXLEWATCH__ICEORYX2__STATUS_SERVICE",
            format!("{svc}-status"),
        )
        .env(
            "AXLEWATCH__ICEORYX2__VEHICLE_SERVICE",
            format!("{svc}-vehicle"),
        )
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let n = journal_ids(&out.join("alarms.db")).len();
    assert!(n > 0);
    assert!(
        text.contains(&format!(
            "{n} alarms journalled, {n} received over iceoryx2"
        )),
        "{text}"
    );
    assert!(
        text.contains("recall") && text.contains("localisation p95"),
        "{text}"
    );
    let geo: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("alarms.geojson")).unwrap())
            .unwrap();
    assert_eq!(geo["features"].as_array().unwrap().len(), n);
    let png = std::fs::read(out.join("strip.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.truth.json")).unwrap())
            .unwrap();
    let defects = truth["defects"].as_array().unwrap();
    assert!(defects.len() >= 12);
    let states: BTreeSet<u64> = defects.iter().map(|d| d["tss"].as_u64().unwrap()).collect();
    assert_eq!(
        states,
        (2..=10).collect(),
        "every defect state in the demo run"
    );
}

/// A smoke test of the whole chain on the demo run, which the model and the alarm settings
/// were chosen on (so it grades nothing: the held-out figures are tests/routes.rs' and
/// docs/results.md's): alarms placed on the track where their defects are, most defects found.
#[test]
fn the_demo_replays_to_alarms_on_its_defects() {
    let dir = tempfile::tempdir().unwrap();
    let log = rendered(dir.path(), "simulator/scenarios/demo.toml");
    let svc = service("targets");
    let json = dir.path().join("replay.json");
    // With the track map render wrote beside the log: alarms placed on the track.
    let map = dir.path().join("run.route.geojson");
    let st = replay(
        &log,
        &svc,
        &dir.path().join("j.db"),
        &[
            "--json",
            json.to_str().unwrap(),
            "--route",
            map.to_str().unwrap(),
            "--route-start",
            "0",
        ],
    )
    .status()
    .unwrap();
    assert!(st.success());
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    // Geo-tags: each alarm's lat/lon against the true position of the nearest point of its
    // defect (the rendered trajectory, interpolated by chainage). On the map only the
    // along-track error remains; on the GNSS fixes alone it would be metres.
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("run.truth.json")).unwrap())
            .unwrap();
    let traj: Vec<[f64; 3]> = truth["trajectory"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            [
                p[1].as_f64().unwrap(),
                p[2].as_f64().unwrap(),
                p[3].as_f64().unwrap(),
            ]
        })
        .collect();
    let true_at = |c: f64| {
        let k = traj.partition_point(|p| p[0] <= c).clamp(1, traj.len() - 1);
        let (a, b) = (traj[k - 1], traj[k]);
        let w = (c - a[0]) / (b[0] - a[0]).max(1e-9);
        (a[1] + w * (b[1] - a[1]), a[2] + w * (b[2] - a[2]))
    };
    let mut geo_err = Vec::new();
    for a in doc["alarms"].as_array().unwrap() {
        let c = a["chainage_m"].as_f64().unwrap();
        let rail = a["rail"].as_str().unwrap();
        let Some((nearest, along)) = truth["defects"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|d| d["rail"] == "both" || d["rail"] == rail)
            .map(|d| {
                let p = c.clamp(d["start_m"].as_f64().unwrap(), d["end_m"].as_f64().unwrap());
                (p, (c - p).abs())
            })
            .min_by(|x, y| x.1.total_cmp(&y.1))
            .filter(|(_, along)| *along < 2.0)
        else {
            continue; // a false alarm
        };
        let (lat, lon) = true_at(nearest);
        let (mlat, mlon) = axlewatch::route::metres_per_degree(lat);
        let e = ((a["lat"].as_f64().unwrap() - lat) * mlat)
            .hypot((a["lon"].as_f64().unwrap() - lon) * mlon);
        assert!(
            e <= along + 0.1,
            "alarm at {c:.2} m: {e:.2} m from its defect, {along:.2} m along"
        );
        geo_err.push(e);
    }
    geo_err.sort_by(f64::total_cmp);
    let geo_p95 = geo_err[((geo_err.len() as f64 * 0.95) as usize).min(geo_err.len() - 1)];
    assert!(
        geo_err.len() >= 10 && geo_p95 <= 1.0,
        "geo-tag error p95 {geo_p95:.2} m over {} alarms",
        geo_err.len()
    );
    let s = &doc["score"];
    let (recall, fa, loc) = (
        s["recall"].as_f64().unwrap(),
        s["false_alarms_per_km"].as_f64().unwrap(),
        s["localisation_p95_m"].as_f64().unwrap(),
    );
    assert!(
        recall >= 0.8 && fa <= 2.0 && loc <= 1.0,
        "recall {recall:.3}, false alarms {fa:.2}/km, localisation p95 {loc:.2} m"
    );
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

#[test]
fn status_is_published_with_the_runs_counts() {
    let dir = tempfile::tempdir().unwrap();
    let log = rendered(dir.path(), "simulator/scenarios/short.toml");
    let svc = service("status");
    let ready = dir.path().join("status.ready");
    let out = dir.path().join("status.jsonl");
    let mut sub = Command::new(python())
        .arg(repo().join("tests/status_check.py"))
        .arg(format!("{svc}-status"))
        .arg("--ready")
        .arg(&ready)
        .arg("--out")
        .arg(&out)
        .args(["--max-s", "20"])
        .spawn()
        .unwrap();
    wait_ready(&mut sub, &ready);
    let st = replay(&log, &svc, &dir.path().join("j.db"), &["--realtime"])
        .env("AXLEWATCH__ICEORYX2__STATUS_PERIOD_S", "0.5")
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
    let _ = sub.kill();
    sub.wait().unwrap();
    let samples: Vec<serde_json::Value> = std::fs::read_to_string(&out)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    // A ~16 s run at the recording's pace, a sample every 0.5 s.
    assert!(samples.len() >= 10, "{} status samples", samples.len());
    let last = samples.last().unwrap();
    assert!(last["frames"].as_u64().unwrap() > 40_000, "{last}");
    assert!(last["windows"].as_u64().unwrap() > 500, "{last}");
    assert!(last["alarms"].as_u64().unwrap() > 0, "{last}");
    assert!(
        samples
            .iter()
            .any(|s| s["healthy"] == 1 && s["frames_per_s"].as_f64().unwrap() > 1000.0),
        "no healthy sample with the frame rate of a running train"
    );
    assert!(samples.iter().any(|s| s["position_valid"] == 1));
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
}
