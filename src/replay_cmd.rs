//! `axlewatch replay RUN.log`: a recorded run through the daemon's pipeline.

use crate::daemon::{self, RunFailed, Score, Truth};
use anyhow::{bail, Context, Result};
use axlewatch::alarm::{Alarm, Record};
use axlewatch::candump::{check_damaged_log, Damage, LogReader, LogRecord};
use axlewatch::config::{RouteSettings, Settings};
use axlewatch::pipeline::{self, Counters, Detector, Summary};
use axlewatch::shutdown::Shutdown;
use axlewatch::wheel::VehicleAlarm;
use sha2::{Digest, Sha256};
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Options of `axlewatch replay`.
#[derive(clap::Args)]
pub struct ReplayArgs {
    /// The recorded run.
    pub log: PathBuf,
    /// The configuration; default: built-in defaults (journal RUN.journal.db).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Append the alarms as JSON lines to this file.
    #[arg(long)]
    pub alarms: Option<PathBuf>,
    /// The journal (overrides journal.path).
    #[arg(long)]
    pub journal: Option<PathBuf>,
    /// The ONNX model (overrides model.path; its SHA-256 pin, if any, is not applied).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Track map, GeoJSON LineString (overrides [route]; `axlewatch-sim render` writes
    /// RUN.route.geojson).
    #[arg(long)]
    pub route: Option<PathBuf>,
    /// With --route: route chainage of the run's start in metres, or `gnss` to find it from
    /// the fixes (as the daemon does when `[route] start_m` is not set).
    #[arg(long, default_value = "gnss", requires = "route")]
    pub route_start: String,
    /// At the pace of the recording instead of as fast as possible.
    #[arg(long)]
    pub realtime: bool,
    /// Write the summary, score and alarms as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// No progress bar or alarm lines.
    #[arg(long)]
    pub quiet: bool,
    /// Refuse a recording with a damaged line instead of skipping it (a last line cut short
    /// included).
    #[arg(long)]
    pub strict: bool,
    /// After the run, send the journal's records not yet uplinked to this MQTT broker,
    /// `mqtt://HOST[:PORT]` or `mqtts://` (TLS, with `[uplink] ca_file`), as `[uplink] url` (a replay sends only when asked: not because
    /// its --config names a broker).
    #[arg(long, value_name = "URL")]
    pub uplink: Option<String>,
    /// The train's name in the uplink's topics (default: `[uplink] train`).
    #[arg(long, value_name = "ID", requires = "uplink")]
    pub train: Option<String>,
    /// How long to keep trying the broker after the run, seconds; what is not acknowledged
    /// by then waits in the journal (`axlewatch uplink` sends it later).
    #[arg(long, default_value_t = 30.0, value_name = "S")]
    pub uplink_wait_s: f64,
}

/// The journal a replay writes: `--journal`, else `journal.path` of `--config`, else beside
/// the recording (`RUN.journal.db`).
fn journal_path(a: &ReplayArgs, settings: &Settings) -> PathBuf {
    match &a.journal {
        Some(j) => j.clone(),
        None if a.config.is_none() => a.log.with_extension("journal.db"),
        None => settings.journal.path.clone(),
    }
}

/// What a replay found.
pub struct Replayed {
    pub summary: Summary,
    pub alarms: Vec<Alarm>,
    pub vehicle_alarms: Vec<VehicleAlarm>,
    /// What the run inspected, per rail.
    pub coverage: Vec<axlewatch::coverage::Stretch>,
    pub score: Option<Score>,
    /// Lines of the recording skipped as damaged.
    pub damage: Damage,
}

/// The replay's `--json` document: its summary, the recording's damage, the score against
/// truth, and the alarms, vehicle alarms and coverage as the records of the JSON-lines log
/// (with their `target`; docs/alarm-record.schema.json).
pub fn write_json(p: &Path, r: &Replayed) -> Result<()> {
    let doc = serde_json::json!({
        "summary": r.summary,
        "recording": r.damage,
        "score": r.score,
        "alarms": r.alarms.iter().cloned().map(Record::Track).collect::<Vec<_>>(),
        "vehicle_alarms": r.vehicle_alarms.iter().cloned().map(Record::Vehicle).collect::<Vec<_>>(),
        "coverage": r.coverage.iter().cloned().map(Record::Coverage).collect::<Vec<_>>(),
    });
    axlewatch::atomic_file::write(p, (serde_json::to_string_pretty(&doc)? + "\n").as_bytes())
        .with_context(|| format!("cannot write {}", p.display()))
}

