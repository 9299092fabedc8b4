//! Helpers shared by the end-to-end tests (each test crate uses a different subset).
#![allow(dead_code)]

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// A workspace binary (`axlewatch`, `axlewatch-sim`) next to this test's target directory.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test exe");
    let dir = exe.parent().and_then(Path::parent).expect("target dir");
    let p = dir.join(name);
    assert!(
        p.exists(),
        "{} not built: run the suite with `cargo test --workspace --release`",
        p.display()
    );
    p
}

/// The Debian package of the built release binary (`cargo deb --no-build`, the
/// `[package.metadata.deb]` of Cargo.toml) at `out`.
pub fn debian_package(out: &Path) -> PathBuf {
    bin("axlewatch");
    let o = std::process::Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .args(["deb", "--no-build", "--quiet", "--output"])
        .arg(out)
        .current_dir(repo())
        .output()
        .expect("cannot run cargo");
    assert!(
        o.status.success(),
        "cargo deb failed (cargo-deb installed? scripts/test.sh installs it: \
         cargo install --locked cargo-deb@3.8.0):\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    out.to_path_buf()
}

/// The repository root.
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Renders a bundled scenario (path relative to the repository) to a candump log.
pub fn render(scenario: &str, log: &Path) {
    let st = std::process::Command::new(bin("axlewatch-sim"))
        .args(["render", scenario, "--quiet", "--out"])
        .arg(log)
        .current_dir(repo())
        .status()
        .expect("run axlewatch-sim render");
    assert!(st.success(), "axlewatch-sim render {scenario} failed");
}

/// Every file and directory under `dir` (to check that a refused command wrote nothing).
pub fn walk(dir: &Path) -> BTreeSet<PathBuf> {
    let mut v = BTreeSet::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            v.extend(walk(&p));
        }
        v.insert(p);
    }
    v
}

/// `axlewatch features LOG --quiet ARGS --out OUT`: its index.json (asserts success).
pub fn features_index(log: &Path, out: &Path, args: &[&str]) -> serde_json::Value {
    let r = std::process::Command::new(bin("axlewatch"))
        .arg("features")
        .arg(log)
        .arg("--quiet")
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    serde_json::from_slice(&std::fs::read(out.join("index.json")).unwrap()).unwrap()
}

/// Checks every line of a JSON-lines alarm log against the published schema of the record
/// (docs/alarm-record.schema.json); returns the `target`s met, in order of first sight.
pub fn assert_records_valid(log: &Path) -> Vec<String> {
    let records: Vec<serde_json::Value> = std::fs::read_to_string(log)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_json_records_valid(&records, &log.display().to_string())
}

/// Checks records (JSON-lines log lines, `alarms --format json` entries, the record arrays of
/// `replay --json`) against the published schema; `origin` names where they came from.
/// Returns the `target`s met, in order of first sight.
pub fn assert_json_records_valid(records: &[serde_json::Value], origin: &str) -> Vec<String> {
    let schema: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(repo().join("docs/alarm-record.schema.json")).unwrap(),
    )
    .unwrap();
    let validator = jsonschema::validator_for(&schema).unwrap();
    let (mut targets, mut track) = (Vec::new(), None);
    for record in records {
        let errors: Vec<String> = validator
            .iter_errors(record)
            .map(|e| e.to_string())
            .collect();
        assert!(errors.is_empty(), "{origin}: {record}: {errors:?}");
        let target = record["target"].as_str().unwrap_or_default().to_string();
        if target == "track" {
            track.get_or_insert(record.clone());
        }
        if !targets.contains(&target) {
            targets.push(target);
        }
    }
    // The schema is no rubber stamp: a track alarm without its class, or on no rail, is
    // refused.
    if let Some(a) = track {
        let mut bad = a.clone();
        bad.as_object_mut().unwrap().remove("tss");
        assert!(!validator.is_valid(&bad), "a track alarm without tss");
        let mut bad = a;
        bad["rail"] = "middle".into();
        assert!(
            !validator.is_valid(&bad),
            "a track alarm on the middle rail"
        );
    }
    targets
}

/// Every record of a journal (track alarms, vehicle alarms, coverage), exported as the
/// JSON-lines log writes it, checked against the published schema; returns the track alarms.
pub fn assert_journal_valid(db: &Path) -> Vec<axlewatch::alarm::Alarm> {
    use axlewatch::export::{to_json, Exported, Identified};
    fn records<A: Identified + serde::Serialize>(rows: &[A]) -> Vec<serde_json::Value> {
        rows.iter()
            .map(|alarm| {
                serde_json::Value::Object(to_json(&Exported {
                    alarm,
                    verdict: None,
                }))
            })
            .collect()
    }
    let journal = axlewatch::journal::Journal::open_existing(db).unwrap();
    let alarms = journal.since(f64::MIN).unwrap();
    let mut all = records(&alarms);
    all.extend(records(&journal.vehicle_since(f64::MIN).unwrap()));
    all.extend(records(&journal.coverage_since(f64::MIN).unwrap()));
    assert_json_records_valid(&all, &db.display().to_string());
    alarms
}

