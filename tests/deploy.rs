//! The deployment files: the systemd units verify clean, the example configuration loads.

mod common;
use common::{bin, repo};

use std::process::Command;

#[test]
fn systemd_units_verify_clean() {
    for (name, exec) in [
        (
            "axlewatch.service",
            "ExecStart=/usr/bin/axlewatch run --config /etc/axlewatch/axlewatch.toml",
        ),
        (
            "axlewatch-office.service",
            "ExecStart=/usr/bin/axlewatch office serve --config /etc/axlewatch/office.toml",
        ),
    ] {
        unit_verifies_clean(name, exec);
    }
}

fn unit_verifies_clean(name: &str, exec: &str) {
    let unit = std::fs::read_to_string(repo().join("deploy").join(name)).unwrap();
    assert!(unit.contains(exec), "{name}");
    assert!(
        unit.contains("User=axlewatch") && unit.contains("NoNewPrivileges=yes"),
        "{name}"
    );
    // verify checks that ExecStart exists: point it at the binary just built.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join(name);
    std::fs::write(
        &p,
        unit.replace("/usr/bin/axlewatch", bin("axlewatch").to_str().unwrap()),
    )
    .unwrap();
    let o = Command::new("systemd-analyze")
        .args(["verify"])
        .arg(&p)
        .output()
        .expect("systemd-analyze (package systemd; scripts/test.sh installs it)");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        o.status.success() && err.trim().is_empty(),
        "systemd-analyze verify {name}: {err}"
    );
}

#[test]
fn example_configuration_is_accepted_by_the_daemon() {
    // Every key of deploy/axlewatch.toml parses (unit tests check it equals the defaults);
    // here the binary loads it with its model and runs, waiting for its missing CAN
    // interface, until --max-s.
    let dir = tempfile::tempdir().unwrap();
    let o = Command::new(bin("axlewatch"))
        .args(["run", "--max-s", "1", "--config"])
        .arg(repo().join("deploy/axlewatch.toml"))
        .env("AXLEWATCH__CAN__INTERFACES", "axlewatch-none0")
        // The example names the installed model and journal: here, the repository's.
        .env(
            "AXLEWATCH__MODEL__PATH",
            repo().join("models/axlewatch-compact.onnx"),
        )
        .env("AXLEWATCH__JOURNAL__PATH", dir.path().join("alarms.db"))
        .env("AXLEWATCH__ICEORYX2__ENABLED", "false")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(
        err.contains("axlewatch running") && err.contains("\"axlewatch-none0\" does not exist yet"),
        "{err}"
    );
}