/// The run's identity: the same log gives the same alarm ids, so a replay restarted after a
/// crash adds nothing twice to the journal.
fn source_id(log: &Path) -> Result<String> {
    let mut f =
        std::fs::File::open(log).with_context(|| format!("cannot open {}", log.display()))?;
    let size = f.metadata().map(|m| m.len()).unwrap_or(0);
    let mut head = vec![0u8; 1 << 16];
    let n = f
        .read(&mut head)
        .with_context(|| format!("cannot read {}", log.display()))?;
    let mut h = Sha256::new();
    h.update(&head[..n]);
    h.update(size.to_le_bytes());
    let d = h.finalize();
    Ok(format!(
        "replay-{}",
        d[..6]
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect::<String>()
    ))
}

/// Replays `a.log` with `settings`, calling `on_alarm` for every delivered alarm.
pub fn replay(
    a: &ReplayArgs,
    mut settings: Settings,
    mut on_alarm: Box<dyn FnMut(&Record) + Send>,
    shutdown: &Shutdown,
) -> Result<Replayed> {
    settings.journal.path = journal_path(a, &settings);
    if let Some(p) = &a.alarms {
        settings.output.alarms_jsonl = p.clone();
    }
    // Everything that can be refused is checked before anything is written.
    if let Some(r) = &a.route {
        settings.route = RouteSettings::from_args(r, &a.route_start)?;
    }
    let classifier = match &a.model {
        Some(m) => {
            settings.model.path = m.clone();
            settings.model.sha256.clear();
            daemon::classifier(&settings, None).context("--model")?
        }
        None => daemon::classifier(&settings, a.config.as_deref())?,
    };
    let origin = match (&a.route, &a.config) {
        (Some(_), _) => "the command line".to_string(),
        (None, Some(c)) => c.display().to_string(),
        (None, None) => "the defaults".to_string(),
    };
    let detector = Detector::build(settings.clone(), classifier, &origin)?;
    let source = source_id(&a.log)?;
    let stem = a
        .log
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let truth_path = a.log.with_file_name(format!("{stem}.truth.json"));
    let truth: Option<Truth> = if truth_path.exists() {
        let text = std::fs::read_to_string(&truth_path)
            .with_context(|| format!("cannot read {}", truth_path.display()))?;
        Some(
            serde_json::from_str(&text)
                .with_context(|| format!("{} is not a truth file", truth_path.display()))?,
        )
    } else {
        None
    };
    // The whole log is checked before anything is written: an empty or garbage file is
    // refused without leaving a journal behind, and damaged lines are reported up front.
    let damage = checked_log(&a.log, a.strict)?;
    let file =
        std::fs::File::open(&a.log).with_context(|| format!("cannot open {}", a.log.display()))?;
    let size = file.metadata().map(|m| m.len()).unwrap_or(0);
    let collected = Arc::new(Mutex::new(Vec::new()));
    let c2 = collected.clone();
    let mut reader = LogReader::new(BufReader::new(file), a.log.display().to_string());
    if !a.strict {
        reader = reader.skip_damaged();
    }
    let sinks = daemon::sinks(
        &settings,
        Box::new(move |r: &Record| {
            if let Ok(mut v) = c2.lock() {
                v.push(r.clone());
            }
            on_alarm(r)
        }),
    )?;
    let bar = crate::progress_bar(
        a.quiet,
        size,
        "replay [{bar:40}] {bytes}/{total_bytes} ({eta} left) {msg}",
    );
    let shutdown = shutdown.clone();
    let read_error: Arc<Mutex<Option<anyhow::Error>>> = Arc::new(Mutex::new(None));
    let counters = Arc::new(Counters::default());
    let (mut bytes, mut first) = (0u64, None::<(f64, Instant)>);
    let realtime = a.realtime;
    let (err_slot, bar2, counters2) = (read_error.clone(), bar.clone(), counters.clone());
    let frames = std::iter::from_fn(move || {
        if shutdown.is_requested() {
            return None;
        }
        // A log that changes after the check still stops at its first unreadable record.
        let rec: LogRecord = match reader.next()? {
            Ok(r) => r,
            Err(e) => {
                if let Ok(mut s) = err_slot.lock() {
                    *s = Some(e.into());
                }
                return None;
            }
        };
        bytes += 40 + 2 * rec.frame.data.len() as u64;
        if bytes % 65536 < 200 {
            bar2.set_position(bytes.min(size));
            bar2.set_message(format!(
                "{} alarms",
                counters2.alarms.load(Ordering::Relaxed)
            ));
        }
        if realtime {
            let t = rec.time_s();
            let (t0, w0) = *first.get_or_insert((t, Instant::now()));
            let due = Duration::from_secs_f64((t - t0).max(0.0));
            if let Some(wait) = due.checked_sub(w0.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        Some(rec)
    });
    let batch = if realtime { 1 } else { pipeline::FILE_BATCH };
    let summary = detector
        .run(&source, frames, batch, sinks, counters)
        .map_err(|e| RunFailed(e.into()))?;
    bar.finish_and_clear();
    if let Some(e) = read_error.lock().ok().and_then(|mut e| e.take()) {
        return Err(RunFailed(e.context(format!(
            "replay stopped at a bad record; {} alarms delivered before it are journalled in {}",
            summary.alarms,
            settings.journal.path.display()
        )))
        .into());
    }
    // Right after a crash, surprising after a change: say where the alarms went.
    if summary.duplicate_alarms > 0 {
        tracing::warn!(
            journal = %settings.journal.path.display(),
            "{} alarms of this run were in the journal already (a replay of it before): \
             not journalled, logged or published again; give another --journal to replay \
             it afresh",
            summary.duplicate_alarms
        );
    }
    let records: Vec<Record> = collected.lock().map(|v| v.clone()).unwrap_or_default();
    let (mut alarms, mut vehicle_alarms, mut coverage) = (Vec::new(), Vec::new(), Vec::new());
    for r in records {
        match r {
            Record::Track(a) => alarms.push(a),
            Record::Vehicle(v) => vehicle_alarms.push(v),
            Record::Coverage(s) => coverage.push(s),
        }
    }
    // A corrected position comes as a later revision of the same alarm.
    let alarms = crate::score_cmd::latest_revisions(alarms);
    let score = truth.as_ref().map(|t| daemon::score(&alarms, t));
    Ok(Replayed {
        summary,
        alarms,
        vehicle_alarms,
        coverage,
        score,
        damage,
    })
}

/// Reads the whole recording before anything is made from it: an empty one, or one with no
/// valid frame (or, `strict`, any damaged line), is an error; the damaged lines skipped
/// are reported.
pub fn checked_log(log: &Path, strict: bool) -> Result<Damage> {
    let (frames, damage) = check_damaged_log(log, !strict)?;
    if frames == 0 {
        match damage.first.first() {
            Some(first) => bail!(
                "{}: no valid frame ({damage}; the first: {first})",
                log.display()
            ),
            None => bail!("{}: no frames (an empty log)", log.display()),
        }
    }
    warn_damage(log, &damage);
    Ok(damage)
}

/// The first damaged lines one by one, and how many there are (log warnings, so that
/// `--log-format json` carries them too).
fn warn_damage(log: &Path, damage: &Damage) {
    for d in &damage.first {
        tracing::warn!("skipped a damaged line: {d}");
    }
    if damage.skipped_lines > damage.first.len() as u64 {
        tracing::warn!(
            "{}: {} more damaged lines skipped",
            log.display(),
            damage.skipped_lines - damage.first.len() as u64
        );
    }
    if damage.cut_last_line {
        tracing::warn!(
            "{}: the last line is cut short (a recording stopped mid-write): read as its end",
            log.display()
        );
    }
}

pub fn run(a: ReplayArgs, shutdown: Shutdown) -> Result<()> {
    let settings = daemon::settings(a.config.as_deref())?;
    // A replay sends only when asked, never because its configuration names a broker.
    let uplink = match &a.uplink {
        Some(url) => Some(
            settings
                .uplink
                .clone()
                .overridden(Some(url), a.train.as_deref())
                .map_err(|e| anyhow::anyhow!("{e} (--uplink, --train or the configuration)"))?,
        ),
        None => None,
    };
    let wait = crate::uplink_cmd::wait_of(a.uplink_wait_s, "--uplink-wait-s")?;
    let journal = journal_path(&a, &settings);
    let quiet = a.quiet;
    let r = replay(
        &a,
        settings,
        Box::new(move |r: &Record| {
            if quiet {
                return;
            }
            let al = match r {
                Record::Track(a) => a,
                Record::Vehicle(v) => {
                    eprintln!(
                        "vehicle alarm: {} on axle {} {} (first seen at {:.0} m), circumference {:.3} m, coherence {:.2} against {:.2} on the other axles",
                        v.defect.name(), v.axle,
                        serde_json::to_value(v.rail).ok().and_then(|x| x.as_str().map(String::from)).unwrap_or_default(),
                        v.chainage_m, v.circumference_m, v.coherence, v.others_coherence
                    );
                    return;
                }
                Record::Coverage(_) => return,
            };
            let route = al
                .route_chainage_m
                .map_or(String::new(), |m| format!(", route {m:.1} m"));
            if al.revision > 0 {
                eprintln!(
                    "  revision {} of the alarm at {:.2} m: {:.6},{:.6}{route} ± {:.2} m",
                    al.revision, al.chainage_m, al.lat, al.lon, al.position_sigma_m
                );
                return;
            }
            eprintln!(
                "alarm TSS{} {} at {:.2} m ({}), {:.6},{:.6}{route} ± {:.2} m, confidence {:.2}, axles {:?}",
                al.tss,
                al.class,
                al.chainage_m,
                serde_json::to_value(al.rail)
                    .ok()
                    .and_then(|v| v.as_str().map(String::from))
                    .unwrap_or_default(),
                al.lat,
                al.lon,
                al.position_sigma_m,
                al.confidence,
                al.axles
            )
        }),
        &shutdown,
    )?;
    let s = &r.summary;
    println!(
        "{} frames, {} windows ({} flagged, {} classified), {} lost blocks, {} undecodable frames, {} corrupt blocks, {} repaired samples, {} refused positions → {} alarms ({} already journalled), {} vehicle alarms in {:.1} s",
        s.frames, s.windows, s.flagged_windows, s.classified, s.lost_blocks, s.decode_errors,
        s.corrupt_blocks, s.repaired_samples, s.rejected_position,
        s.alarms, s.duplicate_alarms, s.vehicle_alarms, s.seconds
    );
    if let (Some(p50), Some(p99)) = (s.alarm_latency_p50_ms, s.alarm_latency_p99_ms) {
        print!("alarm latency (window close → published): p50 {p50:.1} ms, p99 {p99:.1} ms");
        if let (Some(c50), Some(c99)) = (s.journal_commit_p50_ms, s.journal_commit_p99_ms) {
            print!(" (journal commit p50 {c50:.1} ms, p99 {c99:.1} ms)");
        }
        println!();
    }
    if !r.coverage.is_empty() {
        println!("{}", axlewatch::coverage::Summary::of(&r.coverage));
    }
    if r.damage != Damage::default() {
        println!("recording: {}", r.damage);
    }
    if let Some(score) = &r.score {
        daemon::print_score(score);
    }
    if let Some(p) = &a.json {
        write_json(p, &r).map_err(RunFailed)?;
    }
    if let Some(u) = &uplink {
        println!(
            "{}",
            crate::uplink_cmd::send_waiting(u, &journal, wait, &shutdown)?
        );
    }
    // The run went on without the log; the user asked for it, so the command has failed.
    if s.unlogged_alarms > 0 {
        return Err(RunFailed(anyhow::anyhow!(
            "{} alarms are missing from the alarm log (--alarms / output.alarms_jsonl): \
             writing it failed (see above); every alarm is in the journal",
            s.unlogged_alarms
        ))
        .into());
    }
    Ok(())
}
