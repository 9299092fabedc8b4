//! What a track engineer does with a journal: export its alarms (CSV, GeoJSON, KML, JSON
//! lines), record the crew's verdicts (`alarms ack`) and grade the alarms by them
//! (`eval-field`), through the command line as a user runs it.

mod common;

use axlewatch::alarm::{Alarm, Rail};
use axlewatch::coverage::{Inspection, Stretch};
use axlewatch::journal::Journal;
use common::bin;
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};

fn alarm(id: &str, tss: u8, route_chainage_m: f64) -> Alarm {
    Alarm {
        id: id.into(),
        time_utc: "2026-01-01T00:00:19.993Z".into(),
        time_s: 1_767_225_619.993,
        chainage_m: route_chainage_m - 1000.0,
        lat: 31.2 + route_chainage_m * 1e-5,
        lon: 121.4,
        position_sigma_m: 0.3,
        route_chainage_m: Some(route_chainage_m),
        route_rail: Some(Rail::Left),
        from_m: None,
        to_m: None,
        route_from_m: None,
        route_to_m: None,
        severity_db: Some(12.0),
        line: Some("M2".into()),
        track: Some("1".into()),
        km: Some(12.5 + route_chainage_m / 1000.0),
        revision: 0,
        speed_mps: 15.0,
        rail: Rail::Left,
        axles: vec![1, 2, 3],
        tss,
        class: axlewatch::TRACK_SERVICE_STATES[tss as usize - 1].into(),
        confidence: 0.9,
        probabilities: [0.01; 10],
        confirmations: 3,
        model: "test".into(),
        evidence: Vec::new(),
    }
}

fn axlewatch(db: &Path, args: &[&str]) -> Output {
    Command::new(bin("axlewatch"))
        .args(args)
        .arg("--db")
        .arg(db)
        .output()
        .unwrap()
}

fn ok(o: Output) -> String {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap()
}

#[test]
fn alarms_export_every_format_and_the_crews_verdicts_grade_them() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("alarms.db");
    {
        let mut j = Journal::open(&db).unwrap();
        for a in [
            alarm("run:L:1", 4, 1100.0),
            alarm("run:L:2", 4, 1200.0),
            alarm("run:L:3", 6, 1300.0),
        ] {
            j.commit(&a).unwrap();
        }
    }
    ok(axlewatch(
        &db,
        &["alarms", "ack", "run:L:1", "--as", "confirmed"],
    ));
    ok(axlewatch(
        &db,
        &[
            "alarms",
            "ack",
            "run:L:2",
            "--as",
            "false",
            "--note",
            "a weld, not a joint",
        ],
    ));
    // A second verdict on the same alarm: the latest counts.
    ok(axlewatch(
        &db,
        &["alarms", "ack", "run:L:1", "--as", "repaired"],
    ));
    let refused = axlewatch(&db, &["alarms", "ack", "run:L:9", "--as", "false"]);
    assert_eq!(refused.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&refused.stderr).contains("\"run:L:9\""));

    let csv = ok(axlewatch(&db, &["alarms", "--format", "csv"]));
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for col in [
        "id",
        "line",
        "track",
        "km",
        "route_chainage_m",
        "route_rail",
        "verdict",
    ] {
        assert!(header.contains(&col), "{col} in {header:?}");
    }
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 3, "{csv}");
    assert!(
        rows[0].starts_with("run:L:1,") && rows[0].contains(",repaired,"),
        "{}",
        rows[0]
    );
    assert!(
        rows[1].contains(",false,\"a weld, not a joint\","),
        "{}",
        rows[1]
    );

    let jsonl = ok(axlewatch(&db, &["alarms", "--format", "jsonl"]));
    // The export is the record, with the crew's verdict added.
    let export = db.with_extension("jsonl");
    std::fs::write(&export, &jsonl).unwrap();
    common::assert_records_valid(&export);
    let records: Vec<Value> = jsonl
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(records.len(), 3);
    assert_eq!(
        (&records[0]["km"], &records[0]["verdict"]),
        (&Value::from(13.6), &Value::from("repaired"))
    );
    assert!(records[2].get("verdict").is_none());

    let geojson: Value =
        serde_json::from_str(&ok(axlewatch(&db, &["alarms", "--format", "geojson"]))).unwrap();
    assert_eq!(geojson["features"].as_array().unwrap().len(), 3);
    assert_eq!(geojson["features"][1]["properties"]["verdict"], "false");

    let kml = ok(axlewatch(&db, &["alarms", "--format", "kml"]));
    assert_eq!(kml.matches("<Placemark>").count(), 3, "{kml}");
    assert!(
        kml.contains("<name>TSS4 rail joints, km 13.6000, left rail [repaired]</name>"),
        "{kml}"
    );

    let table = ok(axlewatch(&db, &["alarms"]));
    assert!(
        table.contains("13.6000") && table.contains("repaired"),
        "{table}"
    );

    let graded: Value =
        serde_json::from_str(&ok(axlewatch(&db, &["eval-field", "--format", "json"]))).unwrap();
    let joints = graded
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["class"] == "TSS4")
        .unwrap();
    assert_eq!(
        (&joints["alarms"], &joints["acknowledged"]),
        (&Value::from(2), &Value::from(2))
    );
    assert_eq!(
        (&joints["repaired"], &joints["false_alarms"]),
        (&Value::from(1), &Value::from(1))
    );
    assert_eq!(joints["precision"], 0.5);
    let welds = graded
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["class"] == "TSS6")
        .unwrap();
    assert_eq!(
        (&welds["acknowledged"], &welds["precision"]),
        (&Value::from(0), &Value::Null)
    );

    // What the runs inspected: the stretches, without verdict columns.
    {
        let mut j = Journal::open(&db).unwrap();
        for (from_m, to_m, state) in [
            (0.0, 420.0, Inspection::Inspected),
            (420.0, 450.0, Inspection::TooSlow),
        ] {
            j.commit_coverage(&Stretch {
                id: format!("run:coverage:L:{from_m}"),
                time_s: 1_767_225_700.0,
                rail: Rail::Left,
                from_m,
                to_m,
                state,
                route_from_m: Some(1000.0 + from_m),
                route_to_m: Some(1000.0 + to_m),
                route_rail: Some(Rail::Left),
                km_from: Some(13.5 + from_m / 1000.0),
                km_to: Some(13.5 + to_m / 1000.0),
                line: None,
                track: None,
            })
            .unwrap();
        }
    }
    let csv = ok(axlewatch(
        &db,
        &["alarms", "--target", "coverage", "--format", "csv"],
    ));
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(
        lines[0],
        "id,rail,from_m,to_m,state,route_rail,route_from_m,route_to_m,km_from,km_to"
    );
    assert_eq!(
        lines[2],
        "run:coverage:L:420,left,420,450,too_slow,left,1420,1450,13.92,13.95"
    );
    let table = ok(axlewatch(&db, &["alarms", "--target", "coverage"]));
    assert!(
        table.contains(
            "inspected: left 0.42 of 0.45 km (not: too slow 0.03 km); right 0.00 of 0.00 km"
        ),
        "{table}"
    );

    // Vehicle alarms have no place on the track: no map formats.
    let o = axlewatch(&db, &["alarms", "--target", "vehicle", "--format", "kml"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--format kml"));
    assert_eq!(
        ok(axlewatch(
            &db,
            &["alarms", "--target", "vehicle", "--format", "csv"]
        ))
        .lines()
        .count(),
        1
    );
}