/// `cargo deb` puts the service in its FHS places: what docs/deploy.md §1 lists, the
/// configuration as a conffile (an upgrade keeps the train's edits), the user made on install.
#[test]
fn the_debian_package_holds_the_service_in_its_places() {
    let dir = tempfile::tempdir().unwrap();
    let deb = common::debian_package(&dir.path().join("axlewatch.deb"));
    let dpkg = |args: &[&str]| {
        let o = Command::new("dpkg-deb")
            .args(args)
            .arg(&deb)
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "dpkg-deb {args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let files = dpkg(&["--contents"]);
    for path in [
        "./usr/bin/axlewatch",
        "./usr/bin/axlewatch-sim",
        "./usr/share/axlewatch/axlewatch-compact.onnx",
        "./usr/share/axlewatch/axlewatch.dbc",
        "./etc/axlewatch/axlewatch.toml",
        "./etc/axlewatch/office.toml",
        "./usr/lib/systemd/system/axlewatch.service",
        "./usr/lib/systemd/system/axlewatch-office.service",
        "./usr/share/doc/axlewatch/deploy.md",
        "./usr/share/doc/axlewatch/alarm-record.schema.json",
    ] {
        assert!(
            files.lines().any(|l| l.ends_with(path)),
            "{path} not in the package:\n{files}"
        );
    }
    assert!(
        files
            .lines()
            .any(|l| l.starts_with("-rwxr-xr-x") && l.ends_with("./usr/bin/axlewatch")),
        "{files}"
    );
    assert!(dpkg(&["--info"]).contains("conffiles"));
    let x = dir.path().join("x");
    let o = Command::new("dpkg-deb")
        .arg("--control")
        .arg(&deb)
        .arg(&x)
        .status()
        .unwrap();
    assert!(o.success());
    let conffiles = std::fs::read_to_string(x.join("conffiles")).unwrap();
    assert_eq!(
        conffiles.lines().collect::<Vec<_>>(),
        [
            "/etc/axlewatch/axlewatch.toml",
            "/etc/axlewatch/office.toml"
        ]
    );
    let postinst = std::fs::read_to_string(x.join("postinst")).unwrap();
    assert!(postinst.contains("useradd --system"), "{postinst}");
    // Installed, not enabled: the configuration names the train's interfaces first.
    assert!(!postinst.contains("deb-systemd-invoke start"), "{postinst}");
    // The packaged unit is the repository's.
    let data = dir.path().join("data");
    let o = Command::new("dpkg-deb")
        .arg("--extract")
        .arg(&deb)
        .arg(&data)
        .status()
        .unwrap();
    assert!(o.success());
    for unit in ["axlewatch.service", "axlewatch-office.service"] {
        assert_eq!(
            std::fs::read(data.join("usr/lib/systemd/system").join(unit)).unwrap(),
            std::fs::read(repo().join("deploy").join(unit)).unwrap(),
            "{unit}"
        );
    }
    // The installed office configuration is the example, which loads as the defaults
    // (src/office.rs's tests).
    assert_eq!(
        std::fs::read(data.join("etc/axlewatch/office.toml")).unwrap(),
        std::fs::read(repo().join("deploy/office.toml")).unwrap()
    );
    // The packaged binary runs the demo anywhere, with the packaged simulator beside it.
    let elsewhere = dir.path().join("elsewhere");
    std::fs::create_dir(&elsewhere).unwrap();
    let o = Command::new(data.join("usr/bin/axlewatch"))
        .args(["demo", "--out", "demo", "--scenario"])
        .arg(repo().join("simulator/scenarios/vcan.toml"))
        .current_dir(&elsewhere)
        .env("AXLEWATCH__ICEORYX2__ENABLED", "false")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!common::assert_journal_valid(&elsewhere.join("demo/alarms.db")).is_empty());
}

#[test]
fn check_validates_a_configuration_without_starting() {
    let check = |envs: &[(&str, &str)]| {
        let mut c = Command::new(bin("axlewatch"));
        c.args(["check", "--config"])
            .arg(repo().join("deploy/axlewatch.toml"))
            .env("AXLEWATCH__CAN__INTERFACES", "axlewatch-none0")
            .env(
                "AXLEWATCH__MODEL__PATH",
                repo().join("models/axlewatch-compact.onnx"),
            );
        for (k, v) in envs {
            c.env(k, v);
        }
        c.output().unwrap()
    };
    // Valid, though its interface is not on this host (reported, not refused: it may appear).
    let o = check(&[]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        out.contains("is valid") && out.contains("axlewatch-compact v"),
        "{out}"
    );
    assert!(
        out.contains("axlewatch-none0: not on this host now"),
        "{out}"
    );
    // A model that is not the pinned one, and a bad value: refused with the key, exit 2.
    let pin = "ab".repeat(32); // letters: the environment reader would take digits for a number
    for (env, needle) in [
        (("AXLEWATCH__MODEL__SHA256", pin.as_str()), "SHA-256"),
        (
            ("AXLEWATCH__ALARMS__MERGE_RADIUS_M", "-1"),
            "merge_radius_m",
        ),
    ] {
        let o = check(&[env]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{env:?}: {err}");
        assert!(err.contains(needle), "{env:?}: {needle:?} not in {err}");
    }
}
