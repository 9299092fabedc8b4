//! `axlewatch demo`: the whole chain on the bundled simulator, no CAN hardware needed.
//! Render the demo scenario as a recorded run → the daemon's pipeline → iceoryx2 → a
//! subscriber that prints the alarms as they come → a table against truth, `alarms.geojson`
//! and a strip plot.

use crate::daemon;
use crate::replay_cmd::{replay, ReplayArgs};
use anyhow::{bail, Context, Result};
use axlewatch::alarm::Rail;
use axlewatch::bus;
use axlewatch::image::{write_strip_png, StripAlarm, StripDefect};
use axlewatch::shutdown::Shutdown;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

fn simulator() -> Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot find this executable")?;
    let sim = exe.with_file_name("axlewatch-sim");
    if !sim.exists() {
        bail!(
            "the simulator {} is missing: build it with `cargo build --release --workspace`",
            sim.display()
        );
    }
    Ok(sim)
}

/// `--scenario`'s default; where no such file is (the binary installed, or run from another
/// directory), the copy built into the binary is written to OUT and rendered.
pub const DEMO_SCENARIO_PATH: &str = "simulator/scenarios/demo.toml";

static DEMO_SCENARIO: &str = include_str!("../simulator/scenarios/demo.toml");

pub fn run(out: &Path, scenario: &Path, shutdown: Shutdown) -> Result<()> {
    let built_in = !scenario.exists() && scenario == Path::new(DEMO_SCENARIO_PATH);
    if !scenario.exists() && !built_in {
        bail!("no scenario at {}", scenario.display());
    }
    let mut settings = daemon::settings(None)?;
    // Load the model before anything is rendered: a missing model fails in a second.
    daemon::classifier(&settings, None)?;
    let created = !out.exists();
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let scenario = if built_in {
        let p = out.join("demo.toml");
        std::fs::write(&p, DEMO_SCENARIO)
            .with_context(|| format!("cannot write the demo scenario to {}", p.display()))?;
        p
    } else {
        scenario.to_path_buf()
    };
    let scenario = scenario.as_path();
    let log = out.join("run.log");
    println!(
        "== 1. simulate and render {} as CAN FD frames → {}",
        scenario.display(),
        log.display()
    );
    let status = Command::new(simulator()?)
        .arg("render")
        .arg(scenario)
        .arg("--out")
        .arg(&log)
        .status()
        .context("cannot start axlewatch-sim")?;
    if !status.success() {
        // A bad scenario leaves nothing behind (render writes its log atomically).
        if created {
            let _ = std::fs::remove_dir(out);
        }
        bail!("axlewatch-sim render failed ({status})");
    }
    // A fresh journal and log per demo.
    let journal = out.join("alarms.db");
    for p in [
        journal.clone(),
        out.join("alarms.db-wal"),
        out.join("alarms.db-shm"),
        out.join("alarms.jsonl"),
    ] {
        let _ = std::fs::remove_file(p);
    }
    settings.journal.path = journal.clone();
    settings.output.alarms_jsonl = out.join("alarms.jsonl");
    settings.iceoryx2.enabled = true;
    let svc = daemon::bus_settings(&settings);

    let done = Arc::new(AtomicBool::new(false));
    // First publications and revisions (a better position for an alarm already published).
    let received = Arc::new(AtomicU64::new(0));
    let revised = Arc::new(AtomicU64::new(0));
    let revised2 = revised.clone();
    println!("== 2. replay the run through the pipeline; alarms as the iceoryx2 subscriber receives them:");
    let (done2, received2) = (done.clone(), received.clone());
    let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel::<Result<()>>(1);
    // The subscriber: opened before the first alarm is published, woken by the event; iceoryx2
    // ports stay on the thread that made them.
    let subscriber = std::thread::spawn(move || -> Result<()> {
        let open = || -> Result<_> {
            let node = bus::node("axlewatch-demo-subscriber", &svc.root_path)?;
            let sub = bus::alarm_service(&node, &svc)?
                .subscriber_builder()
                .buffer_size(svc.subscriber_buffer)
                .create()
                .map_err(|e| anyhow::anyhow!("iceoryx2 subscriber: {e}"))?;
            let listener = bus::alarm_event(&node, &svc)?
                .listener_builder()
                .create()
                .map_err(|e| anyhow::anyhow!("iceoryx2 listener: {e}"))?;
            Ok((node, sub, listener))
        };
        let (_node, sub, listener) = match open() {
            Ok(x) => {
                let _ = ready_tx.send(Ok(()));
                x
            }
            Err(e) => {
                let _ = ready_tx.send(Err(e));
                return Ok(());
            }
        };
        loop {
            while let Some(s) = sub
                .receive()
                .map_err(|e| anyhow::anyhow!("iceoryx2 receive: {e}"))?
            {
                let a = s.payload();
                if a.revision > 0 {
                    revised2.fetch_add(1, Ordering::Relaxed);
                    println!(
                        "  [iceoryx2]   revision {} of the {} alarm at {:.2} m: {:.6},{:.6} ± {:.2} m",
                        a.revision,
                        if a.rail == 0 { "left" } else { "right" },
                        a.chainage_m,
                        a.lat,
                        a.lon,
                        a.position_sigma_m,
                    );
                    continue;
                }
                received2.fetch_add(1, Ordering::Relaxed);
                println!(
                    "  [iceoryx2] TSS{:<2} {:<36} {:>8.2} m {:<5} {:.6},{:.6} confidence {:.2} axles {}",
                    a.tss,
                    axlewatch::TRACK_SERVICE_STATES[(a.tss.clamp(1, 10) - 1) as usize],
                    a.chainage_m,
                    if a.rail == 0 { "left" } else { "right" },
                    a.lat,
                    a.lon,
                    a.confidence,
                    a.confirmations,
                );
            }
            if done2.load(Ordering::Relaxed) {
                return Ok(());
            }
            listener
                .timed_wait(|_| {}, Duration::from_millis(200))
                .map_err(|e| anyhow::anyhow!("iceoryx2 wait: {e}"))?;
        }
    });
    ready_rx
        .recv()
        .context("the subscriber thread ended before it was ready")??;
    let args = ReplayArgs {
        log: log.clone(),
        config: None,
        alarms: None,
        journal: Some(journal.clone()),
        model: None,
        // The track map the render wrote beside the log: alarms placed on the track, the
        // run's start on it found from the GNSS fixes, as on a train.
        route: Some(out.join("run.route.geojson")),
        route_start: "gnss".into(),
        realtime: false,
        json: Some(out.join("replay.json")),
        quiet: false,
        strict: true,
        uplink: None,
        train: None,
        uplink_wait_s: 0.0,
    };
    let r = replay(
        &args,
        settings,
        Box::new(|_r: &axlewatch::alarm::Record| {}),
        &shutdown,
    )?;
    std::thread::sleep(Duration::from_millis(300));
    done.store(true, Ordering::Relaxed);
    subscriber
        .join()
        .map_err(|_| anyhow::anyhow!("the subscriber thread panicked"))??;
    let s = &r.summary;
    println!(
        "\n== 3. {} frames, {} windows ({} classified) in {:.1} s; {} alarms journalled, {} received over iceoryx2 \
         (and {} revisions of their positions as the run went on)",
        s.frames,
        s.windows,
        s.classified,
        s.seconds,
        s.alarms,
        received.load(Ordering::Relaxed),
        revised.load(Ordering::Relaxed)
    );
    let truth: daemon::Truth = serde_json::from_str(
        &std::fs::read_to_string(out.join("run.truth.json"))
            .context("cannot read run.truth.json")?,
    )?;
    if let Some(score) = &r.score {
        println!("\n== 4. against truth:");
        daemon::print_score(score);
    }
    let geo = out.join("alarms.geojson");
    std::fs::write(
        &geo,
        serde_json::to_string_pretty(&axlewatch::export::to_geojson(
            &axlewatch::export::with_verdicts(&r.alarms, &Default::default()),
        ))? + "\n",
    )
    .with_context(|| format!("cannot write {}", geo.display()))?;
    crate::replay_cmd::write_json(&out.join("replay.json"), &r)?;
    let route = axlewatch::route::Route::from_geojson(&out.join("run.route.geojson"))?;
    let health = match serde_json::to_value(&r.summary)? {
        serde_json::Value::Object(o) => o,
        _ => unreachable!("the summary serialises to an object"),
    };
    let page = axlewatch::report::html(&axlewatch::report::ReportInput {
        title: "the demo run",
        alarms: &r.alarms,
        vehicle: &r.vehicle_alarms,
        coverage: &r.coverage,
        verdicts: &Default::default(),
        route: Some(&route),
        health: &[("the demo run's counters".to_string(), health)],
        evidence: &axlewatch::journal::evidence_of(&r.alarms),
    });
    let report = out.join("report.html");
    axlewatch::atomic_file::write(&report, page.as_bytes())
        .with_context(|| format!("cannot write {}", report.display()))?;
    let strip = out.join("strip.png");
    let mut defects = Vec::new();
    for d in &truth.defects {
        for rail in 0..2 {
            let on = match d.rail.as_str() {
                "both" => true,
                "left" => rail == 0,
                _ => rail == 1,
            };
            if on {
                defects.push(StripDefect {
                    rail,
                    start_m: d.start_m,
                    end_m: d.end_m,
                    tss: d.tss,
                });
            }
        }
    }
    let alarms: Vec<StripAlarm> = r
        .alarms
        .iter()
        .map(|a| StripAlarm {
            rail: usize::from(a.rail == Rail::Right),
            chainage_m: a.chainage_m,
            tss: a.tss,
            confidence: a.confidence,
        })
        .collect();
    write_strip_png(&strip, truth.length_m, &defects, &alarms)
        .with_context(|| format!("cannot write {}", strip.display()))?;
    println!(
        "\nOutputs in {}: run.log (+ run.truth.json), alarms.db (journal: axlewatch alarms --db {}), alarms.jsonl, alarms.geojson, report.html (open it in a browser), strip.png, replay.json",
        out.display(),
        journal.display()
    );
    Ok(())
}
