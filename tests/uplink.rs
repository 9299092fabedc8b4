//! The uplink to a back office's MQTT broker, against a real Mosquitto (Debian's package;
//! scripts/test.sh installs it): every journalled record arrives, oldest first, as the
//! record's schema has it, and is marked once the broker acknowledged it; a broker out of
//! reach loses nothing, and what waited goes later; a broker killed while a record is in
//! flight costs nothing but that record sent twice, under the same id.

mod common;
use common::{bin, certificates, free_port, Broker};

use rumqttc::{Client, Event, MqttOptions, Packet, QoS};
use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What a back office's subscriber to `axlewatch/v1/#` receives: (topic, payload).
type Received = Arc<Mutex<Vec<(String, serde_json::Value)>>>;

fn subscribe(port: u16) -> Received {
    let got: Received = Arc::default();
    let (client, mut connection) = Client::new(
        MqttOptions::new(format!("office-{port}"), "127.0.0.1", port),
        64,
    );
    client
        .subscribe("axlewatch/v1/#", QoS::AtLeastOnce)
        .unwrap();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let sink = got.clone();
    std::thread::spawn(move || {
        let _client = client;
        for event in connection.iter() {
            match event {
                Ok(Event::Incoming(Packet::SubAck(_))) => {
                    let _ = ready_tx.send(());
                }
                Ok(Event::Incoming(Packet::Publish(p))) => sink.lock().unwrap().push((
                    p.topic.clone(),
                    serde_json::from_slice(&p.payload).expect("a JSON payload"),
                )),
                Ok(_) => {}
                Err(_) => return,
            }
        }
    });
    ready_rx
        .recv_timeout(Duration::from_secs(20))
        .expect("the subscription acknowledged");
    got
}

/// A subscriber that stays subscribed across broker restarts: it reconnects and subscribes
/// again on every connection; `subscribed` counts the broker's acknowledgements.
fn subscribe_again_and_again(port: u16) -> (Received, Arc<AtomicUsize>) {
    let got: Received = Arc::default();
    let subscribed = Arc::new(AtomicUsize::new(0));
    let (client, mut connection) = Client::new(
        MqttOptions::new(format!("office-{port}"), "127.0.0.1", port),
        64,
    );
    let (sink, acks) = (got.clone(), subscribed.clone());
    std::thread::spawn(move || loop {
        for event in connection.iter() {
            match event {
                Ok(Event::Incoming(Packet::ConnAck(_))) => client
                    .try_subscribe("axlewatch/v1/#", QoS::AtLeastOnce)
                    .unwrap(),
                Ok(Event::Incoming(Packet::SubAck(_))) => {
                    acks.fetch_add(1, Ordering::SeqCst);
                }
                Ok(Event::Incoming(Packet::Publish(p))) => sink.lock().unwrap().push((
                    p.topic.clone(),
                    serde_json::from_slice(&p.payload).expect("a JSON payload"),
                )),
                Ok(_) => {}
                // The broker is gone: the next iteration connects again.
                Err(_) => std::thread::sleep(Duration::from_millis(100)),
            }
        }
    });
    (got, subscribed)
}

