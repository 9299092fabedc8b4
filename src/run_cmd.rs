//! `axlewatch run --config FILE`: the service on the train.

use crate::daemon;
use anyhow::{bail, Context, Result};
use axlewatch::alarm::Record;
use axlewatch::can_bus::{run_source, Received, SourceStats};
use axlewatch::candump::LogRecord;
use axlewatch::config::Settings;
use axlewatch::coverage::Inspection;
use axlewatch::pipeline::{Counters, Detector};
use axlewatch::recording::Recordings;
use axlewatch::shutdown::Shutdown;
use std::io::Write;
use std::path::Path;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, UNIX_EPOCH};
use tokio::runtime::Handle;
use tokio::sync::mpsc;

/// Every command that reads CAN needs an interface to read.
fn at_least_one(ifaces: &[String], from: &str) -> Result<()> {
    if ifaces.is_empty() {
        bail!("{from}: no interface given; name at least one CAN interface");
    }
    Ok(())
}

/// For `listen`, typed by someone at the bench: an interface that does not exist is an error
/// (`run` waits for it instead: [`interfaces_at_start`]). `from` says where the names came from.
pub fn check_interfaces(ifaces: &[String], from: &str) -> Result<()> {
    at_least_one(ifaces, from)?;
    for i in ifaces {
        if !Path::new("/sys/class/net").join(i).exists() {
            bail!(
                "{from}: no network interface {i:?} on this host \
                 (ip link show; for tests: deploy/vcan-setup.sh)"
            );
        }
    }
    Ok(())
}

/// `run` needs at least one interface, but starts without those that do not exist yet and
/// opens each when it appears (a USB-CAN adapter enumerated after the unit started;
/// deploy.md §3): said once here, as the source's retries are quiet after their first warning.
fn interfaces_at_start(ifaces: &[String], from: &str) -> Result<()> {
    at_least_one(ifaces, from)?;
    for i in ifaces {
        if !Path::new("/sys/class/net").join(i).exists() {
            tracing::warn!(
                iface = %i,
                "{from}: CAN interface {i:?} does not exist yet; waiting for it \
                 (its channels count as silent until it appears)"
            );
        }
    }
    Ok(())
}

/// The recording of this start (`DIR/SOURCE.log`, then `SOURCE.2.log`, …), when
/// `can.record_dir` is set. A file that cannot be created stops the start-up; one that fails
/// later only stops the recording.
fn recorder(can: &axlewatch::config::CanSettings, source: &str) -> Result<Option<Recordings>> {
    let dir = &can.record_dir;
    if dir.as_os_str().is_empty() {
        return Ok(None);
    }
    let r = Recordings::start(
        dir,
        source,
        can.record_file_mb.saturating_mul(1_000_000),
        (can.record_max_gb * 1e9) as u64,
    )
    .with_context(|| format!("can.record_dir: cannot record in {}", dir.display()))?;
    Ok(Some(r))
}

/// What `run` loads before anything starts, and `check` checks: the settings, the model (its
/// label) and the detector built on them with the track map.
fn start_up(config: &Path) -> Result<(Settings, String, Detector)> {
    let settings = daemon::settings(Some(config))?;
    let classifier = daemon::classifier(&settings, Some(config))?;
    let model = classifier.info().label();
    let detector = Detector::build(settings.clone(), classifier, &config.display().to_string())?;
    Ok((settings, model, detector))
}

/// `axlewatch check`: what `run` would refuse at start, without starting: the settings, the
/// model and the track map. Interfaces are only reported: on the train a CAN adapter may
/// appear after the check, and `run` waits for one that is missing or down.
pub fn check(config: &Path) -> Result<()> {
    let (settings, model, _) = start_up(config)?;
    at_least_one(
        &settings.can.interfaces,
        &format!("can.interfaces in {}", config.display()),
    )?;
    println!("{}: the configuration is valid", config.display());
    println!("  model {model} ({})", settings.model.path.display());
    println!("  journal {}", settings.journal.path.display());
    for i in &settings.can.interfaces {
        let here = Path::new("/sys/class/net").join(i).exists();
        println!(
            "  CAN interface {i}: {}",
            if here {
                "present"
            } else {
                "not on this host now"
            }
        );
    }
    Ok(())
}

