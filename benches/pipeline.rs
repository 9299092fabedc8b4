//! End-to-end load: the whole pipeline (decode, fusion, streaming WPS, windows, DCNN, alarm
//! logic, journal) over a rendered run of 8 channels × 10240 Hz at 33 m/s, pinned to ONE core
//! (`taskset -c 0`), as a real-time factor (run duration ÷ processing time). Target ≥ 4.
//! Then the same run at the recording's pace (`--realtime`, one core, iceoryx2 on), for the
//! alarm latency from window close to publication: p50 and p99. Target p99 ≤ 50 ms. (As fast
//! as possible, latency would only measure how full the queues are.) The paced run uses
//! permissive alarm thresholds, for enough alarms to measure.
//!
//!     cargo bench --bench pipeline        (needs `taskset`, util-linux)

use std::path::Path;
use std::process::Command;

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let bin = root.join("target/release");
    let dir = tempfile::tempdir().expect("temp dir");
    let log = dir.path().join("load.log");
    let st = Command::new(bin.join("axlewatch-sim"))
        .args([
            "render",
            "simulator/scenarios/load.toml",
            "--quiet",
            "--out",
        ])
        .arg(&log)
        .current_dir(root)
        .status()
        .expect("axlewatch-sim (cargo build --release --workspace first)");
    assert!(st.success());
    let text = std::fs::read_to_string(&log).unwrap();
    let t = |l: &str| -> f64 { l[1..l.find(')').unwrap()].parse().unwrap() };
    let lines: Vec<&str> = text.lines().collect();
    let duration_s = t(lines[lines.len() - 1]) - t(lines[0]);
    let json = dir.path().join("replay.json");
    let svc = format!("axlewatch-bench/{}", std::process::id());
    for (cores, paced) in [("0", false), ("0,1", false), ("0", true)] {
        let mut c = Command::new("taskset");
        c.args(["-c", cores])
            .arg(bin.join("axlewatch"))
            .args(["replay", "--quiet", "--json"])
            .arg(&json)
            .arg("--journal")
            .arg(dir.path().join(format!("j{}{paced}.db", cores.len())))
            .arg(&log)
            .current_dir(root);
        if paced {
            // The latency is the pipeline's, whatever the thresholds: the permissive ones of
            // model v1's days (every class 0.5, 2 axles) give ~140 alarms to measure instead
            // of the default settings' ~7.
            c.arg("--realtime")
                .env("AXLEWATCH__ALARMS__MIN_CONFIRMATIONS", "2")
                .env(
                    "AXLEWATCH__ALARMS__MIN_CONFIDENCE",
                    "0.5,0.5,0.5,0.5,0.5,0.5,0.5,0.5,0.5,0.5",
                )
                .env("AXLEWATCH__ICEORYX2__ALARM_SERVICE", &svc)
                .env(
                    "AXLEWATCH__ICEORYX2__STATUS_SERVICE",
                    format!("{svc}-status"),
                )
                .env(
                    "AXLEWATCH__ICEORYX2__VEHICLE_SERVICE",
                    format!("{svc}-vehicle"),
                );
        } else {
            c.env("AXLEWATCH__ICEORYX2__ENABLED", "false");
        }
        let o = c.output().expect("taskset (util-linux)");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let doc: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let s = &doc["summary"];
        let secs = s["seconds"].as_f64().unwrap();
        if paced {
            println!(
                "cores {cores:<4} at the recording's pace: {} alarms, latency window close → published p50 {:.1} ms, p99 {:.1} ms; of it the journal commit (fsync) p50 {:.1} ms, p99 {:.1} ms",
                s["alarms"],
                s["alarm_latency_p50_ms"].as_f64().unwrap_or(f64::NAN),
                s["alarm_latency_p99_ms"].as_f64().unwrap_or(f64::NAN),
                s["journal_commit_p50_ms"].as_f64().unwrap_or(f64::NAN),
                s["journal_commit_p99_ms"].as_f64().unwrap_or(f64::NAN)
            );
        } else {
            println!(
                "cores {cores:<4} {} frames, {} windows classified, run {duration_s:.1} s processed in {secs:.1} s: real-time factor {:.2}",
                s["frames"], s["classified"], duration_s / secs
            );
        }
    }
}