fn until(what: &str, done: impl Fn() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(30);
    while !done() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A TCP relay between the uplink and the broker that plays a link which dies at the worst
/// moment: after it has passed the `cut_after`-th PUBLISH on, it passes nothing back (the
/// broker's acknowledgement is lost), and while `open` is false it drops every connection.
struct Relay {
    port: u16,
    open: Arc<AtomicBool>,
    cut_after: Arc<AtomicUsize>,
    publishes: Arc<AtomicUsize>,
}

impl Relay {
    fn start(broker: u16, cut_after: usize) -> Relay {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let relay = Relay {
            port: listener.local_addr().unwrap().port(),
            open: Arc::new(AtomicBool::new(true)),
            cut_after: Arc::new(AtomicUsize::new(cut_after)),
            publishes: Arc::new(AtomicUsize::new(0)),
        };
        let (open, cut, publishes) = (
            relay.open.clone(),
            relay.cut_after.clone(),
            relay.publishes.clone(),
        );
        std::thread::spawn(move || {
            for client in listener.incoming() {
                let Ok(client) = client else { continue };
                if !open.load(Ordering::SeqCst) {
                    continue; // dropped: the uplink sees the connection fail
                }
                let Ok(upstream) = TcpStream::connect(("127.0.0.1", broker)) else {
                    continue;
                };
                let held = Arc::new(AtomicBool::new(false));
                // Broker to uplink: everything, until the cut.
                let (mut from, mut to, h) = (
                    upstream.try_clone().unwrap(),
                    client.try_clone().unwrap(),
                    held.clone(),
                );
                std::thread::spawn(move || {
                    let mut buf = [0u8; 4096];
                    while let Ok(n @ 1..) = from.read(&mut buf) {
                        if !h.load(Ordering::SeqCst) && to.write_all(&buf[..n]).is_err() {
                            break;
                        }
                    }
                    let _ = to.shutdown(std::net::Shutdown::Both);
                });
                // Uplink to broker, packet by packet (MQTT's fixed header: a type byte and
                // the remaining length, seven bits a byte).
                let (mut from, mut to, cut, publishes) =
                    (client, upstream, cut.clone(), publishes.clone());
                std::thread::spawn(move || {
                    let mut packet = || -> std::io::Result<Vec<u8>> {
                        let mut p = vec![0u8; 1];
                        from.read_exact(&mut p)?;
                        let (mut len, mut shift) = (0usize, 0);
                        loop {
                            let mut b = [0u8; 1];
                            from.read_exact(&mut b)?;
                            p.push(b[0]);
                            len |= usize::from(b[0] & 0x7f) << shift;
                            shift += 7;
                            if b[0] & 0x80 == 0 {
                                break;
                            }
                        }
                        let start = p.len();
                        p.resize(start + len, 0);
                        from.read_exact(&mut p[start..])?;
                        Ok(p)
                    };
                    while let Ok(p) = packet() {
                        if p[0] >> 4 == 3
                            && publishes.fetch_add(1, Ordering::SeqCst) + 1
                                == cut.load(Ordering::SeqCst)
                        {
                            // Held before it goes, so its acknowledgement cannot slip back.
                            held.store(true, Ordering::SeqCst);
                        }
                        if to.write_all(&p).is_err() {
                            break;
                        }
                    }
                    let _ = to.shutdown(std::net::Shutdown::Both);
                });
            }
        });
        relay
    }
}

fn wait_for(got: &Received, n: usize) -> Vec<(String, serde_json::Value)> {
    let deadline = Instant::now() + Duration::from_secs(20);
    while got.lock().unwrap().len() < n && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
    // Anything more would come right after.
    std::thread::sleep(Duration::from_millis(300));
    got.lock().unwrap().clone()
}

/// The journal's records as the uplink must have sent them: (target, id) in journal order.
fn journalled(db: &Path) -> Vec<(String, String)> {
    let j = axlewatch::journal::Journal::open_existing(db).unwrap();
    // Oldest first; at one time, track alarms, then vehicle alarms, then coverage, each in
    // commit order (the sort is stable).
    let mut v: Vec<(f64, u8, String, String)> = Vec::new();
    for a in j.since(f64::MIN).unwrap() {
        v.push((a.time_s, 0, "track".into(), a.id));
    }
    for a in j.vehicle_since(f64::MIN).unwrap() {
        v.push((a.time_s, 1, "vehicle".into(), a.id));
    }
    for s in j.coverage_since(f64::MIN).unwrap() {
        v.push((s.time_s, 2, "coverage".into(), s.id));
    }
    v.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    v.into_iter().map(|(_, _, t, id)| (t, id)).collect()
}

fn replay(log: &Path, db: &Path, extra: &[&str]) -> std::process::Output {
    Command::new(bin("axlewatch"))
        .arg("replay")
        .arg(log)
        .arg("--journal")
        .arg(db)
        .arg("--quiet")
        .args(extra)
        .env("AXLEWATCH__ICEORYX2__ENABLED", "false")
        .output()
        .unwrap()
}

/// A directory with the journal (`j.db`) of a replay of the short run, with no uplink.
fn journal_of_a_short_run() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("run.log");
    common::render("simulator/scenarios/short.toml", &log);
    let db = dir.path().join("j.db");
    let o = replay(&log, &db, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    (dir, db)
}

fn check_sent(got: &[(String, serde_json::Value)], db: &Path) {
    let want = journalled(db);
    assert!(want.len() > 5, "a run with alarms and coverage: {want:?}");
    let sent: Vec<(String, String)> = got
        .iter()
        .map(|(topic, p)| {
            let target = p["target"].as_str().unwrap().to_string();
            assert_eq!(topic, &format!("axlewatch/v1/T7/{target}"));
            (target, p["id"].as_str().unwrap().to_string())
        })
        .collect();
    // Each once, oldest first.
    assert_eq!(sent, want);
    let payloads: Vec<serde_json::Value> = got.iter().map(|(_, p)| p.clone()).collect();
    let targets = common::assert_json_records_valid(&payloads, "the uplink's payloads");
    assert!(targets.contains(&"track".to_string()) && targets.contains(&"coverage".to_string()));
}

#[test]
fn every_journalled_record_reaches_the_broker_once_acknowledged() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("run.log");
    common::render("simulator/scenarios/short.toml", &log);
    let port = free_port();
    let _broker = Broker::start(port);
    let got = subscribe(port);
    let url = format!("mqtt://127.0.0.1:{port}");
    let db = dir.path().join("j.db");
    let o = replay(&log, &db, &["--uplink", &url, "--train", "T7"]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let n = journalled(&db).len();
    assert!(
        out.contains(&format!(
            "uplink to {url}: {n} records acknowledged, 0 waiting"
        )),
        "{out}"
    );
    check_sent(&wait_for(&got, n), &db);
    // Acknowledged is marked: nothing goes twice.
    let o = Command::new(bin("axlewatch"))
        .args(["uplink", "--db"])
        .arg(&db)
        .args(["--url", &url, "--train", "T7"])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{out}");
    assert!(out.contains("0 records acknowledged, 0 waiting"), "{out}");
    assert_eq!(wait_for(&got, n + 1).len(), n, "nothing sent twice");
}

#[test]
fn a_broker_out_of_reach_loses_nothing_and_what_waited_goes_later() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("run.log");
    common::render("simulator/scenarios/short.toml", &log);
    let port = free_port();
    let url = format!("mqtt://127.0.0.1:{port}");
    let db = dir.path().join("j.db");
    // The link is down for the whole run: the replay still succeeds, its records wait.
    let o = replay(
        &log,
        &db,
        &["--uplink", &url, "--train", "T7", "--uplink-wait-s", "2"],
    );
    let (out, err) = (
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
    );
    assert!(o.status.success(), "{out}\n{err}");
    let n = journalled(&db).len();
    assert!(
        out.contains(&format!("0 records acknowledged, {n} waiting")),
        "{out}"
    );
    assert_eq!(
        err.matches("the records wait in the journal").count(),
        1,
        "said once per outage: {err}"
    );
    // Without a broker `axlewatch uplink` fails, naming what is left.
    let uplink = || {
        Command::new(bin("axlewatch"))
            .args(["uplink", "--wait-s", "2", "--db"])
            .arg(&db)
            .args(["--url", &url, "--train", "T7"])
            .output()
            .unwrap()
    };
    let o = uplink();
    assert_eq!(o.status.code(), Some(3), "a run that failed: the link");
    assert!(
        String::from_utf8_lossy(&o.stderr).contains(&format!("{n} records could not be sent")),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // The broker back: everything, in order.
    let _broker = Broker::start(port);
    let got = subscribe(port);
    let o = uplink();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    check_sent(&wait_for(&got, n), &db);
}

#[test]
fn bad_uplink_settings_are_refused_naming_them() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("run.log");
    std::fs::write(&log, "").unwrap();
    let tls = ["--uplink", "mqtts://office", "--train", "T7"];
    for (args, env, needles) in [
        (
            &["--uplink", "http://office:1883"][..],
            &[][..],
            &["uplink.url"][..],
        ),
        (
            &["--uplink", "mqtt://office:1883", "--train", ""][..],
            &[],
            &["uplink.train"],
        ),
        (&tls[..], &[], &["uplink.ca_file", "mqtts://office is TLS"]),
        (
            &["--uplink", "mqtt://office", "--train", "T7"][..],
            &[("CA_FILE", "ca.pem")][..],
            &["uplink.ca_file", "ca.pem", "use mqtts://"],
        ),
        (
            &tls[..],
            &[("CA_FILE", "ca.pem"), ("CERT_FILE", "train.pem")],
            &["uplink.cert_file", "train.pem", "key_file"],
        ),
    ] {
        let mut c = Command::new(bin("axlewatch"));
        c.arg("replay").arg(&log).args(args);
        for (key, value) in env {
            c.env(format!("AXLEWATCH__UPLINK__{key}"), value);
        }
        let o = c.output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        for needle in needles {
            assert!(err.contains(needle), "{needle}: {err}");
        }
    }
}

