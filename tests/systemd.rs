//! The service installed for real: the Debian package installed with dpkg and its unit
//! started by systemd, PID 1 of the same QEMU VM the vcan tests boot (`tests/vcan/vm.sh` with
//! `AXLEWATCH_VM_SYSTEMD=1`, never on this host), on an interface created after the start,
//! then fed a rendered run (`tests/vcan/systemd_unit.sh` does the checks inside). `AXLEWATCH_SKIP_VCAN=1` skips it
//! and says so loudly.

mod common;
use common::{bin, repo};
use std::process::Command;

#[test]
fn the_package_installs_a_unit_that_waits_for_its_interface_runs_hardened_and_serves_alarms() {
    if std::env::var("AXLEWATCH_SKIP_VCAN").as_deref() == Ok("1") {
        eprintln!(
            "\n*** SKIPPED: the systemd unit test skipped because AXLEWATCH_SKIP_VCAN=1 ***\n"
        );
        return;
    }
    // Inside the repository: the VM sees the repository, not this machine's /tmp.
    let dir = repo().join("target/vcan-work-systemd");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("run.log");
    common::render("simulator/scenarios/vcan.toml", &log);
    let bin_dir = bin("axlewatch").parent().unwrap().to_path_buf();
    assert!(
        bin_dir.join("examples/subscriber").exists(),
        "the subscriber example is not built (cargo test --workspace --release builds it)"
    );
    let deb = common::debian_package(&dir.join("axlewatch.deb"));
    let o = Command::new(repo().join("tests/vcan/vm.sh"))
        .args(["sh", "tests/vcan/systemd_unit.sh"])
        .arg(&log)
        .arg(&bin_dir)
        .arg(&deb)
        .env("AXLEWATCH_VM_SYSTEMD", "1")
        .current_dir(repo())
        .output()
        .expect("cannot run tests/vcan/vm.sh");
    let out = String::from_utf8_lossy(&o.stdout);
    let lines: Vec<&str> = out
        .lines()
        .filter(|l| l.contains("systemd-unit:"))
        .collect();
    eprintln!("{}", lines.join("\n"));
    assert!(
        o.status.success(),
        "the unit test in the VM failed (exit {:?}):\n{}\n--- stderr\n{}",
        o.status.code(),
        out.lines()
            .rev()
            .take(60)
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect::<Vec<_>>()
            .join("\n"),
        String::from_utf8_lossy(&o.stderr)
    );
    let journalled: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("journalled.json")).unwrap())
            .unwrap();
    common::assert_json_records_valid(journalled.as_array().unwrap(), "the unit's journal");
    // Each check said so (the script exits 0 only after all of them, but a script that
    // stopped early with 0 must not pass).
    for check in [
        "installed with dpkg",
        "the installed configuration checks",
        "waited for the late interfaces",
        "the uplink may reach its broker over TCP",
        "runs as axlewatch",
        "no capabilities",
        "no new privileges",
        "seccomp filter on",
        "/ is read-only for it",
        "private /tmp",
        "iceoryx2 under /run/axlewatch",
        "stopped on SIGTERM",
        "alarms journalled",
        "a subscriber runs as axlewatch",
        "the unprivileged subscriber received all",
        "frames received, none lost",
        "a refused configuration stops the unit",
        "the back office's unit runs as axlewatch",
    ] {
        assert!(
            lines
                .iter()
                .any(|l| l.contains("systemd-unit: ok:") && l.contains(check)),
            "no '{check}' in:\n{}",
            lines.join("\n")
        );
    }
}
