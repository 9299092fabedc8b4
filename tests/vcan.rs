//! Real SocketCAN tests over vcan. This machine's kernel (and CI's) has no CAN, so the suite
//! re-runs itself inside a small QEMU VM with a stock Debian kernel (`tests/vcan/vm.sh`), booted
//! once; on a host that has vcan it runs directly. Where neither works the test FAILS saying
//! why; `AXLEWATCH_SKIP_VCAN=1` skips it and says so loudly.

mod common;
#[path = "vcan/recording.rs"]
mod recording;
use common::{bin, repo};
use recording::replay_of_the_recording_is_the_live_run;

use axlewatch::candump::{parse_line, LogReader};
use axlewatch::protocol::{decode, Frame};
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn vcan_suite() {
    if std::env::var_os("AXLEWATCH_VCAN_INSIDE").is_some() {
        inside();
        return;
    }
    if std::env::var("AXLEWATCH_SKIP_VCAN").as_deref() == Ok("1") {
        eprintln!("\n*** SKIPPED: vcan tests skipped because AXLEWATCH_SKIP_VCAN=1 ***\n");
        return;
    }
    prepare();
    let exe = std::env::current_exe().unwrap();
    let status = Command::new(repo().join("tests/vcan/vm.sh"))
        .arg(&exe)
        .args([
            "--exact",
            "vcan_suite",
            "--nocapture",
            "--test-threads",
            "1",
        ])
        .env("RUST_BACKTRACE", "1")
        .status()
        .expect("cannot run tests/vcan/vm.sh");
    assert!(
        status.success(),
        "vcan suite failed (exit {:?}). It needs a host with the vcan module, or QEMU (qemu-system-x86, \
         busybox-static, can-utils via apt, root) to boot a VM with one; see tests/vcan/vm.sh. \
         To skip explicitly: AXLEWATCH_SKIP_VCAN=1",
        status.code()
    );
    replay_of_the_recording_is_the_live_run();
}

struct Listener {
    child: Child,
}

impl Listener {
    fn start(log: &Path, idle_s: f64) -> Listener {
        let mut child = Command::new(bin("axlewatch"))
            .args([
                "listen",
                "vcan0",
                "--idle-s",
                &idle_s.to_string(),
                "--max-s",
                "120",
                "--log",
            ])
            .arg(log)
            .env("RUST_LOG", "info")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start axlewatch listen");
        // Nothing is sent before its socket is open: under emulation starting it can take
        // longer than any fixed wait, and canplayer's first frames would go unheard.
        let (open_tx, open_rx) = std::sync::mpsc::channel();
        let stderr = child.stderr.take().expect("piped stderr");
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if line.contains("CAN interface open") {
                    let _ = open_tx.send(());
                }
                eprintln!("listen: {line}");
            }
        });
        open_rx
            .recv_timeout(Duration::from_secs(60))
            .expect("listen opened vcan0 within 60 s");
        Listener { child }
    }

    fn finish(self) -> serde_json::Value {
        let out = self.child.wait_with_output().expect("listen");
        assert!(out.status.success(), "listen failed");
        serde_json::from_slice(&out.stdout).expect("listen prints JSON")
    }
}

/// Frames of the rendered run that go on `can0`: (frame text, accel blocks per channel, last seq of ch 0).
fn can0_frames(log: &Path) -> (Vec<String>, [u64; 8], u16) {
    let mut frames = Vec::new();
    let mut blocks = [0u64; 8];
    let mut last0 = 0;
    for r in LogReader::new(BufReader::new(std::fs::File::open(log).unwrap()), "run") {
        let r = r.unwrap();
        if r.iface != "can0" {
            continue;
        }
        if let Ok(Frame::Accel(a)) = decode(&r.frame) {
            blocks[a.channel as usize] += 1;
            if a.channel == 0 {
                last0 = a.sequence;
            }
        }
        let line = axlewatch::candump::format_line(&r);
        frames.push(line.split(' ').nth(2).unwrap().to_string());
    }
    (frames, blocks, last0)
}