/// The daemon forwards as it goes: records waiting in its journal (here from an earlier
/// replay while the link was down) reach a broker that comes up while it runs — it keeps
/// trying every `retry_s`, says when the link is back, and stops with the run.
#[test]
fn the_daemon_sends_what_waits_once_the_broker_can_be_reached() {
    let (dir, db) = journal_of_a_short_run();
    let port = free_port();
    let cfg = dir.path().join("train.toml");
    std::fs::write(
        &cfg,
        format!(
            "[model]\npath = \"{}\"\n[journal]\npath = \"j.db\"\n[iceoryx2]\nenabled = false\n\
             [can]\ninterfaces = [\"axw-up0\"]\n\
             [uplink]\nurl = \"mqtt://127.0.0.1:{port}\"\ntrain = \"T7\"\nretry_s = 3.0\n",
            common::repo()
                .join("models/axlewatch-compact.onnx")
                .display()
        ),
    )
    .unwrap();
    let daemon = Command::new(bin("axlewatch"))
        .args(["run", "--config", cfg.to_str().unwrap(), "--max-s", "12"])
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Its first try fails at once; the next comes 3 s later, once the broker is up and the
    // back office has subscribed.
    std::thread::sleep(Duration::from_secs(1));
    let _broker = Broker::start(port);
    let got = subscribe(port);
    let n = journalled(&db).len();
    let out = daemon.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    check_sent(&wait_for(&got, n), &db);
    assert!(err.contains("uplink connected again after"), "{err}");
    // Stopped with nothing left waiting (its last pass found everything acknowledged).
    assert!(
        err.lines()
            .any(|l| l.contains("uplink stopped") && l.contains("waiting=0")),
        "{err}"
    );
}

