//! The iceoryx2 side: stale resources of killed processes removed, a custom root path, the
//! status service.

use super::*;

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
    assert!(!journal_ids(&db).is_empty());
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
    assert!(!journal_ids(&db).is_empty());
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
fn status_is_published_with_the_runs_counts() {
    let dir = tempfile::tempdir().unwrap();
    let rendered_log = rendered(dir.path(), "simulator/scenarios/short.toml");
    // Accelerometer channel 2 silent from 4 s for 3 s: the status names it while it is.
    let log = dir.path().join("silent.log");
    let st = Command::new(bin("axlewatch-sim"))
        .arg("faults")
        .arg(&rendered_log)
        .arg("--out")
        .arg(&log)
        .args(["--silent", "2:4:3"])
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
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
    assert!(!journal_ids(&dir.path().join("j.db")).is_empty());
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
    // Every channel of the car heard; channel 2 (bit 2) silent for a while and unhealthy
    // then, and no other channel ever; none silent at the end.
    assert_eq!(last["channels_heard"], 0xff, "{last}");
    assert_eq!(last["channels_silent"], 0, "{last}");
    assert!(
        samples
            .iter()
            .any(|s| s["channels_silent"] == 0b100 && s["healthy"] == 0),
        "{samples:?}"
    );
    assert!(
        samples
            .iter()
            .all(|s| s["channels_silent"] == 0 || s["channels_silent"] == 0b100),
        "{samples:?}"
    );
}