fn assert_all_received(report: &serde_json::Value, blocks: &[u64; 8], what: &str) {
    eprintln!("{what}: {report}");
    let src = &report["sources"][0];
    assert_eq!(src["dropped"], 0, "{what}: frames dropped");
    assert_eq!(report["decode_errors"]["wrong_length"], 0);
    assert_eq!(report["decode_errors"]["unknown_id"], 0);
    let accel = report["accel"].as_array().unwrap();
    assert_eq!(accel.len(), 4, "{what}: four channels on vcan0");
    for c in accel {
        let ch = c["channel"].as_u64().unwrap() as usize;
        assert_eq!(
            c["blocks"].as_u64().unwrap(),
            blocks[ch],
            "{what}: channel {ch} block count"
        );
        assert_eq!(c["gaps"], 0, "{what}: channel {ch} sequence gaps");
        assert_eq!(c["duplicates"], 0, "{what}: channel {ch} duplicates");
    }
}

/// Asks a child to stop as systemd would (SIGTERM).
fn sigterm(child: &Child) {
    let st = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .expect("kill (procps)");
    assert!(st.success(), "kill -TERM {}", child.id());
}

/// Shared with the VM through the repository.
fn work_dir() -> std::path::PathBuf {
    repo().join("target/vcan-work")
}

/// Before the VM boots, natively: the run to send and the offline replay to compare the live
/// daemon with (the model runs some 400x slower under emulation).
fn prepare() {
    let dir = work_dir();
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let run = dir.join("run.log");
    common::render("simulator/scenarios/vcan.toml", &run);
    let journal = tempfile::tempdir().unwrap();
    let st = Command::new(bin("axlewatch"))
        .args(["replay", "--quiet", "--json"])
        .arg(dir.join("replay.json"))
        .arg("--journal")
        .arg(journal.path().join("replay.db"))
        .arg(&run)
        .env("AXLEWATCH__ICEORYX2__ENABLED", "false")
        .status()
        .unwrap();
    assert!(st.success(), "axlewatch replay");
}

