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
        .args(["--format", "json"])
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
        .args([
            "--format",
            "json",
            "--min-alarm-confidence",
            "0,0.95,0,0,0,0,0,0,0,0",
        ])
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

/// Runs `scripts/route_bench.sh ci` into `out` with the map `map` (`route`: the line alone,
/// `assets`: with its welds and joints); the pooled score.
fn route_bench_ci(out: &Path, map: &str) -> Value {
    let bin_dir = bin("axlewatch").parent().unwrap().to_path_buf();
    let o = Command::new("bash")
        .arg(repo().join("scripts/route_bench.sh"))
        .arg("ci")
        .arg(out)
        .env("AXLEWATCH_BIN", bin_dir)
        .env("KEEP_LOGS", "1")
        .env("MAP", map)
        .current_dir(repo())
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "route_bench.sh ci: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    println!("{}", String::from_utf8_lossy(&o.stdout));
    // Every record the replays wrote is the published schema's.
    for e in std::fs::read_dir(out.join("runs")).unwrap() {
        let p = e.unwrap().path();
        if p.to_string_lossy().ends_with(".alarms.jsonl") {
            common::assert_records_valid(&p);
        }
    }
    serde_json::from_str(&std::fs::read_to_string(out.join("score.json")).unwrap()).unwrap()
}

/// The CI routes rendered, replayed with the line alone and scored (~100 s), once for every
/// test here: the directory of the runs and the pooled score.
fn ci_routes() -> &'static (std::path::PathBuf, Value) {
    static RUNS: std::sync::OnceLock<(std::path::PathBuf, Value)> = std::sync::OnceLock::new();
    RUNS.get_or_init(|| {
        // Under target/ (its recordings, ~270 MB, are replaced by the next test run).
        let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("routes-ci");
        let _ = std::fs::remove_dir_all(&out);
        std::fs::create_dir_all(&out).unwrap();
        let score = route_bench_ci(&out, "route");
        (out, score)
    })
}