/// The service until `shutdown` (SIGTERM, SIGINT, `--max-s`): the CAN sources are tasks on
/// `rt`, the pipeline runs on this thread and drains what is in flight before it returns.
pub fn run(config: &Path, rt: &Handle, shutdown: Shutdown) -> Result<()> {
    let (settings, model, detector) = start_up(config)?;
    let from = format!("can.interfaces in {}", config.display());
    interfaces_at_start(&settings.can.interfaces, &from)?;
    let sinks = daemon::sinks(
        &settings,
        Box::new(|r: &Record| match r {
            Record::Track(a) => tracing::info!(
                id = %a.id, revision = a.revision, tss = a.tss, class = %a.class, rail = ?a.rail,
                chainage_m = a.chainage_m, route_chainage_m = ?a.route_chainage_m, lat = a.lat,
                lon = a.lon, position_sigma_m = a.position_sigma_m, confidence = a.confidence,
                confirmations = a.confirmations,
                "{}", if a.revision == 0 { "alarm" } else { "alarm revised: a better position" }
            ),
            Record::Vehicle(v) => tracing::warn!(
                id = %v.id, axle = v.axle, rail = ?v.rail, defect = v.defect.name(),
                chainage_m = v.chainage_m, coherence = v.coherence, "vehicle alarm: defective wheel"
            ),
            Record::Coverage(s) if s.state != Inspection::Inspected => tracing::info!(
                rail = ?s.rail, from_m = s.from_m, to_m = s.to_m, route_from_m = ?s.route_from_m,
                route_to_m = ?s.route_to_m, state = s.state.name(), "not inspected"
            ),
            Record::Coverage(_) => {}
        }),
    )?;
    let source = format!(
        "run-{}",
        std::time::SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_millis())
            .unwrap_or_default()
    );
    // Records go to the back office as they are journalled; the uplink stops with the run.
    let uplink = (!settings.uplink.url.is_empty()).then(|| {
        let (uplink, db, until) = (
            settings.uplink.clone(),
            settings.journal.path.clone(),
            axlewatch::uplink::Until::Shutdown(shutdown.clone()),
        );
        rt.spawn(async move {
            let id = axlewatch::uplink::client_id(&uplink, true);
            match axlewatch::uplink::forward(&uplink, &db, &id, until).await {
                Ok(r) => tracing::debug!(
                    acknowledged = r.acknowledged,
                    waiting = r.waiting,
                    "uplink: the run is stopping"
                ),
                Err(e) => tracing::error!("uplink stopped: {e}"),
            }
        })
    });
    let mut recorder = recorder(&settings.can, &source)?;
    tracing::info!(
        model = %model,
        interfaces = ?settings.can.interfaces,
        journal = %settings.journal.path.display(),
        "axlewatch running"
    );
    let (tx, mut rx) = mpsc::channel::<Received>(settings.can.queue_frames);
    let stats: Vec<Arc<SourceStats>> = settings
        .can
        .interfaces
        .iter()
        .map(|_| Arc::new(SourceStats::default()))
        .collect();
    for (i, name) in settings.can.interfaces.iter().enumerate() {
        rt.spawn(run_source(
            name.clone(),
            i,
            tx.clone(),
            stats[i].clone(),
            shutdown.clone(),
        ));
    }
    drop(tx);
    let counters = Arc::new(Counters::default());
    let c2 = counters.clone();
    let ifaces = settings.can.interfaces.clone();
    let frames = std::iter::from_fn(move || {
        let Some(m) = rx.blocking_recv() else {
            if let Some(r) = recorder.take() {
                match r.finish() {
                    Ok(n) => tracing::info!(frames = n, "recording closed"),
                    Err(e) => tracing::error!("{e}"),
                }
            }
            return None;
        };
        let dropped: u64 = stats.iter().map(|s| s.snapshot().2).sum();
        c2.dropped_frames.store(dropped, Ordering::Relaxed);
        let d = m.rx_time.duration_since(UNIX_EPOCH).unwrap_or_default();
        let rec = LogRecord {
            sec: d.as_secs(),
            usec: d.subsec_micros(),
            iface: ifaces[m.iface].clone(),
            frame: m.frame,
        };
        if let Some(r) = recorder.as_mut() {
            r.record(&rec);
        }
        Some(rec)
    });
    let summary = detector
        .run(&source, frames, 1, sinks, counters)
        .map_err(|e| daemon::RunFailed(e.into()))?;
    if let Some(task) = uplink {
        // The uplink stopped with the shutdown; what the pipeline journalled while it drained
        // (a run's last coverage, late alarms) gets a few seconds to go too.
        let _ = rt.block_on(async { tokio::time::timeout(Duration::from_secs(2), task).await });
        let u = &settings.uplink;
        let until = axlewatch::uplink::Until::Drained(
            std::time::Instant::now() + Duration::from_secs(3),
            None,
        );
        let id = axlewatch::uplink::client_id(u, true);
        match rt.block_on(axlewatch::uplink::forward(
            u,
            &settings.journal.path,
            &id,
            until,
        )) {
            Ok(r) => tracing::info!(
                acknowledged = r.acknowledged,
                waiting = r.waiting,
                "uplink stopped"
            ),
            Err(e) => tracing::error!("uplink stopped: {e}"),
        }
    }
    tracing::info!(?summary, "axlewatch stopped");
    // The summary is in the log too: a closed stdout (journald restarted) is no failure of
    // the run, and `run` keeps SIGPIPE ignored so that it comes back here as an error.
    if let Err(e) = writeln!(std::io::stdout(), "{}", serde_json::to_string(&summary)?) {
        tracing::warn!(error = %e, "cannot print the run summary to stdout");
    }
    Ok(())
}