fn inside() {
    let dir = work_dir();
    let run = dir.join("run.log");
    assert!(run.exists(), "{} not prepared", run.display());
    let (frames, blocks, last0) = can0_frames(&run);
    let duration_s = {
        let lines: Vec<String> = std::fs::read_to_string(&run)
            .unwrap()
            .lines()
            .map(String::from)
            .collect();
        parse_line(lines.last().unwrap()).unwrap().time_s()
            - parse_line(&lines[0]).unwrap().time_s()
    };
    // 4 channels × 10240 Hz / 29 samples per block.
    let rate = blocks[..4].iter().sum::<u64>() as f64 / duration_s;
    assert!(
        (rate - 4.0 * 10240.0 / 29.0).abs() < 0.02 * rate,
        "nominal block rate, got {rate:.1}/s"
    );

    // The emulated VM can stall for a second or two: a listener's idle time leaves room for that.
    const IDLE_S: f64 = 5.0;

    // 1a. axlewatch-sim play → the CAN source, real-time pace.
    let l = Listener::start(&dir.join("recv1.log"), IDLE_S);
    let st = Command::new(bin("axlewatch-sim"))
        .args(["play"])
        .arg(&run)
        .args(["--map", "vcan0=can0", "--rate", "1.0"])
        .status()
        .unwrap();
    assert!(st.success(), "axlewatch-sim play");
    assert_all_received(&l.finish(), &blocks, "axlewatch-sim play");

    // 1b. canplayer (can-utils) → the CAN source. canplayer reads its log as it plays: from
    // the VM's tmpfs, as a read through 9p can stall it for longer than a listener waits.
    let local_run = std::env::temp_dir().join("axlewatch-canplayer.log");
    std::fs::copy(&run, &local_run).unwrap();
    let l = Listener::start(&dir.join("recv2.log"), IDLE_S);
    let st = Command::new("canplayer")
        .arg("-I")
        .arg(&local_run)
        .arg("vcan0=can0")
        .status()
        .expect("canplayer (can-utils)");
    assert!(st.success(), "canplayer");
    assert_all_received(&l.finish(), &blocks, "canplayer");

    // 2. axlewatch-sim play → candump -L gives back the original frames.
    // On the VM's tmpfs: writing through 9p is slow enough to make candump drop frames.
    let dump = std::env::temp_dir().join("axlewatch-candump.log");
    let mut cd = Command::new("candump")
        .args(["-L", "vcan0"])
        .stdout(std::fs::File::create(&dump).unwrap())
        .spawn()
        .expect("candump (can-utils)");
    std::thread::sleep(Duration::from_millis(1000));
    // Real-time pace: flat out, candump in the emulated VM cannot keep up (the kernel drops
    // frames at its socket, which is candump's limit, not ours).
    let st = Command::new(bin("axlewatch-sim"))
        .arg("play")
        .arg(&run)
        .args(["--map", "vcan0=can0", "--rate", "1.0"])
        .status()
        .unwrap();
    assert!(st.success());
    std::thread::sleep(Duration::from_millis(1500));
    let _ = cd.kill();
    let _ = cd.wait();
    let got: Vec<String> = std::fs::read_to_string(&dump)
        .unwrap()
        .lines()
        .map(|l| l.split(' ').nth(2).unwrap_or("").to_string())
        .collect();
    assert_eq!(got.len(), frames.len(), "candump saw every frame");
    if let Some(i) = (0..got.len()).find(|&i| got[i] != frames[i]) {
        panic!(
            "candump frame {i} differs: {:?} vs original {:?}",
            got[i], frames[i]
        );
    }

    // 3. The CAN source survives the interface going down and up, and resumes.
    let l = Listener::start(&dir.join("recv3.log"), 4.0);
    let mut player = Command::new(bin("axlewatch-sim"))
        .arg("play")
        .arg(&run)
        .args(["--map", "vcan0=can0", "--rate", "1.0"])
        .spawn()
        .unwrap();
    // The outage must fall inside the run: under emulation the player can take longer to start
    // than any fixed wait, and an interface taken down before its first frame shows no gap.
    // The listener's log grows once frames flow.
    let recv3 = dir.join("recv3.log");
    let flowing = Instant::now();
    while std::fs::metadata(&recv3).map_or(0, |m| m.len()) == 0 {
        assert!(
            flowing.elapsed() < Duration::from_secs(60),
            "no frame reached the listener within 60 s of starting the player"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    assert!(Command::new("ip")
        .args(["link", "set", "vcan0", "down"])
        .status()
        .unwrap()
        .success());
    std::thread::sleep(Duration::from_millis(500));
    assert!(Command::new("ip")
        .args(["link", "set", "vcan0", "up"])
        .status()
        .unwrap()
        .success());
    assert!(player.wait().unwrap().success());
    let report = l.finish();
    eprintln!("down/up: {report}");
    let src = &report["sources"][0];
    assert!(
        src["read_errors"].as_u64().unwrap() >= 1,
        "the outage was noticed"
    );
    assert!(
        src["opens"].as_u64().unwrap() >= 2,
        "the socket was reopened"
    );
    // Frames after the outage arrived: the last block of channel 0 is the run's last.
    let recv = std::fs::read_to_string(&recv3).unwrap();
    let last_seq = recv
        .lines()
        .rev()
        .filter_map(|l| parse_line(l).ok())
        .filter_map(|r| match decode(&r.frame) {
            Ok(Frame::Accel(a)) if a.channel == 0 => Some(a.sequence),
            _ => None,
        })
        .next();
    assert_eq!(
        last_seq,
        Some(last0),
        "reception resumed after the interface came back"
    );
    let gaps: u64 = report["accel"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["gaps"].as_u64().unwrap())
        .sum();
    assert!(gaps >= 1, "the outage shows as a sequence gap");

    daemon_over_vcan(&run);
}

/// Step 4, the whole chain live: `axlewatch-sim play` sends the run on vcan0/vcan1 at its own
/// pace, `axlewatch run` receives, records, windows, classifies, journals and publishes; after
/// SIGTERM it has received every frame and found the defects an offline replay of the same log
/// finds, and journal, JSON lines and subscriber hold the same alarms.
fn daemon_over_vcan(run: &Path) {
    let reference: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(work_dir().join("replay.json")).unwrap())
            .unwrap();
    common::assert_replay_records_valid(&reference, "replay --json");
    // SQLite's WAL needs shared memory maps, which the VM's 9p share of the repository lacks.
    let dir = &std::env::temp_dir().join("axlewatch-vcan-daemon");
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).unwrap();

    let config = dir.join("live.toml");
    std::fs::write(
        &config,
        format!(
            "[can]\ninterfaces = [\"vcan0\", \"vcan1\"]\n\
             # The emulated VM classifies slower than real time: room for the whole run.\n\
             queue_frames = 65536\n\
             record_dir = \"rec\"\n\
             [model]\npath = {:?}\n\
             [journal]\npath = \"live.db\"\n\
             [output]\nalarms_jsonl = \"live.jsonl\"\n\
             [iceoryx2]\nalarm_service = \"axlewatch-vcan/alarms\"\n\
             status_service = \"axlewatch-vcan/status\"\n\
             vehicle_service = \"axlewatch-vcan/vehicle\"\n",
            repo().join("models/axlewatch-compact.onnx")
        ),
    )
    .unwrap();
    // The Rust example subscriber (built by `cargo test`) receives what the daemon publishes.
    let sub = Command::new(bin("examples/subscriber"))
        .args(["axlewatch-vcan/alarms", "1024", "0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("start examples/subscriber");
    let t0 = Instant::now();
    let mut daemon = Command::new(bin("axlewatch"))
        .args(["run", "--max-s", "600", "--config"])
        .arg(&config)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start axlewatch run");
    // Ready once it says so (the model is loaded and the sockets are being opened).
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let stderr = daemon.stderr.take().unwrap();
    let log = std::thread::spawn(move || {
        use std::io::BufRead;
        let mut lines = Vec::new();
        for l in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            if l.contains("axlewatch running") {
                let _ = ready_tx.send(());
            }
            lines.push(l);
        }
        lines
    });
    if ready_rx.recv_timeout(Duration::from_secs(300)).is_err() {
        let _ = daemon.kill();
        panic!("axlewatch run not ready: {:?}", log.join().unwrap());
    }
    eprintln!("daemon ready after {:.1} s", t0.elapsed().as_secs_f64());
    std::thread::sleep(Duration::from_millis(1500));
    let t1 = std::time::Instant::now();
    let st = Command::new(bin("axlewatch-sim"))
        .arg("play")
        .arg(run)
        .args(["--iface", "vcan0", "--rate", "1.0"])
        .status()
        .unwrap();
    assert!(st.success(), "axlewatch-sim play");
    eprintln!("played in {:.1} s", t1.elapsed().as_secs_f64());
    std::thread::sleep(Duration::from_millis(2000));
    sigterm(&daemon);
    let out = daemon.wait_with_output().unwrap();
    let log = log.join().unwrap();
    assert!(out.status.success(), "axlewatch run: {log:?}");
    eprintln!("daemon done after {:.1} s", t1.elapsed().as_secs_f64());
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("run prints its summary ({e}): {log:?}"));
    eprintln!("live: {summary}");
    let expected = &reference["summary"];
    let n = |v: &serde_json::Value, k: &str| v[k].as_u64().unwrap();
    assert_eq!(
        n(&summary, "frames"),
        n(expected, "frames"),
        "every frame received"
    );
    // Which windows live closed, against the replay's, is step 5's check (channel by channel,
    // on the daemon's recording): the count alone cannot say, as live timing can move a
    // channel's first and last window either way.
    assert!(n(&summary, "windows") > 0, "{summary}");
    assert_eq!(
        n(&summary, "classified"),
        n(&summary, "windows"),
        "{summary}"
    );
    for key in ["lost_blocks", "decode_errors", "flagged_windows"] {
        assert_eq!(summary[key], 0, "{key}: {summary}");
    }

    // The alarms: those of the replay (same rail and class, located alike), each in the journal
    // and the JSON lines.
    // The log's track alarms (its coverage lines say what was inspected), every record as
    // the published schema has it.
    common::assert_records_valid(&dir.join("live.jsonl"));
    let live: Vec<serde_json::Value> = std::fs::read_to_string(dir.join("live.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|r| r["target"] == "track")
        .collect();
    // Each alarm is in the daemon's log too, with what a crew reads first.
    for a in &live {
        let (id, class) = (a["id"].as_str().unwrap(), a["class"].as_str().unwrap());
        assert!(
            log.iter().any(|l| l.contains(&format!("id={id}"))
                && l.contains(&format!("class={class}"))
                && ["rail=", "chainage_m=", "confidence="]
                    .iter()
                    .all(|k| l.contains(k))),
            "no log line of alarm {id} ({class}): {log:?}"
        );
    }
    let replayed = reference["alarms"].as_array().unwrap();
    assert!(
        !replayed.is_empty(),
        "the replay raises alarms: {reference}"
    );
    // For step 5, outside the VM: the daemon's recording of what it received. That replayed
    // must give these very alarms, class and all.
    std::fs::write(work_dir().join("live-summary.json"), summary.to_string()).unwrap();
    std::fs::copy(dir.join("live.jsonl"), work_dir().join("live.jsonl")).unwrap();
    let recordings: Vec<_> = std::fs::read_dir(dir.join("rec"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(
        recordings.len(),
        1,
        "one recording per start: {recordings:?}"
    );
    let name = recordings[0].file_name().unwrap().to_str().unwrap();
    assert!(!live.is_empty(), "no alarm live: {summary}");
    let run_id = live[0]["id"].as_str().unwrap();
    assert!(
        run_id.starts_with(name.trim_end_matches(".log")),
        "the recording {name} is named like the alarm ids ({run_id})"
    );
    std::fs::copy(&recordings[0], work_dir().join("live-record.log")).unwrap();
    // Against the rendered log's replay: the same defects found, on the same rail, within
    // 1 m — not the same alarms. Live, each sensor clock is mapped onto the receive times,
    // and in this emulated one-CPU VM the player, the sockets and the daemon share the CPU:
    // over a 3 s run the clock offsets settle on jittered receive times, which moved the
    // windows 4 cm in one CI run (flipping the model's near tie on the squat, TSS2 0.59 /
    // TSS9 0.32 replayed, TSS9 0.49 / TSS2 0.41 live) and 28 cm in another (which also
    // raised a TSS7 alarm, 0.94 on two axles, at 4.3 m on healthy track). On a real bus the
    // latency jitter is far below a millisecond; that the pipeline itself is the same is
    // step 5's exact check.
    for r in replayed {
        let found = live.iter().any(|a| {
            a["rail"] == r["rail"]
                && (a["chainage_m"].as_f64().unwrap() - r["chainage_m"].as_f64().unwrap()).abs()
                    < 1.0
        });
        assert!(found, "replay alarm {r} not raised live: {live:?}");
    }
    if live.len() != replayed.len() {
        eprintln!(
            "note: {} alarms live, {} replayed (the VM's timing): {live:?}",
            live.len(),
            replayed.len()
        );
    }
    let o = Command::new(bin("axlewatch"))
        .args(["alarms", "--format", "json", "--db"])
        .arg(dir.join("live.db"))
        .output()
        .unwrap();
    assert!(o.status.success());
    let journalled: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    common::assert_json_records_valid(journalled.as_array().unwrap(), "alarms --format json");
    let ids = |v: &[serde_json::Value]| -> std::collections::BTreeSet<String> {
        v.iter()
            .map(|a| a["id"].as_str().unwrap().to_string())
            .collect()
    };
    assert_eq!(
        ids(journalled.as_array().unwrap()),
        ids(&live),
        "journal = JSON lines"
    );
    // SIGTERM ends its wait; by now it has had every alarm for seconds.
    std::thread::sleep(Duration::from_millis(1000));
    sigterm(&sub);
    let received: Vec<serde_json::Value> =
        String::from_utf8(sub.wait_with_output().unwrap().stdout)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
    assert_eq!(
        ids(&received),
        ids(&live),
        "the subscriber got every alarm, nothing else"
    );
}
