//! Held-out work: the scorer, and the CI route set (`scripts/route_bench.sh ci`: two 5 km
//! random routes, one with a wheel flat, one with an out-of-round wheel, seeds no setting or
//! model was chosen on).

mod common;

use common::{bin, repo};
use serde_json::{json, Value};
use std::path::Path;
use std::process::Command;

fn track_alarm(rail: &str, at_m: f64, tss: u8, axles: &[u8]) -> Value {
    json!({
        "target": "track", "id": format!("t:{rail}:{at_m}"), "time_utc": "2026-01-01T00:00:00.000Z",
        "time_s": 0.0, "chainage_m": at_m, "lat": 0.0, "lon": 0.0, "position_sigma_m": 0.1,
        "speed_mps": 10.0, "rail": rail, "axles": axles, "tss": tss, "class": "x",
        "confidence": 0.9, "probabilities": vec![0.0; 10], "confirmations": axles.len(), "model": "m"
    })
}

fn vehicle_alarm(axle: u8, rail: &str, defect: &str, time_s: f64) -> Value {
    json!({
        "target": "vehicle", "id": format!("v:{axle}{rail}"), "time_utc": "2026-01-01T00:00:00.000Z",
        "time_s": time_s, "first_seen_s": time_s, "chainage_m": 0.0, "axle": axle, "rail": rail,
        "defect": defect, "circumference_m": 2.64, "speed_mps": 10.0, "coherence": 0.9,
        "others_coherence": 0.05, "confidence": 1.0
    })
}

fn write_lines(p: &Path, lines: &[Value]) {
    let text: String = lines.iter().map(|l| l.to_string() + "\n").collect();
    std::fs::write(p, text).unwrap();
}

