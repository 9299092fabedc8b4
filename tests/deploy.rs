//! The deployment files: the systemd unit verifies clean, the example configuration loads.

mod common;
use common::{bin, repo};

use std::process::Command;

#[test]
fn systemd_unit_verifies_clean() {
    let unit = std::fs::read_to_string(repo().join("deploy/axlewatch.service")).unwrap();
    assert!(
        unit.contains("ExecStart=/usr/bin/axlewatch run --config /etc/axlewatch/axlewatch.toml")
    );
    assert!(unit.contains("User=axlewatch") && unit.contains("NoNewPrivileges=yes"));
    // verify checks that ExecStart exists: point it at the binary just built.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("axlewatch.service");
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
        "systemd-analyze verify: {err}"
    );
}

#[test]
fn example_configuration_is_accepted_by_the_daemon() {
    // Every key of deploy/axlewatch.toml parses (unit tests check it equals the defaults);
    // here the binary loads it with its model and stops at the missing CAN interface.
    let o = Command::new(bin("axlewatch"))
        .args(["run", "--config"])
        .arg(repo().join("deploy/axlewatch.toml"))
        .env("AXLEWATCH__CAN__INTERFACES", "axlewatch-none0")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("axlewatch-none0") && err.contains("can.interfaces"),
        "{err}"
    );
}

#[test]
fn check_validates_a_configuration_without_starting() {
    let check = |envs: &[(&str, &str)]| {
        let mut c = Command::new(bin("axlewatch"));
        c.args(["check", "--config"])
            .arg(repo().join("deploy/axlewatch.toml"))
            .env("AXLEWATCH__CAN__INTERFACES", "axlewatch-none0");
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