/// The worst moment for the link: the broker has a record (the back office has it too) but
/// its acknowledgement never reaches the train, and then the broker is killed (-9) and
/// restarted. The record stays waiting in the journal and goes again under the same id, so
/// the back office receives it twice, byte for byte the same, and counts it once; every
/// other record goes once, in order; the journal ends with nothing waiting.
#[test]
fn a_broker_killed_with_a_record_in_flight_loses_nothing_and_repeats_only_that_record() {
    let (_dir, db) = journal_of_a_short_run();
    let n = journalled(&db).len();
    let port = free_port();
    let mut broker = Broker::start(port);
    let (got, subscribed) = subscribe_again_and_again(port);
    until("the subscription", || {
        subscribed.load(Ordering::SeqCst) >= 1
    });
    let relay = Relay::start(port, 4);
    let uplink = Command::new(bin("axlewatch"))
        .args(["uplink", "--wait-s", "60", "--db"])
        .arg(&db)
        .args(["--url", &format!("mqtt://127.0.0.1:{}", relay.port)])
        .args(["--train", "T7"])
        .env("AXLEWATCH__UPLINK__RETRY_S", "0.2")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The fourth record reached the back office; its acknowledgement is held back.
    until("the fourth record at the back office", || {
        got.lock().unwrap().len() >= 4
    });
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(
        got.lock().unwrap().len(),
        4,
        "nothing after an unacknowledged record"
    );
    relay.open.store(false, Ordering::SeqCst);
    drop(broker); // kill -9
    broker = Broker::start(port);
    until("the subscription again", || {
        subscribed.load(Ordering::SeqCst) >= 2
    });
    relay.cut_after.store(usize::MAX, Ordering::SeqCst);
    relay.open.store(true, Ordering::SeqCst);
    let out = uplink.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains(&format!("{n} records acknowledged, 0 waiting"))
            && stdout.contains("failed connections"),
        "{stdout}"
    );
    let all = wait_for(&got, n + 1);
    assert_eq!(all.len(), n + 1, "the one in flight twice, the others once");
    assert_eq!(all[3], all[4], "the record in flight again, the same bytes");
    let mut once = all.clone();
    once.remove(4);
    check_sent(&once, &db);
    drop(broker);
}

