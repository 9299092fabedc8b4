//! What the daemon received live, checked after the fact: its recording replayed offline
//! gives the live run's windows and alarms, and the windows it closed are the rendered run's.

use super::*;

/// Step 5, natively after the VM: the daemon's recording of what it received (`can.record_dir`)
/// replayed offline gives the live run's windows and alarms. Not bit for bit: the emulated CPU
/// and this one may take different SIMD paths in the FFT and the model.
pub(super) fn replay_of_the_recording_is_the_live_run() {
    let dir = work_dir();
    let journal = tempfile::tempdir().unwrap();
    let st = Command::new(bin("axlewatch"))
        .args(["replay", "--quiet", "--json"])
        .arg(dir.join("record-replay.json"))
        .arg("--journal")
        .arg(journal.path().join("replay.db"))
        .arg(dir.join("live-record.log"))
        .env("AXLEWATCH__ICEORYX2__ENABLED", "false")
        .status()
        .unwrap();
    assert!(st.success(), "axlewatch replay of the recording");
    let replay: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("record-replay.json")).unwrap())
            .unwrap();
    common::assert_replay_records_valid(&replay, "replay --json of the recording");
    common::assert_journal_valid(&journal.path().join("replay.db"));
    let live_summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("live-summary.json")).unwrap())
            .unwrap();
    live_windows_are_the_rendered_runs(&dir, &live_summary);
    for key in ["frames", "windows", "classified"] {
        assert_eq!(
            replay["summary"][key], live_summary[key],
            "{key}: replay of the recording {}\nlive {live_summary}",
            replay["summary"]
        );
    }
    let sorted = |mut v: Vec<serde_json::Value>| {
        v.sort_by(|a, b| {
            let k =
                |x: &serde_json::Value| (x["rail"].to_string(), x["chainage_m"].as_f64().unwrap());
            k(a).partial_cmp(&k(b)).unwrap()
        });
        v
    };
    let live = sorted(
        std::fs::read_to_string(dir.join("live.jsonl"))
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
            .filter(|r| r["target"] == "track")
            .collect(),
    );
    let replayed = sorted(replay["alarms"].as_array().unwrap().clone());
    assert_eq!(
        live.len(),
        replayed.len(),
        "live {live:?}\nreplay {replayed:?}"
    );
    let near = |a: &serde_json::Value, b: &serde_json::Value, key: &str, tol: f64| {
        (a[key].as_f64().unwrap() - b[key].as_f64().unwrap()).abs() <= tol
    };
    for (l, r) in live.iter().zip(&replayed) {
        let same = ["rail", "tss", "class", "axles", "confirmations", "time_utc"]
            .iter()
            .all(|k| l[k] == r[k])
            && near(l, r, "chainage_m", 1e-3)
            && near(l, r, "lat", 1e-8)
            && near(l, r, "lon", 1e-8)
            && near(l, r, "time_s", 1e-6)
            && near(l, r, "speed_mps", 1e-6)
            && (0..10).all(|i| {
                (l["probabilities"][i].as_f64().unwrap() - r["probabilities"][i].as_f64().unwrap())
                    .abs()
                    <= 1e-3
            });
        assert!(same, "live {l}\nreplay of the recording {r}");
    }
}

/// Window indices per channel (`axlewatch features` of a log).
fn windows_per_channel(log: &Path) -> std::collections::BTreeMap<u64, Vec<u64>> {
    let out = tempfile::tempdir().unwrap();
    let index = common::features_index(log, out.path(), &[]);
    let mut per = std::collections::BTreeMap::<u64, Vec<u64>>::new();
    for w in index["windows"].as_array().unwrap() {
        per.entry(w["channel"].as_u64().unwrap())
            .or_default()
            .push(w["window"].as_u64().unwrap());
    }
    per
}

/// The windows the daemon closed live (those of its recording, which step 5 shows is the live
/// run) against those of the rendered log, channel by channel. Each sensor clock is mapped onto
/// the receive times taking the least latency seen as none, so a stream's extra latency
/// against the odometry's (here: the VM's scheduling of the player, the two buses and the
/// daemon) moves its samples by speed × latency, 2 cm per ms at 20 m/s. Windows are fixed in
/// chainage; a channel's first is the first to begin at or after its first sample and its last
/// closes once a sample passes its end, so that shift can gain or lose one window at either
/// end of a channel, never one in between. Shifting one bus's accelerometer frames of the
/// rendered log by -20 to +40 ms gives 114 to 124 windows against its 120.
fn live_windows_are_the_rendered_runs(dir: &Path, summary: &serde_json::Value) {
    let rendered = windows_per_channel(&dir.join("run.log"));
    let live = windows_per_channel(&dir.join("live-record.log"));
    let total: usize = live.values().map(Vec::len).sum();
    assert_eq!(
        total as u64,
        summary["windows"].as_u64().unwrap(),
        "the recording's windows are those closed live: {summary}"
    );
    assert_eq!(
        rendered.keys().collect::<Vec<_>>(),
        live.keys().collect::<Vec<_>>(),
        "channels"
    );
    for (ch, r) in &rendered {
        let l = &live[ch];
        let contiguous = |v: &[u64]| v.windows(2).all(|p| p[1] == p[0] + 1);
        assert!(
            contiguous(r) && contiguous(l),
            "channel {ch}: rendered {r:?}, live {l:?}"
        );
        let ends = |v: &[u64]| (v[0] as i64, *v.last().unwrap() as i64);
        let ((r0, r1), (l0, l1)) = (ends(r), ends(l));
        assert!(
            (l0 - r0).abs() <= 1 && (l1 - r1).abs() <= 1,
            "channel {ch}: live windows {l0}..={l1}, rendered {r0}..={r1}"
        );
    }
}
