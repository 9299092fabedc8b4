//! The alarms' severity index on simulated sweeps: one defect on 400 m of good track, its
//! size stepped; the alarm's `severity_db` must grow with it, and a defect seen at 10 and at
//! 25 m/s must give the same index within 20%. Squats and corrugation (the sizes the
//! simulator's defects are drawn from); docs/results.md has the sweeps of every class. The
//! track's seed (74) was not used while the index was worked on (71 and 73 were).

mod common;

use common::bin;
use std::path::Path;
use std::process::Command;

/// The severity of the left-rail alarm within 4 m of `at_m` on a run of `defect` (TOML
/// lines) at `speed_mps`, or None when there is none.
fn severity(dir: &Path, name: &str, defect: &str, speed_mps: f64, at_m: f64) -> Option<f64> {
    let toml = dir.join(format!("{name}.toml"));
    std::fs::write(
        &toml,
        format!(
            "seed = 74\n[vehicle]\npreset = \"metro-b\"\npayload = \"aw2\"\n[track]\nlength_m = 400.0\n\
             irregularity = \"good\"\n[[speed]]\nat_m = 0.0\nmps = {speed_mps}\n[[speed]]\nat_m = 400.0\n\
             mps = {speed_mps}\n[[defect]]\nat_m = 200.0\nrail = \"left\"\n{defect}\n"
        ),
    )
    .unwrap();
    let log = dir.join(format!("{name}.log"));
    let o = Command::new(bin("axlewatch-sim"))
        .arg("render")
        .arg(&toml)
        .args(["--quiet", "--out"])
        .arg(&log)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let alarms = dir.join(format!("{name}.jsonl"));
    let o = Command::new(bin("axlewatch"))
        .arg("replay")
        .arg(&log)
        .args(["--quiet", "--alarms"])
        .arg(&alarms)
        .arg("--journal")
        .arg(dir.join(format!("{name}.db")))
        .env("AXLEWATCH__ICEORYX2__ENABLED", "false")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    common::assert_records_valid(&alarms);
    std::fs::read_to_string(&alarms)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|a| {
            a["target"] == "track"
                && a["rail"] == "left"
                && (a["chainage_m"].as_f64().unwrap() - at_m).abs() <= 4.0
        })
        .filter_map(|a| a["severity_db"].as_f64())
        .reduce(f64::max)
}

fn sweep(dir: &Path, kind: &str, defect: impl Fn(f64) -> String, sizes: &[f64], at_m: f64) {
    let got: Vec<Option<f64>> = sizes
        .iter()
        .map(|&s| severity(dir, &format!("{kind}-{s}"), &defect(s), 15.0, at_m))
        .collect();
    println!("{kind}: sizes {sizes:?} → severity {got:?} dB");
    let seen: Vec<f64> = got.iter().flatten().copied().collect();
    assert!(seen.len() + 1 >= sizes.len(), "{kind}: alarms at {got:?}");
    assert!(
        seen.windows(2).all(|w| w[1] > w[0]),
        "{kind}: severity not growing with size: {got:?}"
    );
}

#[test]
fn severity_grows_with_the_defect_and_holds_over_speed() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let squat = |depth: f64| format!("kind = \"squat\"\nlength_mm = 40.0\ndepth_mm = {depth}");
    let corrugation = |depth: f64| {
        format!("kind = \"corrugation\"\nextent_m = 3.0\nwavelength_mm = 60.0\ndepth_mm = {depth}")
    };
    sweep(d, "squat", squat, &[0.2, 0.3, 0.4, 0.5], 200.0);
    sweep(d, "corrugation", corrugation, &[0.1, 0.15, 0.2, 0.3], 200.0);
    let slow = severity(d, "slow", &squat(0.3), 10.0, 200.0).expect("an alarm at 10 m/s");
    let fast = severity(d, "fast", &squat(0.3), 25.0, 200.0).expect("an alarm at 25 m/s");
    println!("squat 0.3 mm: {slow:.1} dB at 10 m/s, {fast:.1} dB at 25 m/s");
    assert!(
        (fast - slow).abs() <= 0.2 * slow,
        "{slow} dB at 10 m/s, {fast} dB at 25 m/s"
    );
}