/// [`assert_json_records_valid`] on the record arrays of a `replay --json` document.
pub fn assert_replay_records_valid(doc: &serde_json::Value, origin: &str) {
    for key in ["alarms", "vehicle_alarms", "coverage"] {
        let records = doc[key]
            .as_array()
            .unwrap_or_else(|| panic!("{origin}: no {key} array"));
        assert_json_records_valid(records, &format!("{origin} {key}"));
    }
}

// A Mosquitto broker for the uplink and back-office tests (Debian's package; scripts/test.sh
// installs it).

pub fn mosquitto() -> PathBuf {
    std::env::var_os("PATH")
        .into_iter()
        .flat_map(|p| std::env::split_paths(&p).collect::<Vec<_>>())
        .chain([PathBuf::from("/usr/sbin")])
        .map(|d| d.join("mosquitto"))
        .find(|p| p.exists())
        .expect("mosquitto (Debian package mosquitto; scripts/test.sh installs it)")
}

/// A port nothing listens on (yet).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A Mosquitto on 127.0.0.1:`port`, killed when dropped.
pub struct Broker {
    child: std::process::Child,
    _dir: tempfile::TempDir,
}

impl Broker {
    pub fn start(port: u16) -> Broker {
        Broker::start_with(port, "")
    }

    /// With more lines for the listener (TLS).
    pub fn start_with(port: u16, listener: &str) -> Broker {
        Broker::spawn(
            port,
            &format!("{listener}allow_anonymous true\npersistence false\n"),
        )
    }

    /// Over TLS on `port`, asking every client for a certificate signed by `ca`
    /// (`dir/{ca}.pem`; its own: `dir/broker.pem`, `dir/broker.key`, see [`certificates`]),
    /// and over plain MQTT on `plain` (for a test's own client).
    pub fn start_tls(port: u16, plain: u16, dir: &Path, ca: &str) -> Broker {
        readable_by_all(dir);
        let p = |f: &str| dir.join(f).display().to_string();
        Broker::start_with(
            port,
            &format!(
                "cafile {}\ncertfile {}\nkeyfile {}\nrequire_certificate true\nlistener {plain} 127.0.0.1\n",
                p(&format!("{ca}.pem")),
                p("broker.pem"),
                p("broker.key")
            ),
        )
    }

    /// Keeping its sessions and the messages it holds in `saved` (persistence, saved after
    /// every change, as docs/deploy.md advises for a fleet): a broker started again on it
    /// after a `kill -9` holds what it had saved.
    pub fn start_saving(port: u16, saved: &Path) -> Broker {
        // Started as root, Mosquitto writes as the user `mosquitto`.
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(saved, std::fs::Permissions::from_mode(0o777)).unwrap();
        Broker::spawn(
            port,
            &format!(
                "allow_anonymous true\npersistence true\npersistence_location {}/\n\
                 autosave_on_changes true\nautosave_interval 1\n",
                saved.display()
            ),
        )
    }

    fn spawn(port: u16, settings: &str) -> Broker {
        let dir = tempfile::tempdir().unwrap();
        let conf = dir.path().join("mosquitto.conf");
        std::fs::write(&conf, format!("listener {port} 127.0.0.1\n{settings}")).unwrap();
        let child = std::process::Command::new(mosquitto())
            .arg("-c")
            .arg(&conf)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("start mosquitto");
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
        while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(
                std::time::Instant::now() < deadline,
                "mosquitto not listening on {port}"
            );
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        Broker { child, _dir: dir }
    }
}

