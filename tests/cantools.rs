//! A decoder nobody here wrote agrees with ours: Python `cantools` with
//! `deploy/axlewatch.dbc` decodes rendered frames to the same physical values.

mod common;
use common::repo;

use axlewatch::candump::LogReader;
use axlewatch::protocol::{decode, Frame, ACCEL_SCALE_MPS2};
use serde_json::{json, Map, Value};
use std::io::{BufReader, Write};
use std::process::Command;

fn physical(f: &Frame) -> Value {
    let mut m = Map::new();
    let mut put = |k: &str, v: f64| {
        m.insert(k.to_string(), json!(v));
    };
    match f {
        Frame::Accel(a) => {
            put("Channel", a.channel as f64);
            put("Flags", a.flags as f64);
            put("Sequence", a.sequence as f64);
            put("TimestampUs", a.timestamp_us as f64);
            for (i, s) in a.samples.iter().enumerate() {
                put(&format!("Sample{i:02}"), *s as f64 * ACCEL_SCALE_MPS2);
            }
        }
        Frame::Status(s) => {
            put("Channel", s.channel as f64);
            put("Health", s.health as f64);
            put("SamplesPerFrame", s.samples_per_frame as f64);
            put("Sequence", s.sequence as f64);
            put("SampleRate", s.sample_rate_hz as f64);
            put("Range", s.range_mps2 as f64);
            put("TimestampUs", s.timestamp_us as f64);
            put("Uptime", s.uptime_s as f64);
        }
        Frame::Odometry(o) => {
            put("Distance", o.distance_mm as f64 / 1000.0);
            put("Speed", o.speed_mm_per_s as f64 / 1000.0);
            put("Reverse", (o.flags & 1) as f64);
            put("Slip", ((o.flags >> 1) & 1) as f64);
            put("Slide", ((o.flags >> 2) & 1) as f64);
            put("Sequence", o.sequence as f64);
            put("TimestampUs", o.timestamp_us as f64);
        }
        Frame::Gnss(g) => {
            put("Latitude", g.lat_e7 as f64 * 1e-7);
            put("Longitude", g.lon_e7 as f64 * 1e-7);
            put("UtcMs", g.utc_ms as f64);
            put("Fix", g.fix as f64);
            put("Hdop", g.hdop_e1 as f64 * 0.1);
            put("Satellites", g.satellites as f64);
            put("Sequence", g.sequence as f64);
        }
    }
    Value::Object(m)
}

#[test]
fn cantools_with_our_dbc_decodes_rendered_frames_to_the_same_values() {
    let repo = repo();
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("run.log");
    common::render("simulator/scenarios/vcan.toml", &log);
    let ours = dir.path().join("ours.jsonl");
    let mut w = std::fs::File::create(&ours).unwrap();
    let mut n = 0;
    for r in LogReader::new(
        BufReader::new(std::fs::File::open(&log).unwrap()),
        "run.log",
    ) {
        let r = r.unwrap();
        let f = decode(&r.frame).unwrap();
        writeln!(w, "{}", json!({"id": r.frame.id, "signals": physical(&f)})).unwrap();
        n += 1;
    }
    // 3 s: 8 channels × 353 blocks/s, 100 Hz odometry, 10 Hz GNSS, 1 Hz status.
    assert!(n > 8500, "{n} frames");
    let python = std::env::var("AXLEWATCH_PYTHON").unwrap_or_else(|_| "python3".into());
    let out = Command::new(&python)
        .arg(repo.join("tests/cantools_check.py"))
        .arg(repo.join("deploy/axlewatch.dbc"))
        .arg(&log)
        .arg(&ours)
        .output()
        .unwrap_or_else(|e| {
            panic!("cannot run {python}: {e} (scripts/test.sh sets up a venv with cantools)")
        });
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("{text}");
    assert!(
        !text.contains("No module named 'cantools'"),
        "cantools is not installed for {python}; scripts/test.sh installs it (pip install cantools)"
    );
    assert!(out.status.success(), "cantools disagrees:\n{text}");
}