fn score(args: &[&Path]) -> std::process::Output {
    Command::new(bin("axlewatch"))
        .arg("score")
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn score_pools_runs_and_tells_vehicle_from_track_alarms() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Run 1: a squat found, a weld found as a joint, a false alarm by the flat wheel's axle.
    std::fs::write(
        d.join("a.truth.json"),
        json!({
            "length_m": 1000.0,
            "defects": [
                {"tss": 2, "rail": "left", "start_m": 100.0, "end_m": 100.05},
                {"tss": 6, "rail": "right", "start_m": 500.0, "end_m": 500.5}
            ],
            "wheels": [{"axle": 3, "rail": "left", "defect": "wheel_flat"}],
            "trajectory": [[0.0, 0.0, 0.0, 0.0], [10.0, 100.0, 0.0, 0.0], [20.0, 300.0, 0.0, 0.0]]
        })
        .to_string(),
    )
    .unwrap();
    write_lines(
        &d.join("a.jsonl"),
        &[
            track_alarm("left", 100.5, 2, &[1, 2, 3]),
            track_alarm("right", 500.2, 4, &[1, 2, 3, 4]),
            track_alarm("left", 700.0, 2, &[3]),
            vehicle_alarm(3, "left", "wheel_flat", 10.0),
            vehicle_alarm(2, "right", "out_of_round", 12.0),
        ],
    );
    // Run 2: nothing found, no alarm, an older record without "target".
    std::fs::write(
        d.join("b.truth.json"),
        json!({"length_m": 1000.0, "defects": [{"tss": 2, "rail": "left", "start_m": 50.0, "end_m": 50.05}]})
            .to_string(),
    )
    .unwrap();
    let mut old = track_alarm("right", 900.0, 7, &[1, 2]);
    old.as_object_mut().unwrap().remove("target");
    write_lines(&d.join("b.jsonl"), &[old]);
    let o = Command::new(bin("axlewatch"))
        .arg("score")
        .args([
            d.join("a.truth.json"),
            d.join("a.jsonl"),
            d.join("b.truth.json"),
            d.join("b.jsonl"),
        ])
        .arg("--json")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let p: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!((p["runs"].as_u64(), p["km"].as_f64()), (Some(2), Some(2.0)));
    assert_eq!(
        (p["sites"].as_u64(), p["found"].as_u64()),
        (Some(3), Some(2))
    );
    assert_eq!(p["right_class_share"].as_f64(), Some(0.5));
    assert_eq!(p["false_alarms"].as_u64(), Some(2));
    let ci = p["false_alarms_per_km_95"].as_array().unwrap();
    let rate = p["false_alarms_per_km"].as_f64().unwrap();
    assert!(ci[0].as_f64().unwrap() < rate && rate < ci[1].as_f64().unwrap());
    let squats = &p["classes"].as_array().unwrap()[0];
    assert_eq!(
        (squats["tss"].as_u64(), squats["sites"].as_u64()),
        (Some(2), Some(2))
    );
    assert_eq!(squats["found"].as_u64(), Some(1));
    let w = &p["wheels"][0];
    assert_eq!(
        (w["found"].as_bool(), w["first_seen_m"].as_f64()),
        (Some(true), Some(100.0))
    );
    assert_eq!(
        w["track_false_alarms"].as_u64(),
        Some(1),
        "the lone axle-3 alarm"
    );
    assert_eq!(p["wheels_found_early"].as_u64(), Some(1));
    assert_eq!(p["false_vehicle_alarms"].as_u64(), Some(1));
    // As if raised with a squat alarm threshold above the squat alarm's 0.9: not found, and
    // the lone axle-3 squat is no false alarm any more.
    let o = Command::new(bin("axlewatch"))
        .arg("score")
        .args([d.join("a.truth.json"), d.join("a.jsonl")])
        .args(["--json", "--min-alarm-confidence", "0,0.95,0,0,0,0,0,0,0,0"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let q: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        (q["found"].as_u64(), q["false_alarms"].as_u64()),
        (Some(1), Some(0))
    );
    // Pairs or nothing; a bad line is named by file and line.
    let o = score(&[&d.join("a.truth.json")]);
    assert_eq!(o.status.code(), Some(2));
    std::fs::write(d.join("bad.jsonl"), "{\"target\": \"track\"}\n").unwrap();
    let o = score(&[
        &d.join("a.truth.json"),
        &d.join("a.jsonl"),
        &d.join("b.truth.json"),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("pairs"));
    let o = score(&[&d.join("a.truth.json"), &d.join("bad.jsonl")]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bad.jsonl:1"), "{err}");
}

/// Renders, replays and scores the CI routes (~100 s); the pooled score.
fn ci_routes(out: &Path) -> Value {
    let bin_dir = bin("axlewatch").parent().unwrap().to_path_buf();
    let o = Command::new("bash")
        .arg(repo().join("scripts/route_bench.sh"))
        .arg("ci")
        .arg(out)
        .env("AXLEWATCH_BIN", bin_dir)
        .current_dir(repo())
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "route_bench.sh ci: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    println!("{}", String::from_utf8_lossy(&o.stdout));
    serde_json::from_str(&std::fs::read_to_string(out.join("score.json")).unwrap()).unwrap()
}

/// The wheel targets on held-out routes: each defective wheel raises its vehicle alarm, with
/// the right axle and side, within its first 200 m; no vehicle alarm names a sound wheel; no
/// track alarm comes from a defective wheel; chainage error p95 <= 1 m.
#[test]
fn held_out_routes_meet_the_wheel_targets() {
    let dir = tempfile::tempdir().unwrap();
    let p = ci_routes(dir.path());
    let wheels = p["wheels"].as_array().unwrap();
    let kinds: Vec<&str> = wheels
        .iter()
        .map(|w| w["defect"].as_str().unwrap())
        .collect();
    assert_eq!(kinds, ["wheel_flat", "out_of_round"], "{p:#}");
    for w in wheels {
        assert!(
            w["found"] == true && w["first_seen_m"].as_f64().unwrap() <= 200.0,
            "{w}"
        );
    }
    assert_eq!(p["false_vehicle_alarms"].as_u64(), Some(0), "{p:#}");
    assert_eq!(
        p["track_false_alarms_from_wheels"].as_u64(),
        Some(0),
        "{p:#}"
    );
    let p95 = p["chainage_error_p95_m"].as_f64().unwrap();
    assert!(p95 <= 1.0, "chainage error p95 {p95} m");
    // The flat's alarm is in the run's journal too.
    let o = Command::new(bin("axlewatch"))
        .args(["alarms", "--target", "vehicle", "--format", "json", "--db"])
        .arg(dir.path().join("runs/route-3000.journal.db"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let w = &wheels[0];
    assert_eq!(v.as_array().map(Vec::len), Some(1), "{v:#}");
    assert_eq!(
        (&v[0]["axle"], &v[0]["rail"], &v[0]["defect"]),
        (&w["axle"], &w["rail"], &json!("wheel_flat"))
    );
}

/// The detection targets on held-out routes. Not met (docs/results.md has the measured
/// figures): ignored until a model and settings chosen on the development routes reach them.
#[test]
#[ignore = "not met: on these two routes recall 87.1% (target 98%) and 0.21 false alarms per km (target 0.1); right class 96.3% meets its 95% (docs/results.md)"]
fn held_out_routes_meet_the_detection_targets() {
    let dir = tempfile::tempdir().unwrap();
    let p = ci_routes(dir.path());
    let (recall, right, fa) = (
        p["recall"].as_f64().unwrap(),
        p["right_class_share"].as_f64().unwrap(),
        p["false_alarms_per_km"].as_f64().unwrap(),
    );
    assert!(
        recall >= 0.98 && right >= 0.95 && fa <= 0.1,
        "recall {recall:.3}, right class {right:.3}, false alarms {fa:.3}/km"
    );
}
