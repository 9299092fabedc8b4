//! The demo run through the whole chain, and its alarms placed on its defects.

use super::*;

/// Run where an installed binary would be: outside the repository, so the demo scenario and
/// the model are the copies built into the binary.
#[test]
fn the_demo_runs_the_whole_chain() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let svc = service("demo");
    let o = Command::new(bin("axlewatch"))
        .args(["demo", "--out", out.to_str().unwrap()])
        .current_dir(dir.path())
        .env("AXLEWATCH__ICEORYX2__ALARM_SERVICE", &svc)
        .env(
            "AXLEWATCH__ICEORYX2__STATUS_SERVICE",
            format!("{svc}-status"),
        )
        .env(
            "AXLEWATCH__ICEORYX2__VEHICLE_SERVICE",
            format!("{svc}-vehicle"),
        )
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let n = journal_ids(&out.join("alarms.db")).len();
    assert!(n > 0);
    assert!(
        text.contains(&format!(
            "{n} alarms journalled, {n} received over iceoryx2"
        )),
        "{text}"
    );
    assert!(
        text.contains("recall") && text.contains("localisation p95"),
        "{text}"
    );
    let geo: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("alarms.geojson")).unwrap())
            .unwrap();
    assert_eq!(geo["features"].as_array().unwrap().len(), n);
    assert_eq!(
        std::fs::read_to_string(out.join("demo.toml")).unwrap(),
        std::fs::read_to_string(repo().join("simulator/scenarios/demo.toml")).unwrap(),
        "the built-in scenario is the repository's"
    );
    let png = std::fs::read(out.join("strip.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.truth.json")).unwrap())
            .unwrap();
    let defects = truth["defects"].as_array().unwrap();
    assert!(defects.len() >= 12);
    let states: BTreeSet<u64> = defects.iter().map(|d| d["tss"].as_u64().unwrap()).collect();
    assert_eq!(
        states,
        (2..=10).collect(),
        "every defect state in the demo run"
    );
}

/// A smoke test of the whole chain on the demo run, which the model and the alarm settings
/// were chosen on (so it grades nothing: the held-out figures are tests/routes.rs' and
/// docs/results.md's): alarms placed on the track where their defects are, most defects found.
#[test]
fn the_demo_replays_to_alarms_on_its_defects() {
    let dir = tempfile::tempdir().unwrap();
    let log = rendered(dir.path(), "simulator/scenarios/demo.toml");
    let svc = service("targets");
    let json = dir.path().join("replay.json");
    // With the track map render wrote beside the log: alarms placed on the track.
    let map = dir.path().join("run.route.geojson");
    let st = replay(
        &log,
        &svc,
        &dir.path().join("j.db"),
        &[
            "--json",
            json.to_str().unwrap(),
            "--route",
            map.to_str().unwrap(),
            "--route-start",
            "0",
        ],
    )
    .status()
    .unwrap();
    assert!(st.success());
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    common::assert_replay_records_valid(&doc, "replay --json");
    // Geo-tags: each alarm's lat/lon against the true position of the nearest point of its
    // defect (the rendered trajectory, interpolated by chainage). On the map only the
    // along-track error remains; on the GNSS fixes alone it would be metres.
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("run.truth.json")).unwrap())
            .unwrap();
    let traj: Vec<[f64; 3]> = truth["trajectory"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            [
                p[1].as_f64().unwrap(),
                p[2].as_f64().unwrap(),
                p[3].as_f64().unwrap(),
            ]
        })
        .collect();
    let true_at = |c: f64| {
        let k = traj.partition_point(|p| p[0] <= c).clamp(1, traj.len() - 1);
        let (a, b) = (traj[k - 1], traj[k]);
        let w = (c - a[0]) / (b[0] - a[0]).max(1e-9);
        (a[1] + w * (b[1] - a[1]), a[2] + w * (b[2] - a[2]))
    };
    let mut geo_err = Vec::new();
    for a in doc["alarms"].as_array().unwrap() {
        let c = a["chainage_m"].as_f64().unwrap();
        let rail = a["rail"].as_str().unwrap();
        let Some((nearest, along)) = truth["defects"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|d| d["rail"] == "both" || d["rail"] == rail)
            .map(|d| {
                let p = c.clamp(d["start_m"].as_f64().unwrap(), d["end_m"].as_f64().unwrap());
                (p, (c - p).abs())
            })
            .min_by(|x, y| x.1.total_cmp(&y.1))
            .filter(|(_, along)| *along < 2.0)
        else {
            continue; // a false alarm
        };
        let (lat, lon) = true_at(nearest);
        let (mlat, mlon) = axlewatch::route::metres_per_degree(lat);
        let e = ((a["lat"].as_f64().unwrap() - lat) * mlat)
            .hypot((a["lon"].as_f64().unwrap() - lon) * mlon);
        assert!(
            e <= along + 0.1,
            "alarm at {c:.2} m: {e:.2} m from its defect, {along:.2} m along"
        );
        geo_err.push(e);
    }
    geo_err.sort_by(f64::total_cmp);
    let geo_p95 = geo_err[((geo_err.len() as f64 * 0.95) as usize).min(geo_err.len() - 1)];
    assert!(
        geo_err.len() >= 10 && geo_p95 <= 1.0,
        "geo-tag error p95 {geo_p95:.2} m over {} alarms",
        geo_err.len()
    );
    let s = &doc["score"];
    let (recall, fa, loc) = (
        s["recall"].as_f64().unwrap(),
        s["false_alarms_per_km"].as_f64().unwrap(),
        s["localisation_p95_m"].as_f64().unwrap(),
    );
    assert!(
        recall >= 0.8 && fa <= 2.0 && loc <= 1.0,
        "recall {recall:.3}, false alarms {fa:.2}/km, localisation p95 {loc:.2} m"
    );
}