impl Drop for Broker {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A PostgreSQL server of its own (Debian's package: `initdb` and `postgres` of the newest
/// version under /usr/lib/postgresql) on 127.0.0.1:`port`, user `axlewatch` trusted, its data
/// in a temporary directory; stopped when dropped. As root, it runs as the package's
/// `postgres` user (PostgreSQL refuses root).
pub struct Postgres {
    child: std::process::Child,
    pub port: u16,
    _dir: tempfile::TempDir,
}

impl Postgres {
    pub fn start() -> Postgres {
        use std::os::unix::process::CommandExt;
        let bin = std::fs::read_dir("/usr/lib/postgresql")
            .expect("PostgreSQL (Debian package postgresql; scripts/test.sh installs it)")
            .filter_map(|e| e.ok())
            .filter_map(|e| e.file_name().to_str()?.parse::<u32>().ok())
            .max()
            .map(|v| PathBuf::from(format!("/usr/lib/postgresql/{v}/bin")))
            .expect("a version under /usr/lib/postgresql");
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("data");
        std::fs::create_dir(&data).unwrap();
        // PostgreSQL refuses to run as root: as root, run it as the package's user.
        let user = (unsafe { libc::geteuid() } == 0).then(|| {
            let id = |flag: &str| -> u32 {
                let o = std::process::Command::new("id")
                    .args([flag, "postgres"])
                    .output()
                    .unwrap();
                assert!(
                    o.status.success(),
                    "no user postgres (Debian's package makes it)"
                );
                String::from_utf8(o.stdout).unwrap().trim().parse().unwrap()
            };
            let (uid, gid) = (id("-u"), id("-g"));
            std::os::unix::fs::chown(&data, Some(uid), Some(gid)).unwrap();
            std::fs::set_permissions(
                dir.path(),
                std::os::unix::fs::PermissionsExt::from_mode(0o755),
            )
            .unwrap();
            (uid, gid)
        });
        let command = |program: &str| {
            let mut c = std::process::Command::new(bin.join(program));
            if let Some((uid, gid)) = user {
                c.uid(uid).gid(gid);
            }
            c.stdout(std::process::Stdio::null());
            c
        };
        let o = command("initdb")
            .args(["--auth=trust", "--username=axlewatch", "--no-sync"])
            .args(["--locale=C", "--encoding=UTF8", "-D"])
            .arg(&data)
            .stderr(std::process::Stdio::piped())
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "initdb: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let port = free_port();
        let child = command("postgres")
            .arg("-D")
            .arg(&data)
            .args(["-p", &port.to_string(), "-k"])
            .arg(&data)
            // Speed over durability: the tests kill the office, never this server.
            .args(["-c", "listen_addresses=127.0.0.1", "-c", "fsync=off"])
            .stderr(std::process::Stdio::null())
            .spawn()
            .expect("start postgres");
        let pg = Postgres {
            child,
            port,
            _dir: dir,
        };
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
        while postgres::Client::connect(&pg.url("postgres"), postgres::NoTls).is_err() {
            assert!(
                std::time::Instant::now() < deadline,
                "PostgreSQL not answering on {port}"
            );
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
        pg
    }

    /// The URL of its database `name`.
    pub fn url(&self, name: &str) -> String {
        format!("postgres://axlewatch@127.0.0.1:{}/{name}", self.port)
    }

    /// Makes database `name`; its URL.
    pub fn create(&self, name: &str) -> String {
        postgres::Client::connect(&self.url("postgres"), postgres::NoTls)
            .unwrap()
            .batch_execute(&format!("CREATE DATABASE {name}"))
            .unwrap();
        self.url(name)
    }
}

impl Drop for Postgres {
    fn drop(&mut self) {
        // A fast shutdown (SIGINT) stops its other processes too.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGINT) };
        let _ = self.child.wait();
    }
}

/// `openssl ARGS` in `dir`.
pub fn openssl(dir: &Path, args: &[&str]) {
    let o = std::process::Command::new("openssl")
        .args(args)
        .current_dir(dir)
        .output()
        .expect("openssl (Debian package openssl)");
    assert!(
        o.status.success(),
        "openssl {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// A certificate authority, and certificates it signed (ECDSA P-256): `NAME.pem` and
/// `NAME.key` for each (name, subject, subjectAltName or "").
pub fn certificates(dir: &Path, ca: &str, leaves: &[(&str, &str, &str)]) {
    let ec = [
        "-newkey",
        "ec",
        "-pkeyopt",
        "ec_paramgen_curve:prime256v1",
        "-nodes",
    ];
    let (ca_key, ca_pem, ca_subj) = (
        format!("{ca}.key"),
        format!("{ca}.pem"),
        format!("/CN={ca}"),
    );
    let mut args = vec!["req", "-x509", "-days", "2", "-subj", &ca_subj];
    args.extend(ec);
    args.extend(["-keyout", &ca_key, "-out", &ca_pem]);
    openssl(dir, &args);
    for (name, subject, san) in leaves {
        let (key, csr, pem, ext) = (
            format!("{name}.key"),
            format!("{name}.csr"),
            format!("{name}.pem"),
            format!("{name}.ext"),
        );
        let mut args = vec!["req", "-subj", subject, "-keyout", &key, "-out", &csr];
        args.extend(ec);
        openssl(dir, &args);
        std::fs::write(
            dir.join(&ext),
            if san.is_empty() {
                "basicConstraints=CA:FALSE\n".to_string()
            } else {
                format!("basicConstraints=CA:FALSE\nsubjectAltName={san}\n")
            },
        )
        .unwrap();
        openssl(
            dir,
            &[
                "x509",
                "-req",
                "-days",
                "2",
                "-in",
                &csr,
                "-CA",
                &ca_pem,
                "-CAkey",
                &ca_key,
                "-CAcreateserial",
                "-extfile",
                &ext,
                "-out",
                &pem,
            ],
        );
    }
}

/// Makes `dir` and its files readable by every user: Mosquitto started as root reads its
/// files as the user `mosquitto`.
pub fn readable_by_all(dir: &Path) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    for e in std::fs::read_dir(dir).unwrap() {
        std::fs::set_permissions(e.unwrap().path(), std::fs::Permissions::from_mode(0o644))
            .unwrap();
    }
}