/// Over TLS to a broker that asks for a client certificate: with the train's certificate
/// every record goes; without it, or trusting another authority than the broker's, the
/// connection is refused and everything keeps waiting; a missing file is named at once.
#[test]
fn over_tls_a_broker_takes_the_records_of_a_train_with_its_certificate_only() {
    let (dir, db) = journal_of_a_short_run();
    let d = dir.path();
    certificates(
        d,
        "office-ca",
        &[
            ("broker", "/CN=localhost", "DNS:localhost,IP:127.0.0.1"),
            ("train", "/CN=T7", ""),
        ],
    );
    certificates(d, "other-ca", &[]);
    let n = journalled(&db).len();
    let (port, office) = (free_port(), free_port());
    // The back office's own subscriber comes in over plain MQTT, on the second listener.
    let _broker = Broker::start_tls(port, office, d, "office-ca");
    let p = |f: &str| d.join(f).display().to_string();
    let got = subscribe(office);
    let uplink = |tls: &[(&str, String)]| {
        let mut c = Command::new(bin("axlewatch"));
        c.args(["uplink", "--wait-s", "3", "--db"])
            .arg(&db)
            .args([
                "--url",
                &format!("mqtts://localhost:{port}"),
                "--train",
                "T7",
            ])
            .env("AXLEWATCH__UPLINK__RETRY_S", "0.5");
        for (key, value) in tls {
            c.env(format!("AXLEWATCH__UPLINK__{key}"), value);
        }
        c.output().unwrap()
    };
    let ca = ("CA_FILE", p("office-ca.pem"));
    let cert = ("CERT_FILE", p("train.pem"));
    let key = ("KEY_FILE", p("train.key"));
    for (tls, why) in [
        (vec![ca.clone()], "no client certificate"),
        (
            vec![("CA_FILE", p("other-ca.pem")), cert.clone(), key.clone()],
            "another authority",
        ),
    ] {
        let o = uplink(&tls);
        assert_eq!(o.status.code(), Some(3), "{why}: {o:?}");
        assert!(
            String::from_utf8_lossy(&o.stdout)
                .contains(&format!("0 records acknowledged, {n} waiting")),
            "{why}: {o:?}"
        );
    }
    let o = uplink(&[ca.clone(), cert.clone(), ("KEY_FILE", p("nothing.key"))]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("uplink.key_file") && err.contains("nothing.key"),
        "{err}"
    );
    let o = uplink(&[ca, cert, key]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        out.contains(&format!("{n} records acknowledged, 0 waiting")),
        "{out}"
    );
    check_sent(&wait_for(&got, n), &db);
}
