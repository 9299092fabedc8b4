//! The back office with the real parts: trains' replays publish through a Mosquitto broker
//! (`--uplink`) to `axlewatch office serve`, which keeps the records in SQLite, or in a
//! PostgreSQL server started here, and merges the passes over one track into its defects. Passes of one simulated track (its own seed) by two
//! trains, out and back, months apart: every defect confirmed where it is, with its class; a
//! pass sent twice counts once; a false alarm of one pass is never confirmed, and is cleared
//! by the clean passes after it; the office killed with `kill -9` loses nothing (the broker
//! keeps its messages for its persistent session; what it had not acknowledged comes again);
//! nor does a run cut off from the broker, or the broker killed -9 and started again.

mod common;
use common::{bin, certificates, free_port, Broker, Postgres};

use rumqttc::{Client, Event, MqttOptions, Packet, QoS};
use std::io::{BufRead, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The track: 400 m of line "L1", track "1", with a squat that grows, a joint squat and a
/// weld — sites the detector finds and names on single passes (this tests the back office;
/// a plain rail joint, often called a weld by the model, would test the model instead:
/// docs/results.md).
const TRACK: &str = "[track]\nlength_m = 400.0\nseed = 21\nirregularity = \"good\"\n\
    surveyed = \"2027-01-01\"\nheading_deg = 60.0\n\
    [track.location]\nline = \"L1\"\ntrack = \"1\"\n\
    [[defect]]\nkind = \"squat\"\nat_m = 100.0\nrail = \"left\"\nlength_mm = 50.0\ndepth_mm = 0.25\n\
    [[growth]]\nat_m = 100.0\nrail = \"left\"\ndepth_mm_per_month = 0.05\n\
    [[defect]]\nkind = \"joint_squat\"\nat_m = 220.0\nrail = \"right\"\n\
    [[defect]]\nkind = \"weld\"\nat_m = 320.0\nrail = \"left\"\nlength_mm = 500.0\nheight_mm = 1.2\n";

/// Where the track's defects are on its map (route chainage, rail, class).
const SITES: [(f64, &str, u64); 3] = [(100.0, "left", 2), (220.0, "right", 5), (320.0, "left", 6)];

/// A pass: (name, run seed, date, direction, payload, speed m/s).
const PASSES: [(&str, u64, &str, &str, &str, f64); 3] = [
    ("p1", 31, "2027-01-10T08:00:00Z", "increasing", "aw0", 15.0),
    ("p2", 32, "2027-03-10T09:00:00Z", "decreasing", "aw3", 19.0),
    ("p3", 33, "2027-05-10T10:00:00Z", "increasing", "aw2", 17.0),
];

/// Renders the passes over one track file; returns each pass's log.
fn render_passes(d: &Path) -> Vec<PathBuf> {
    std::fs::write(d.join("line.toml"), TRACK).unwrap();
    PASSES
        .iter()
        .map(|(name, seed, date, direction, payload, mps)| {
            let scenario = d.join(format!("{name}.toml"));
            std::fs::write(
                &scenario,
                format!(
                    "track_file = \"line.toml\"\nseed = {seed}\ndate = \"{date}\"\n\
                     direction = \"{direction}\"\n[vehicle]\npreset = \"metro-b\"\npayload = \"{payload}\"\n\
                     [[speed]]\nat_m = 0.0\nmps = {mps}\n"
                ),
            )
            .unwrap();
            let log = d.join(format!("{name}.log"));
            let o = Command::new(bin("axlewatch-sim"))
                .args(["render", "--quiet", "--out"])
                .arg(&log)
                .arg(&scenario)
                .output()
                .unwrap();
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            log
        })
        .collect()
}

/// `axlewatch replay` of `log` on its own journal, sending it to `url` as train `train`.
fn replay(log: &Path, journal: &Path, url: &str, train: &str) -> Command {
    let mut c = Command::new(bin("axlewatch"));
    c.arg("replay")
        .arg(log)
        .arg("--route")
        .arg(log.with_extension("route.geojson"))
        .args(["--route-start", "gnss", "--quiet", "--journal"])
        .arg(journal)
        .args(["--uplink", url, "--train", train])
        .env("AXLEWATCH__ICEORYX2__ENABLED", "false")
        .env("AXLEWATCH__UPLINK__RETRY_S", "0.3");
    c
}

/// Replays `log` on its own journal, sending it to the broker as train `train`.
fn replay_to(log: &Path, journal: &Path, port: u16, train: &str) {
    let o = replay(log, journal, &format!("mqtt://127.0.0.1:{port}"), train)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "replay {}: {}",
        log.display(),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Records a journal holds (each once, whatever its revisions).
fn records_in(journal: &Path) -> u64 {
    let c = rusqlite::Connection::open(journal).unwrap();
    ["alarms", "vehicle_alarms", "coverage"]
        .iter()
        .map(|t| {
            c.query_row(&format!("SELECT count(*) FROM {t}"), [], |r| {
                r.get::<_, i64>(0)
            })
            .unwrap() as u64
        })
        .sum()
}

/// `axlewatch office serve` with its configuration written in `dir` (more `[office]` lines
/// after the test's).
fn serve(dir: &Path, broker: &str, http: u16, database: &str, more: &str) -> Command {
    let conf = dir.join("office.toml");
    std::fs::write(
        &conf,
        format!(
            "[office]\nbroker = \"{broker}\"\ndatabase = \"{database}\"\n\
             http = \"127.0.0.1:{http}\"\nclient_id = \"office-under-test\"\nretry_s = 0.3\n\
             clear_after_passes = 2\n{more}"
        ),
    )
    .unwrap();
    let mut c = Command::new(bin("axlewatch"));
    c.args(["office", "serve", "--config"])
        .arg(&conf)
        .stdout(Stdio::null());
    c
}

/// `axlewatch office serve` with its configuration in `dir`, stopped (SIGKILL) when dropped.
struct Office {
    child: Child,
    http: u16,
}

impl Office {
    /// With its records in `database` (a URL), subscribed.
    fn start(dir: &Path, broker: u16, http: u16, database: &str) -> Office {
        let o = Office::start_with(
            dir,
            &format!("mqtt://127.0.0.1:{broker}"),
            http,
            database,
            "",
        );
        until("the office's subscription", || {
            o.status()["ingest"]["connected"] == true
        });
        // The subscription is sent after the connection: give the broker a moment to take it.
        std::thread::sleep(Duration::from_millis(500));
        o
    }

    /// With more `[office]` lines, serving over HTTP (connected to the broker or not).
    fn start_with(dir: &Path, broker: &str, http: u16, database: &str, more: &str) -> Office {
        let child = serve(dir, broker, http, database, more)
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let o = Office { child, http };
        until("the office's HTTP", || o.get("/status").is_some());
        o
    }

    /// The body of a GET, or `None` while nothing answers.
    fn get(&self, path: &str) -> Option<String> {
        let mut s = TcpStream::connect(("127.0.0.1", self.http)).ok()?;
        s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
        write!(s, "GET {path} HTTP/1.0\r\nHost: localhost\r\n\r\n").ok()?;
        let mut r = String::new();
        s.read_to_string(&mut r).ok()?;
        let (head, body) = r.split_once("\r\n\r\n")?;
        assert!(
            head.starts_with("HTTP/1.") && head.contains(" 200 "),
            "{path}: {head}"
        );
        Some(body.to_string())
    }

    fn status(&self) -> serde_json::Value {
        serde_json::from_str(&self.get("/status").unwrap()).unwrap()
    }

    fn kill(mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for Office {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Publishes `payload` on `topic` at QoS 1 and waits for the broker's acknowledgement.
fn publish(port: u16, topic: &str, payload: Vec<u8>) {
    let (client, mut conn) = Client::new(
        MqttOptions::new(format!("test-{}", std::process::id()), "127.0.0.1", port),
        10,
    );
    client
        .publish(topic, QoS::AtLeastOnce, false, payload)
        .unwrap();
    for e in conn.iter() {
        if let Event::Incoming(Packet::PubAck(_)) = e.unwrap() {
            return;
        }
    }
}

/// A false alarm on pass 1 of train A where the track has no defect: its squat alarm moved
/// to 160 m (the id keeps the run's, so it belongs to that pass).
fn false_alarm_of(journal: &Path) -> Vec<u8> {
    let c = rusqlite::Connection::open(journal).unwrap();
    let record: String = c
        .query_row("SELECT record FROM alarms WHERE tss = 2", [], |r| r.get(0))
        .unwrap();
    let mut a: serde_json::Value = serde_json::from_str(&record).unwrap();
    let source = a["id"]
        .as_str()
        .unwrap()
        .split(':')
        .next()
        .unwrap()
        .to_string();
    a["id"] = format!("{source}:L:160.000:{}", a["time_s"]).into();
    a["route_chainage_m"] = 160.0.into();
    a["route_rail"] = "left".into();
    // The journal keeps the alarm; the uplink sends it as a record.
    a["target"] = "track".into();
    serde_json::to_vec(&a).unwrap()
}

fn until(what: &str, done: impl Fn() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(60);
    while !done() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Every stored record once: the database's rows number the journals' records.
fn stored(o: &Office) -> u64 {
    let d = &o.status()["database"];
    ["track_alarms", "vehicle_alarms", "coverage"]
        .iter()
        .map(|k| d[*k].as_u64().unwrap())
        .sum()
}

#[test]
fn passes_of_two_trains_over_one_track_confirm_its_defects_and_nothing_is_lost_or_counted_twice() {
    passes_of_two_trains_over_one_track("sqlite://office.db");
}

/// The same with the records in PostgreSQL.
#[test]
fn the_same_passes_kept_in_postgresql_make_the_same_defects() {
    let pg = Postgres::start();
    passes_of_two_trains_over_one_track(&pg.create("office"));
    // Kept there, not in a file beside the configuration.
    let mut c = postgres::Client::connect(&pg.url("office"), postgres::NoTls).unwrap();
    for table in ["track_alarms", "coverage", "rejected"] {
        let n: i64 = c
            .query_one(&format!("SELECT count(*) FROM {table}"), &[])
            .unwrap()
            .get(0);
        assert!(n > 0, "{table}: no rows in PostgreSQL");
    }
}

fn passes_of_two_trains_over_one_track(database: &str) {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let logs = render_passes(d);
    let port = free_port();
    let _broker = Broker::start(port);
    let http = free_port();
    let office = Office::start(d, port, http, database);

    // Pass 1 by train A.
    replay_to(&logs[0], &d.join("a1.db"), port, "A");
    let mut want = records_in(&d.join("a1.db"));
    until("pass 1 at the office", || stored(&office) == want);
    // A false alarm of that pass, and a message that is no record.
    publish(
        port,
        "axlewatch/v1/A/track",
        false_alarm_of(&d.join("a1.db")),
    );
    publish(
        port,
        "axlewatch/v1/A/track",
        b"{\"target\": \"track\"}".to_vec(),
    );
    want += 1;
    until("the false alarm at the office", || stored(&office) == want);
    assert_eq!(office.status()["database"]["rejected"], 1);

    // The office dies (-9); pass 2 by train B goes to the broker meanwhile and is held there
    // for the office's session; the restarted office takes it.
    office.kill();
    replay_to(&logs[1], &d.join("b2.db"), port, "B");
    want += records_in(&d.join("b2.db"));
    let office = Office::start(d, port, http, database);
    until("pass 2 at the office after its restart", || {
        stored(&office) == want
    });

    // Pass 3 by train A; then pass 1 sent again from a fresh journal (the same log gives
    // the same ids): every message a duplicate, nothing added.
    replay_to(&logs[2], &d.join("a3.db"), port, "A");
    want += records_in(&d.join("a3.db"));
    until("pass 3 at the office", || stored(&office) == want);
    let before = office.status()["ingest"]["duplicates"].as_u64().unwrap();
    replay_to(&logs[0], &d.join("a1-again.db"), port, "A");
    let again = records_in(&d.join("a1-again.db"));
    until("pass 1 again at the office", || {
        office.status()["ingest"]["duplicates"].as_u64().unwrap() >= before + again
    });
    assert_eq!(stored(&office), want, "a pass sent twice is stored once");

    // What the office serves is what `office defects` reads from its database (with the
    // same settings).
    let served: serde_json::Value =
        serde_json::from_str(&office.get("/defects.json").unwrap()).unwrap();
    let o = Command::new(bin("axlewatch"))
        .args(["office", "defects", "--format", "json", "--config"])
        .arg(d.join("office.toml"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let read: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(served, read);
    let defects = read.as_array().unwrap();
    assert_every_site_confirmed(defects);

    // The false alarm: seen once, then not on the two passes that inspected its place.
    let fa: Vec<&serde_json::Value> = defects
        .iter()
        .filter(|x| {
            x["rail"] == "left" && (x["route_chainage_m"].as_f64().unwrap() - 160.0).abs() < 0.01
        })
        .collect();
    assert_eq!(fa.len(), 1, "{defects:#?}");
    assert_eq!(
        (
            fa[0]["state"].as_str(),
            fa[0]["passes_seen"].as_u64(),
            fa[0]["passes_covered"].as_u64()
        ),
        (Some("cleared"), Some(1), Some(3)),
        "{:#}",
        fa[0]
    );
    // Nothing confirmed where the track has no defect.
    for x in defects.iter().filter(|x| x["state"] == "confirmed") {
        let m = x["route_chainage_m"].as_f64().unwrap();
        assert!(
            SITES.iter().any(|(at, rail, _)| x["rail"] == *rail
                && (m - at).abs() <= 3.0 * x["sigma_m"].as_f64().unwrap()),
            "confirmed where no defect is: {x:#}"
        );
    }
    // The GeoJSON holds the same defects.
    let g: serde_json::Value =
        serde_json::from_str(&office.get("/defects.geojson").unwrap()).unwrap();
    assert_eq!(g["features"].as_array().unwrap().len(), defects.len());
    assert!(office
        .get("/")
        .unwrap()
        .contains("Track defects from every pass"));
}

/// PostgreSQL keeps records as SQLite does (src/office/store.rs's tests): once, a later
/// revision replacing an earlier one, an earlier arriving late ignored; the schema migrated
/// once, and a database of a newer axlewatch refused, naming it without its password.
#[test]
fn a_postgresql_database_keeps_each_record_once_and_is_migrated_once() {
    use axlewatch::alarm::Record;
    use axlewatch::office::store::{Database, Store, Stored};
    let pg = Postgres::start();
    let db = Database::Postgres(pg.create("fleet"));
    let alarm = |revision: u32, route_m: f64| -> Record {
        serde_json::from_value(track_alarm(revision, route_m)).unwrap()
    };
    let mut s = Store::open(&db).unwrap();
    let puts: Vec<Stored> = [(0, 100.0), (0, 100.0), (2, 101.0), (1, 99.0)]
        .into_iter()
        .map(|(revision, m)| s.put("t1", &alarm(revision, m)).unwrap())
        .collect();
    assert_eq!(
        puts,
        [
            Stored::New,
            Stored::Duplicate,
            Stored::Revised,
            Stored::Duplicate
        ]
    );
    assert_eq!(s.put("t2", &alarm(0, 100.0)).unwrap(), Stored::New);
    s.reject("axlewatch/v1/t1/track", "not a record", b"\xff")
        .unwrap();
    drop(s);

    let mut s = Store::open(&db).unwrap();
    let c = s.counts().unwrap();
    assert_eq!((c.track_alarms, c.rejected), (2, 1));
    let t1: Vec<f64> = s
        .placed()
        .unwrap()
        .sightings
        .iter()
        .filter(|x| x.train == "t1")
        .map(|x| x.route_m)
        .collect();
    assert_eq!(t1, [101.0]);
    drop(s);

    let mut c = postgres::Client::connect(&pg.url("fleet"), postgres::NoTls).unwrap();
    assert_eq!(
        c.query_one("SELECT count(*) FROM axlewatch_schema", &[])
            .unwrap()
            .get::<_, i64>(0),
        1
    );
    c.batch_execute("UPDATE axlewatch_schema SET version = 99")
        .unwrap();
    let with_password =
        Database::Postgres(pg.url("fleet").replace("axlewatch@", "axlewatch:s3cret@"));
    let e = Store::open(&with_password)
        .err()
        .expect("refused")
        .to_string();
    assert!(
        e.contains("version 99") && e.contains("axlewatch:***@127.0.0.1") && !e.contains("s3cret"),
        "{e}"
    );
}

/// A track alarm `r:L:1` as a train sends it, at its `revision`, placed at `route_m`.
fn track_alarm(revision: u32, route_m: f64) -> serde_json::Value {
    serde_json::json!({
        "target": "track", "id": "r:L:1", "revision": revision,
        "time_utc": "2027-01-10T08:00:00Z", "time_s": 1_799_568_000.0,
        "chainage_m": 100.0, "route_chainage_m": route_m, "route_rail": "left",
        "lat": 31.2, "lon": 121.4, "position_sigma_m": 0.3, "speed_mps": 15.0,
        "rail": "left", "axles": [1, 2], "tss": 2, "class": "local squats",
        "confidence": 0.9, "probabilities": ([0.0f64; 10]), "confirmations": 2, "model": "m"
    })
}

/// Over TLS to a broker that asks for a client certificate: with its own certificate the
/// office takes the trains' records; without one it is refused, and its status says it is
/// not connected.
#[test]
fn over_tls_the_office_takes_records_from_a_broker_that_asks_for_its_certificate() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    certificates(
        d,
        "fleet-ca",
        &[
            ("broker", "/CN=localhost", "DNS:localhost,IP:127.0.0.1"),
            ("office", "/CN=office", ""),
        ],
    );
    let (port, plain) = (free_port(), free_port());
    // The test's train publishes over plain MQTT, on the second listener.
    let _broker = Broker::start_tls(port, plain, d, "fleet-ca");
    let url = format!("mqtts://localhost:{port}");
    let http = free_port();

    // A TLS file that is not there: the office stops at once, naming it (a refused
    // configuration: exit status 2, which its unit does not restart).
    let mut missing = serve(
        d,
        &url,
        http,
        "sqlite://office.db",
        "ca_file = \"missing.pem\"\n",
    )
    .stderr(Stdio::piped())
    .spawn()
    .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    while missing.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            let _ = missing.kill();
            panic!("the office did not stop without its TLS file");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let o = missing.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.code() == Some(2) && err.contains("office.ca_file") && err.contains("missing.pem"),
        "{err}"
    );

    let without = Office::start_with(
        d,
        &url,
        http,
        "sqlite://office.db",
        "ca_file = \"fleet-ca.pem\"\n",
    );
    std::thread::sleep(Duration::from_secs(3));
    assert_eq!(without.status()["ingest"]["connected"], false);
    without.kill();

    let office = Office::start_with(
        d,
        &url,
        http,
        "sqlite://office.db",
        "ca_file = \"fleet-ca.pem\"\ncert_file = \"office.pem\"\nkey_file = \"office.key\"\n",
    );
    until("the office connected over TLS", || {
        office.status()["ingest"]["connected"] == true
    });
    std::thread::sleep(Duration::from_millis(500));
    publish(
        plain,
        "axlewatch/v1/T7/track",
        serde_json::to_vec(&track_alarm(0, 100.0)).unwrap(),
    );
    until("the train's record at the office", || stored(&office) == 1);
}

/// Every site of the track: one confirmed defect within 3σ (its σ, the passes' combined), on
/// its rail, of its class, seen on two passes or more and covered by as many.
fn assert_every_site_confirmed(defects: &[serde_json::Value]) {
    for (at_m, rail, tss) in SITES {
        let here: Vec<&serde_json::Value> = defects
            .iter()
            .filter(|x| {
                let off = (x["route_chainage_m"].as_f64().unwrap() - at_m).abs();
                x["rail"] == rail && off <= 3.0 * x["sigma_m"].as_f64().unwrap()
            })
            .collect();
        assert_eq!(here.len(), 1, "one defect at {at_m} m {rail}: {defects:#?}");
        let x = here[0];
        assert_eq!(
            (
                x["state"].as_str(),
                x["tss"].as_u64(),
                x["line"].as_str(),
                x["track"].as_str()
            ),
            (Some("confirmed"), Some(tss), Some("L1"), Some("1")),
            "{x:#}"
        );
        assert!(x["passes_seen"].as_u64().unwrap() >= 2, "{x:#}");
        assert!(
            x["passes_covered"].as_u64() >= x["passes_seen"].as_u64(),
            "{x:#}"
        );
    }
}

/// The faults of a fleet's links: a train cut off from the broker for a whole run sends its
/// records when it reaches it again; the broker killed -9 while it held a pass for the
/// stopped office (saved after every change, as docs/deploy.md advises) still holds it when
/// started again; the broker killed -9 as a train's run ends and started again while the
/// train's uplink retries loses nothing. Every record stored once; the defects as without
/// faults.
#[test]
fn a_run_cut_off_and_a_broker_killed_and_restarted_lose_nothing_and_count_nothing_twice() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let logs = render_passes(d);
    let saved = d.join("broker");
    std::fs::create_dir(&saved).unwrap();
    let port = free_port();
    let url = format!("mqtt://127.0.0.1:{port}");
    let broker = Broker::start_saving(port, &saved);
    let http = free_port();
    let office = Office::start(d, port, http, "sqlite://office.db");

    // Pass 1 by train A, its link down for the whole run.
    let cut = format!("mqtt://127.0.0.1:{}", free_port());
    let o = replay(&logs[0], &d.join("a1.db"), &cut, "A")
        .args(["--uplink-wait-s", "1"])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success() && out.contains("0 records acknowledged"),
        "{out}"
    );
    assert_eq!(stored(&office), 0);
    let o = Command::new(bin("axlewatch"))
        .args(["uplink", "--db"])
        .arg(d.join("a1.db"))
        .args(["--url", &url, "--train", "A"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{o:?}");
    let mut want = records_in(&d.join("a1.db"));
    until("pass 1 at the office, sent after the run", || {
        stored(&office) == want
    });

    // Pass 2 by train B while the office is stopped; the broker, killed -9 once it saved
    // what it holds for the office's session, and started again, gives it to the office.
    office.kill();
    replay_to(&logs[1], &d.join("b2.db"), port, "B");
    want += records_in(&d.join("b2.db"));
    std::thread::sleep(Duration::from_secs(2));
    drop(broker);
    let broker = Broker::start_saving(port, &saved);
    let office = Office::start(d, port, http, "sqlite://office.db");
    until("pass 2 at the office after the broker's restart", || {
        stored(&office) == want
    });

    // Pass 3 by train A: the broker killed -9 before the run ends, started again while the
    // train's uplink retries (its summary line is printed when the run is over and the
    // sending begins).
    drop(broker);
    let mut train = replay(&logs[2], &d.join("a3.db"), &url, "A")
        .args(["--uplink-wait-s", "60"])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = std::io::BufReader::new(train.stdout.take().unwrap()).lines();
    assert!(lines.next().is_some(), "the replay printed nothing");
    std::thread::sleep(Duration::from_secs(1));
    let _broker = Broker::start_saving(port, &saved);
    let rest: Vec<String> = lines.map_while(Result::ok).collect();
    assert!(train.wait().unwrap().success(), "{rest:?}");
    want += records_in(&d.join("a3.db"));
    until("pass 3 at the office after the broker's restart", || {
        stored(&office) == want
    });

    let defects: serde_json::Value =
        serde_json::from_str(&office.get("/defects.json").unwrap()).unwrap();
    let defects = defects.as_array().unwrap();
    assert_every_site_confirmed(defects);
    for x in defects {
        assert!(x["passes_seen"].as_u64() <= Some(3), "counted twice: {x:#}");
    }
}
