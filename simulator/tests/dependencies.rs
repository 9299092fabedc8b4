//! The simulator builds on the wire, position and signal crates only: rendering training
//! data or a recorded run must not pull in the detector's machinery (the ONNX runtime, the
//! publish-subscribe bus, the journal's SQLite, the async runtime).

use std::process::Command;

#[test]
fn the_simulator_links_none_of_the_detectors_machinery() {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .args([
            "tree",
            "--offline",
            "-p",
            "axlewatch-sim",
            "-e",
            "normal,build",
            "--prefix",
            "none",
            "--format",
            "{p}",
        ])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cargo tree runs");
    assert!(
        out.status.success(),
        "cargo tree failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let tree = String::from_utf8(out.stdout).unwrap();
    let crates: Vec<&str> = tree
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    // The tree is the real one: the simulator's own stage crates are in it.
    for needed in ["axlewatch-wire", "axlewatch-position", "axlewatch-signal"] {
        assert!(crates.contains(&needed), "{needed} missing from:\n{tree}");
    }
    for banned in [
        "axlewatch",
        "tract-onnx",
        "tract-core",
        "tokio",
        "rusqlite",
        "iceoryx2",
    ] {
        assert!(
            !crates.contains(&banned),
            "the simulator links {banned}:\n{tree}"
        );
    }
    let tract: Vec<_> = crates.iter().filter(|c| c.starts_with("tract")).collect();
    assert!(tract.is_empty(), "the simulator links {tract:?}");
}