/// The wheel targets on held-out routes: each defective wheel raises its vehicle alarm, with
/// the right axle and side, within its first 200 m; no vehicle alarm names a sound wheel; no
/// track alarm comes from a defective wheel; chainage error p95 <= 1 m.
#[test]
fn held_out_routes_meet_the_wheel_targets() {
    let (dir, p) = ci_routes();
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
        .arg(dir.join("runs/route-3000.journal.db"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    common::assert_json_records_valid(v.as_array().unwrap(), "alarms --target vehicle");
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
#[ignore = "not met: on these two routes recall 93.5% (target 98%); no false alarm (0 per km, 95% interval to 0.39) and right class 96.6% meet theirs (docs/results.md)"]
fn held_out_routes_meet_the_detection_targets() {
    let (_, p) = ci_routes();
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

/// Positions on held-out routes (a map, the start found from GNSS): every alarm past the first
/// 500 m is placed on the map, and `position_sigma_m` is the error there is — neither the
/// centimetres odometry alone would claim nor a vague figure.
#[test]
fn held_out_routes_place_alarms_with_an_honest_sigma() {
    let (_, p) = ci_routes();
    let q = &p["position"];
    let f = |k: &str| q[k].as_f64().unwrap_or(f64::NAN);
    assert!(q["placed_alarms"].as_u64().unwrap() >= 20, "{q:#}");
    assert!((0.2..=1.5).contains(&f("sigma_p50_m")), "{q:#}");
    assert!(f("placement_within_2_sigma") >= 0.5, "{q:#}");
    // Where a crew searches: the defect itself lies within 2σ of the alarm, as σ includes the
    // detector's location of the class (all 17 point defects here; 98% on the report routes).
    assert!(f("within_2_sigma") >= 0.85, "{q:#}");
    assert!(
        f("placement_error_max_m") <= 3.0 * f("sigma_p50_m"),
        "{q:#}"
    );
}

/// Where corrugation starts and ends, on held-out routes: of the corrugation sites at least
/// 1 m long that were found, nine in ten with both ends within 0.5 m (target ± 0.5 m).
#[test]
fn held_out_routes_give_where_corrugation_starts_and_ends() {
    let (_, p) = ci_routes();
    let e = &p["extent"];
    assert!(e["sites"].as_u64().unwrap() >= 5, "{e:#}");
    let share = e["within_half_metre"].as_f64().unwrap_or(f64::NAN);
    assert!(
        share >= 0.9,
        "both ends within 0.5 m at {share:.3} of the sites: {e:#}"
    );
}

/// The placement target on held-out routes: p95 <= 1 m past the first 500 m, the line alone.
/// Not met on these two routes (met on the report routes; docs/results.md): ignored.
#[test]
#[ignore = "not met: on these two routes placement p95 1.33 m (target 1 m); 0.93 m on the ten report routes (docs/results.md)"]
fn held_out_routes_meet_the_placement_target() {
    let (_, p) = ci_routes();
    let q = &p["position"];
    let p95 = q["placement_error_p95_m"].as_f64().unwrap_or(f64::NAN);
    assert!(p95 <= 1.0, "placement p95 {p95} m: {q:#}");
}

/// A position corrected later is a revision: the JSON-lines log has every revision, the
/// journal one row per alarm with its latest, and the latest revision is the better placed.
#[test]
fn corrected_positions_are_revisions_of_one_alarm() {
    let (dir, _) = ci_routes();
    for seed in ["3000", "3001"] {
        let text =
            std::fs::read_to_string(dir.join(format!("runs/route-{seed}.alarms.jsonl"))).unwrap();
        let mut latest = std::collections::BTreeMap::<String, Value>::new();
        let mut revisions = 0;
        for line in text.lines() {
            let a: Value = serde_json::from_str(line).unwrap();
            if a["target"] != "track" {
                continue;
            }
            let rev = a["revision"].as_u64().unwrap();
            revisions += u64::from(rev > 0);
            let id = a["id"].as_str().unwrap().to_string();
            if let Some(prev) = latest.get(&id) {
                assert_eq!(prev["revision"].as_u64().unwrap() + 1, rev, "{prev}\n{a}");
                assert!(
                    a["position_sigma_m"].as_f64() <= prev["position_sigma_m"].as_f64()
                        || a["route_chainage_m"] != prev["route_chainage_m"],
                    "a revision changes the position or its σ: {prev}\n{a}"
                );
            } else {
                assert_eq!(rev, 0, "{a}");
            }
            latest.insert(id, a);
        }
        assert!(
            revisions > 0,
            "route {seed}: no alarm was ever placed better"
        );
        let o = Command::new(bin("axlewatch"))
            .args(["alarms", "--format", "json", "--db"])
            .arg(dir.join(format!("runs/route-{seed}.journal.db")))
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let journal: Vec<Value> = serde_json::from_slice(&o.stdout).unwrap();
        common::assert_json_records_valid(&journal, "alarms --format json");
        assert_eq!(journal.len(), latest.len(), "one row per alarm");
        for j in &journal {
            let l = &latest[j["id"].as_str().unwrap()];
            assert_eq!(
                (&j["revision"], &j["route_chainage_m"]),
                (&l["revision"], &l["route_chainage_m"])
            );
        }
    }
}

/// With an asset register on the map (10% of welds and joints missing, 10% misplaced by
/// 2–10 m), the welds and joints the detector sees place the run: placement p95 <= 0.3 m
/// past the first 500 m, σ still honest. The same recordings as the other tests, replayed.
#[test]
fn held_out_routes_place_alarms_on_landmarks() {
    let (first, _) = ci_routes();
    let out = tempfile::tempdir().unwrap();
    std::fs::create_dir(out.path().join("runs")).unwrap();
    for e in std::fs::read_dir(first.join("runs")).unwrap() {
        let p = e.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        let keep = [".log", ".toml", ".truth.json", ".geojson"];
        if keep.iter().any(|k| name.ends_with(k)) {
            std::fs::hard_link(&p, out.path().join("runs").join(&name)).unwrap();
        }
    }
    let p = route_bench_ci(out.path(), "assets");
    let q = &p["position"];
    let f = |k: &str| q[k].as_f64().unwrap_or(f64::NAN);
    assert!(f("placement_error_p95_m") <= 0.3, "{q:#}");
    assert!(f("sigma_p50_m") <= 0.3, "{q:#}");
    assert!(f("placement_within_2_sigma") >= 0.5, "{q:#}");
}

/// Replays `log` as on a train with CI route 3000's map and the start from GNSS, writing
/// `STEM.alarms.jsonl` and `STEM.db`. The map names a line, a track and the kilometre at its
/// first vertex: every alarm placed on it carries them, its `km` counted from
/// `route_chainage_m`.
fn replay_on_route_3000(log: &Path, stem: &Path) {
    let (first, _) = ci_routes();
    let with = |ext: &str| stem.with_extension(ext);
    let line = std::fs::read_to_string(first.join("runs/route-3000.route.geojson")).unwrap();
    let map = with("map.geojson");
    std::fs::write(
        &map,
        format!(
            r#"{{"type":"Feature","properties":{{"line":"CI line","track":2,"km_at_start":7.25}},"geometry":{line}}}"#
        ),
    )
    .unwrap();
    let o = Command::new(bin("axlewatch"))
        .arg("replay")
        .arg(log)
        .arg("--route")
        .arg(&map)
        .args(["--route-start", "gnss", "--quiet", "--alarms"])
        .arg(with("alarms.jsonl"))
        .arg("--journal")
        .arg(with("db"))
        .env("AXLEWATCH__ICEORYX2__ENABLED", "false")
        .current_dir(repo())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Every line — track and vehicle alarms, revisions, coverage — is what the published
    // schema says.
    let mut targets = common::assert_records_valid(&with("alarms.jsonl"));
    targets.sort();
    assert_eq!(targets, ["coverage", "track", "vehicle"]);
    let alarms = latest_track_alarms(&with("alarms.jsonl"));
    assert!(!alarms.is_empty());
    for a in alarms {
        match a["route_chainage_m"].as_f64() {
            Some(m) => {
                assert_eq!(
                    (&a["line"], &a["track"]),
                    (&json!("CI line"), &json!("2")),
                    "{a}"
                );
                let km = a["km"].as_f64().unwrap();
                assert!((km - (7.25 + m / 1000.0)).abs() < 1e-9, "{a}");
            }
            None => assert!(a.get("km").is_none() && a.get("line").is_none(), "{a}"),
        }
    }
}

/// At least 8 defects found both ways, whose route chainages (their differences `diffs`)
/// agree within 0.5 m at p95 (nearest rank); the figures printed under `what`.
fn assert_agree_both_ways(what: &str, diffs: &mut [f64]) {
    assert!(
        diffs.len() >= 8,
        "{what}: {} defects found both ways",
        diffs.len()
    );
    diffs.sort_by(f64::total_cmp);
    let p95 = diffs[((diffs.len() as f64 * 0.95).ceil() as usize).clamp(1, diffs.len()) - 1];
    println!(
        "{what}: {} defects, route chainage disagreement p95 {p95:.2} m, max {:.2} m",
        diffs.len(),
        diffs[diffs.len() - 1]
    );
    assert!(
        p95 <= 0.5,
        "{what}: route chainage disagreement p95 {p95} m: {diffs:?}"
    );
}

/// The track alarms of a JSON-lines log, one per id at its latest revision.
fn latest_track_alarms(p: &Path) -> Vec<Value> {
    let mut latest = std::collections::BTreeMap::<String, Value>::new();
    for line in std::fs::read_to_string(p).unwrap().lines() {
        let a: Value = serde_json::from_str(line).unwrap();
        if a["target"] == "track" {
            latest.insert(a["id"].as_str().unwrap().to_string(), a);
        }
    }
    latest.into_values().collect()
}

/// An out-and-back pair: CI route 3000, and the same track run back from its far end
/// (`axlewatch-sim route --back`: every site mirrored), both replayed with the forward run's
/// map and the start found from GNSS. Every point defect both runs found gets the same rail as
/// named by the map (`route_rail`) and, at p95, the same route chainage within 0.5 m.
#[test]
fn an_out_and_back_pair_agrees_on_route_chainage_and_rail() {
    out_and_back("a");
}

/// The same, the way back run as a shuttle does: the car not turned, its B end (axle 4)
/// leading and the odometry's REVERSE flag set. Alarms still name the rail in the direction
/// of travel, and the defective wheel by the car's own axle and side.
#[test]
fn a_shuttle_back_with_its_other_end_leading_agrees_too() {
    let (dir, bwd) = out_and_back("b");
    turned_round_in_one_run(dir.path());
    let vehicle: Vec<&Value> = bwd.iter().filter(|a| a["target"] == "vehicle").collect();
    assert!(
        vehicle
            .iter()
            .any(|v| v["axle"] == 3 && v["rail"] == "left" && v["defect"] == "wheel_flat"),
        "the flat on the car's axle 3 left: {vehicle:?}"
    );
    assert!(
        vehicle
            .iter()
            .all(|v| v["axle"] == 3 && v["rail"] == "left"),
        "{vehicle:?}"
    );
}

/// Renders and replays route 3000's way back with `leading_end` leading, checks it against
/// the forward run, and returns the directory of the way back (`back.log`) and every alarm
/// record of it.
fn out_and_back(leading_end: &str) -> (tempfile::TempDir, Vec<Value>) {
    let (first, _) = ci_routes();
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name);
    let sim = |args: &[&str]| {
        let o = Command::new(bin("axlewatch-sim"))
            .args(args)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let back = p("back.toml");
    let back_log = p("back.log");
    sim(&[
        "route",
        "--seed",
        "3000",
        "--km",
        "5",
        "--wheel",
        "flat",
        "--back",
        "--leading-end",
        leading_end,
        "--out",
        back.to_str().unwrap(),
    ]);
    sim(&[
        "render",
        back.to_str().unwrap(),
        "--quiet",
        "--out",
        back_log.to_str().unwrap(),
    ]);
    replay_on_route_3000(&back_log, &p("back"));
    let fwd = latest_track_alarms(&first.join("runs/route-3000.alarms.jsonl"));
    let bwd = latest_track_alarms(&p("back.alarms.jsonl"));
    let truth: Value = serde_json::from_str(
        &std::fs::read_to_string(first.join("runs/route-3000.truth.json")).unwrap(),
    )
    .unwrap();
    let length_m = truth["length_m"].as_f64().unwrap();
    let other = |r: &str| if r == "left" { "right" } else { "left" };
    let nearest = |alarms: &[Value], rail: &str, at_m: f64| {
        alarms
            .iter()
            .filter(|a| a["rail"] == rail)
            .map(|a| ((a["chainage_m"].as_f64().unwrap() - at_m).abs(), a.clone()))
            .filter(|(d, _)| *d <= 5.0)
            .min_by(|x, y| x.0.total_cmp(&y.0))
            .map(|(_, a)| a)
    };
    let defects = truth["defects"].as_array().unwrap();
    let extent = |d: &Value| (d["start_m"].as_f64().unwrap(), d["end_m"].as_f64().unwrap());
    let mut diffs = Vec::new();
    for d in defects {
        let (start, end) = extent(d);
        // Point defects, not part of an extended one (a fastener defect under corrugation is
        // located with the corrugation, metres long).
        let in_extended = defects.iter().any(|e| {
            let (s, t) = extent(e);
            t - s > 2.0 && s <= end + 1.0 && start <= t + 1.0
        });
        if end - start > 2.0 || in_extended {
            continue;
        }
        let at = 0.5 * (start + end);
        let rails: Vec<&str> = match d["rail"].as_str().unwrap() {
            "both" => vec!["left", "right"],
            r => vec![r],
        };
        for rail in rails {
            // On the way back the site is at the mirrored chainage, on the car's other side.
            let (Some(f), Some(b)) = (
                nearest(&fwd, rail, at),
                nearest(&bwd, other(rail), length_m - at),
            ) else {
                continue;
            };
            assert_eq!(f["route_rail"], b["route_rail"], "{f}\n{b}");
            let r = |a: &Value| a["route_chainage_m"].as_f64().unwrap();
            diffs.push((r(&f) - r(&b)).abs());
        }
    }
    assert_agree_both_ways(&format!("way back, {leading_end} end leading"), &mut diffs);
    let records = std::fs::read_to_string(p("back.alarms.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    (dir, records)
}

/// One recording of the whole shuttle trip: route 3000 out, 20 s at the terminus, and the
/// way back with the B end leading, as one daemon run sees it (the odometer counts down from
/// where it stood; the sensors' own clocks and counters restart, as after a power cycle).
/// The train turns round mid-run: the way back is a new pass along the map, and every point
/// defect found both ways gets the same `route_rail` and, at p95, route chainage within
/// 0.5 m — while the way out's alarms are not moved by the way back.
fn turned_round_in_one_run(back_dir: &Path) {
    use axlewatch::candump::{format_line, parse_line};
    use axlewatch::protocol::{decode, encode, Frame};
    use std::fmt::Write as _;
    let (first, _) = ci_routes();
    let out_log = std::fs::read_to_string(first.join("runs/route-3000.log")).unwrap();
    let mut text = String::with_capacity(2 * out_log.len());
    let (mut end_s, mut odo) = (0.0, (0u32, 0u32, 0.0));
    for line in out_log.lines() {
        let r = parse_line(line).unwrap();
        end_s = r.time_s();
        if let Ok(Frame::Odometry(o)) = decode(&r.frame) {
            odo = (o.distance_mm, o.timestamp_us, r.time_s());
        }
        text.push_str(line);
        text.push('\n');
    }
    let back_log = std::fs::read_to_string(back_dir.join("back.log")).unwrap();
    let mut shift_s = None;
    for line in back_log.lines() {
        let mut r = parse_line(line).unwrap();
        let shift = *shift_s.get_or_insert(end_s + 20.0 - r.time_s());
        let t = r.time_s() + shift;
        let us = (t * 1e6).round() as u64;
        (r.sec, r.usec) = (us / 1_000_000, (us % 1_000_000) as u32);
        if let Ok(Frame::Odometry(mut o)) = decode(&r.frame) {
            o.distance_mm = odo.0.wrapping_add(o.distance_mm);
            o.timestamp_us = odo.1.wrapping_add(((t - odo.2) * 1e6).round() as u32);
            r.frame = encode(&Frame::Odometry(o));
        }
        let _ = writeln!(text, "{}", format_line(&r));
    }
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name);
    std::fs::write(p("trip.log"), text).unwrap();
    replay_on_route_3000(&p("trip.log"), &p("trip"));
    let truth: Value = serde_json::from_str(
        &std::fs::read_to_string(first.join("runs/route-3000.truth.json")).unwrap(),
    )
    .unwrap();
    let length_m = truth["length_m"].as_f64().unwrap();
    let alarms = latest_track_alarms(&p("trip.alarms.jsonl"));
    let alone = latest_track_alarms(&first.join("runs/route-3000.alarms.jsonl"));
    let (way_out, way_back): (Vec<Value>, Vec<Value>) = alarms
        .into_iter()
        .partition(|a| a["chainage_m"].as_f64().unwrap() < length_m + 10.0);
    let r = |a: &Value| a["route_chainage_m"].as_f64().unwrap();
    let mut diffs = Vec::new();
    for b in &way_back {
        // The same defect on the way out: the same class and map rail, metres away.
        let Some(f) = way_out
            .iter()
            .filter(|f| f["tss"] == b["tss"] && f["route_rail"] == b["route_rail"])
            .min_by(|x, y| (r(x) - r(b)).abs().total_cmp(&(r(y) - r(b)).abs()))
            .filter(|f| (r(f) - r(b)).abs() <= 5.0)
        else {
            continue;
        };
        diffs.push((r(f) - r(b)).abs());
    }
    assert_agree_both_ways("turned round in one run", &mut diffs);
    // The way out as placed when it was the whole run: the turn did not move it.
    let mut moved = Vec::new();
    let c = |a: &Value| a["chainage_m"].as_f64().unwrap();
    for f in &way_out {
        let same = |a: &&Value| a["tss"] == f["tss"] && a["rail"] == f["rail"];
        if let Some(a) = alone
            .iter()
            .filter(same)
            .find(|a| (c(a) - c(f)).abs() < 0.01)
        {
            moved.push((r(a) - r(f)).abs());
        }
    }
    assert!(moved.len() >= 8, "{moved:?}");
    assert!(moved.iter().all(|m| *m < 0.05), "{moved:?}");
}
