//! Real SocketCAN tests over vcan. This machine's kernel (and CI's) has no CAN, so the suite
//! re-runs itself inside a small QEMU VM with a stock Debian kernel (`tests/vcan/vm.sh`), booted
//! once; on a host that has vcan it runs directly. Where neither works the test FAILS saying
//! why; `AXLEWATCH_SKIP_VCAN=1` skips it and says so loudly.

mod common;
use common::{bin, repo};

use axlewatch::candump::{parse_line, LogReader};
use axlewatch::protocol::{decode, Frame};
use std::io::BufReader;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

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
}

struct Listener {
    child: Child,
}

impl Listener {
    fn start(log: &Path, idle_s: f64) -> Listener {
        let child = Command::new(bin("axlewatch"))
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
            .stdout(Stdio::piped())
            .spawn()
            .expect("start axlewatch listen");
        // Let it open the socket before anything is sent.
        std::thread::sleep(Duration::from_millis(1500));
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

fn inside() {
    let dir = repo().join("target/vcan-work");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let run = dir.join("run.log");
    common::render("simulator/scenarios/vcan.toml", &run);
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

    // 1a. axlewatch-sim play → the CAN source, real-time pace.
    let l = Listener::start(&dir.join("recv1.log"), 2.0);
    let st = Command::new(bin("axlewatch-sim"))
        .args(["play"])
        .arg(&run)
        .args(["--iface", "can0=vcan0", "--rate", "1.0"])
        .status()
        .unwrap();
    assert!(st.success(), "axlewatch-sim play");
    assert_all_received(&l.finish(), &blocks, "axlewatch-sim play");

    // 1b. canplayer (can-utils) → the CAN source.
    let l = Listener::start(&dir.join("recv2.log"), 2.0);
    let st = Command::new("canplayer")
        .arg("-I")
        .arg(&run)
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
        .args(["--iface", "can0=vcan0", "--rate", "1.0"])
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
        .args(["--iface", "can0=vcan0", "--rate", "1.0"])
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1000));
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
    let recv = std::fs::read_to_string(dir.join("recv3.log")).unwrap();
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
}
