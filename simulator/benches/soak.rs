//! Soak: about one hour of simulated running (`simulator/scenarios/soak.toml`, 52 km, 8
//! channels) fast-forwarded through the daemon's pipeline (the same `pipeline::run` as
//! `axlewatch run` and `replay`: journal, iceoryx2 with a subscriber, alarm logic), the
//! frames rendered on the fly. Reports the process's resident memory after warm-up and its
//! growth to the end (target < 2 MB), and checks that no window was dropped and no alarm lost.
//!
//!     cargo bench -p axlewatch-sim --bench soak      (~15 min on 2 cores)

use axlewatch::bus;
use axlewatch::config::Settings;
use axlewatch::journal::Journal;
use axlewatch::model::Classifier;
use axlewatch::pipeline::{self, Counters, Sinks};
use axlewatch_sim::geo::route_of_track;
use axlewatch_sim::render::{Renderer, SensorErrors};
use axlewatch_sim::scenario::Scenario;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Resident set size of this process, kB.
fn rss_kb() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        })
        .unwrap_or(0)
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let scenario = Scenario::from_file(&root.join("simulator/scenarios/soak.toml")).unwrap();
    let route = route_of_track(&scenario.track).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut settings = Settings::load(None).unwrap();
    settings.model.path = root.join("models/axlewatch-compact.onnx");
    settings.journal.path = dir.path().join("soak.db");
    let svc = format!("axlewatch-soak/{}", std::process::id());
    settings.iceoryx2.alarm_service = svc.clone();
    settings.iceoryx2.status_service = format!("{svc}-status");
    settings.iceoryx2.vehicle_service = format!("{svc}-vehicle");
    let bus_settings = bus::ServiceSettings {
        alarm_service: settings.iceoryx2.alarm_service.clone(),
        status_service: settings.iceoryx2.status_service.clone(),
        vehicle_service: settings.iceoryx2.vehicle_service.clone(),
        subscriber_buffer: settings.iceoryx2.subscriber_buffer,
        root_path: settings.iceoryx2.root_path.clone(),
    };
    let classifier = Classifier::open(&settings.model.path).unwrap();

    // The subscriber: counts what it receives until told to stop.
    let done = Arc::new(AtomicBool::new(false));
    let received = Arc::new(AtomicU64::new(0));
    let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel(1);
    let subscriber = {
        let (done, received, svc) = (done.clone(), received.clone(), bus_settings.clone());
        std::thread::spawn(move || {
            let node = bus::node("axlewatch-soak-subscriber", &svc.root_path).unwrap();
            let sub = bus::alarm_service(&node, &svc)
                .unwrap()
                .subscriber_builder()
                .buffer_size(svc.subscriber_buffer)
                .create()
                .unwrap();
            ready_tx.send(()).unwrap();
            loop {
                let finished = done.load(Ordering::Acquire);
                while let Some(_s) = sub.receive().unwrap() {
                    received.fetch_add(1, Ordering::Relaxed);
                }
                if finished {
                    break;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
        })
    };
    ready_rx.recv().unwrap();

    // Memory samples: (simulated s, RSS kB, harness kB), once per wall second. The harness's
    // own growth — the renderer keeps the true trajectory (32 B every 0.1 s) for truth
    // files — is not the daemon's and is reported apart.
    // Also the windows in flight between the feature and classifier stages (each holds
    // 128 KiB of features).
    let sim_s = Arc::new(AtomicU64::new(0));
    let harness_b = Arc::new(AtomicU64::new(0));
    let counters = Arc::new(Counters::default());
    let samples = Arc::new(std::sync::Mutex::new(Vec::<(f64, u64, u64)>::new()));
    let in_flight = Arc::new(std::sync::Mutex::new(Vec::<u64>::new()));
    let sampler = {
        let (done, sim_s, harness_b, samples, counters, in_flight) = (
            done.clone(),
            sim_s.clone(),
            harness_b.clone(),
            samples.clone(),
            counters.clone(),
            in_flight.clone(),
        );
        std::thread::spawn(move || {
            while !done.load(Ordering::Acquire) {
                let t = f64::from_bits(sim_s.load(Ordering::Relaxed));
                let h = harness_b.load(Ordering::Relaxed) / 1024;
                let rss = rss_kb();
                samples.lock().unwrap().push((t, rss, h));
                let made = counters.windows.load(Ordering::Relaxed);
                let done_w = counters.classified.load(Ordering::Relaxed)
                    + counters.flagged_windows.load(Ordering::Relaxed);
                if t >= 600.0 {
                    in_flight.lock().unwrap().push(made.saturating_sub(done_w));
                }
                std::thread::sleep(Duration::from_secs(1));
            }
        })
    };

    let mut renderer = Renderer::new(&scenario, route, SensorErrors::default(), "can0");
    let t0_sim = axlewatch_sim::render::RUN_EPOCH_S as f64;
    let (progress, harness) = (sim_s.clone(), harness_b.clone());
    let mut n = 0u64;
    let frames = std::iter::from_fn(move || {
        let r = renderer.next_record()?;
        n += 1;
        if n.is_multiple_of(4096) {
            let t = r.time_s() - t0_sim;
            progress.store(t.to_bits(), Ordering::Relaxed);
            let traj = std::mem::size_of_val(renderer.trajectory()) as u64;
            harness.store(traj, Ordering::Relaxed);
            if n.is_multiple_of(4096 * 256) {
                eprintln!("  {:.0} s simulated, RSS {} kB", t, rss_kb());
            }
        }
        Some(r)
    });
    let sinks = Sinks {
        journal: Journal::open(&settings.journal.path).unwrap(),
        bus: Some(bus_settings),
        jsonl: None,
        on_alarm: Box::new(|_| {}),
        status_period_s: 1.0,
    };
    let wall = Instant::now();
    let summary = pipeline::Detector::build(settings.clone(), classifier, "the soak settings")
        .unwrap()
        .run(
            "soak",
            frames,
            axlewatch::pipeline::FILE_BATCH,
            sinks,
            counters.clone(),
        )
        .unwrap();
    let wall_s = wall.elapsed().as_secs_f64();
    std::thread::sleep(Duration::from_millis(200));
    done.store(true, Ordering::Release);
    subscriber.join().unwrap();
    sampler.join().unwrap();

    let simulated_s = f64::from_bits(sim_s.load(Ordering::Relaxed));
    let samples = samples.lock().unwrap().clone();
    // Warm-up: the first 10 simulated minutes (model loaded, queues and journal at size).
    let warm: Vec<(u64, u64)> = samples
        .iter()
        .filter(|s| s.0 >= 600.0)
        .map(|s| (s.1, s.2))
        .collect();
    let first = warm.first().copied().unwrap_or((0, 0));
    let (rss_warm, rss_end) = (first.0, warm.last().map_or(0, |s| s.0));
    let rss_max = warm.iter().map(|s| s.0).max().unwrap_or(0);
    // The daemon's share: RSS less the harness's growth since warm-up, at its largest.
    let own_growth = warm
        .iter()
        .map(|&(rss, h)| rss.saturating_sub(h.saturating_sub(first.1)))
        .max()
        .unwrap_or(0)
        .saturating_sub(rss_warm);
    let harness_growth = warm.last().map_or(0, |s| s.1.saturating_sub(first.1));
    let journal = Journal::open_existing(&settings.journal.path).unwrap();
    let journalled = journal.since(f64::MIN).unwrap().len() as u64;
    let unpublished = journal.unpublished().unwrap().len();
    let got = received.load(Ordering::Relaxed);
    println!(
        "soak: {simulated_s:.0} s simulated in {wall_s:.0} s; {} frames, {} windows ({} flagged, {} classified), {} lost blocks, {} dropped",
        summary.frames, summary.windows, summary.flagged_windows, summary.classified,
        summary.lost_blocks, counters.dropped_frames.load(Ordering::Relaxed)
    );
    println!(
        "soak: alarms {} delivered, {journalled} journalled, {unpublished} unpublished, {got} received by the subscriber",
        summary.alarms
    );
    println!(
        "soak: RSS after warm-up {rss_warm} kB, max {rss_max} kB, at the end {rss_end} kB: growth {} kB, \
         of which the harness's truth trajectory {harness_growth} kB; the pipeline's own {own_growth} kB (target < 2048 kB)",
        rss_max.saturating_sub(rss_warm)
    );
    {
        // Diagnostic: the feature buffers of these windows are pooled and reused, so their
        // number should not move the RSS after warm-up.
        let f = in_flight.lock().unwrap();
        let max_in_flight = f.iter().copied().max().unwrap_or(0);
        println!(
            "soak: windows in flight after warm-up at most {max_in_flight} (≈{} kB of features)",
            max_in_flight * 128
        );
    }
    let mut failed = Vec::new();
    if simulated_s < 3600.0 {
        failed.push(format!("only {simulated_s:.0} s simulated"));
    }
    if summary.windows != summary.classified + summary.flagged_windows {
        failed.push("windows neither classified nor flagged".into());
    }
    if summary.lost_blocks > 0 || summary.flagged_windows > 0 {
        failed.push("blocks lost or windows flagged on a clean feed".into());
    }
    if journalled != summary.alarms || unpublished > 0 || got != summary.alarms {
        failed.push("an alarm was lost between journal, bus and subscriber".into());
    }
    if own_growth >= 2048 {
        failed.push("the pipeline's RSS grew by 2 MB or more".into());
    }
    if failed.is_empty() {
        println!("soak: PASS");
    } else {
        println!("soak: FAIL: {}", failed.join("; "));
        std::process::exit(1);
    }
}
