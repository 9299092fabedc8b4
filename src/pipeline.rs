//! The detection pipeline, shared by the daemon (`run`), `replay` and `demo`:
//! frames → decode → position fusion → per-channel windows → WPS → DCNN → alarm logic →
//! sinks (journal first, then iceoryx2 and the JSON-lines log).
//!
//! Three threads joined by bounded channels (back-pressure, nothing dropped inside): the
//! feature thread (decode, fusion, streaming WPS, windows), the classifier thread (tract and
//! the alarm logic) and the sink thread (journal, publication, status). The frame source is
//! the caller's: an iterator that ends when the run ends or a shutdown is asked for; the
//! pipeline then drains every window in flight before it returns.

use crate::alarm::{Alarm, AlarmLogic, Record, Verdict};
use crate::bus::{AlarmBus, ServiceSettings, StatusPayload};
use crate::candump::LogRecord;
use crate::config::Settings;
use crate::features::{FeatureExtractor, LocatedWindow};
use crate::geotag::AlarmPlacer;
use crate::journal::Journal;
use crate::locate::{locate, Located};
use crate::model::Classifier;
use crate::wheel::VehicleAlarm;
use crate::window::FeaturePool;
use serde::Serialize;
use std::io::Write;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Counters shared by the stages, read by the status publisher.
#[derive(Debug, Default)]
pub struct Counters {
    /// Frames read from the source.
    pub frames: AtomicU64,
    /// Windows made.
    pub windows: AtomicU64,
    /// Windows flagged and not classified.
    pub flagged_windows: AtomicU64,
    /// Windows classified.
    pub classified: AtomicU64,
    /// Accelerometer blocks lost.
    pub lost_blocks: AtomicU64,
    /// Frames that did not decode.
    pub decode_errors: AtomicU64,
    /// Accelerometer/odometry frames with inconsistent headers, dropped.
    pub corrupt_blocks: AtomicU64,
    /// Corrupted samples repaired.
    pub repaired_samples: AtomicU64,
    /// Odometry readings and GNSS fixes refused as implausible.
    pub rejected_position: AtomicU64,
    /// Frames dropped before the pipeline (sockets, queues); set by the source.
    pub dropped_frames: AtomicU64,
    /// Alarms delivered (committed and published).
    pub alarms: AtomicU64,
    /// Alarm revisions delivered (a better position for an alarm already delivered).
    pub alarm_revisions: AtomicU64,
    /// Vehicle alarms (defective wheels) delivered.
    pub vehicle_alarms: AtomicU64,
    /// Defects one axle alone saw where the other axles over that rail passed clean: no
    /// alarm.
    pub lone_sightings: AtomicU64,
    /// Defects near the start seen only by the channels of wheels found defective by then
    /// (held until the wheels were judged): no alarm.
    pub wheel_sightings: AtomicU64,
    /// Alarm deliveries that found a subscriber's buffer full.
    pub undelivered: AtomicU64,
    /// Alarms found already in the journal (a replay after a restart).
    pub duplicate_alarms: AtomicU64,
    /// Windows whose classification failed.
    pub model_errors: AtomicU64,
    /// Alarms and vehicle alarms missing from the JSON-lines log because writing it failed
    /// (the journal and iceoryx2 have them; the log is not written again after a failure).
    pub unlogged_alarms: AtomicU64,
    /// Status samples that could not be published.
    pub status_errors: AtomicU64,
    /// Last fused position of axle 1: (host time, chainage, lat, lon, speed, valid).
    pub last_position: Mutex<(f64, f64, f64, f64, f64, bool)>,
    /// Alarm latency: from the close of the window that completed the alarm to its
    /// publication (journal committed, iceoryx2 sent). Alarms completed only by the end of the
    /// stream (the transform's final flush closes every channel's last windows at once, and
    /// the alarm logic closes what is still open) are not counted: on a train that moment is
    /// a shutdown, not a latency a crew waits for.
    pub alarm_latency: LatencyHistogram,
    /// Time to commit one alarm to the journal (its fsync included): the part of the alarm
    /// latency that the disk, not the pipeline, decides.
    pub journal_commit: LatencyHistogram,
}

/// A latency histogram with log-spaced bins (2.5% wide, 10 µs..100 s): constant memory on a
/// run of any length, quantiles to within a bin.
#[derive(Debug)]
pub struct LatencyHistogram {
    bins: Mutex<Vec<u64>>,
}

const LATENCY_MIN_S: f64 = 1e-5;
const LATENCY_BIN_RATIO: f64 = 1.025;
const LATENCY_BINS: usize = 653; // 1.025^653 ≈ 1e7: up to 100 s

impl Default for LatencyHistogram {
    fn default() -> Self {
        LatencyHistogram {
            bins: Mutex::new(vec![0; LATENCY_BINS]),
        }
    }
}

impl LatencyHistogram {
    /// Records one latency.
    pub fn record(&self, d: Duration) {
        let s = d.as_secs_f64().max(LATENCY_MIN_S);
        let i = ((s / LATENCY_MIN_S).ln() / LATENCY_BIN_RATIO.ln()) as usize;
        if let Ok(mut b) = self.bins.lock() {
            b[i.min(LATENCY_BINS - 1)] += 1;
        }
    }

    /// Latencies recorded.
    pub fn count(&self) -> u64 {
        self.bins.lock().map(|b| b.iter().sum()).unwrap_or(0)
    }

    /// The `q`-quantile in seconds (upper edge of its bin); `None` before any record.
    pub fn quantile_s(&self, q: f64) -> Option<f64> {
        let b = self.bins.lock().ok()?;
        let n: u64 = b.iter().sum();
        if n == 0 {
            return None;
        }
        let rank = ((q.clamp(0.0, 1.0) * n as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, &k) in b.iter().enumerate() {
            seen += k;
            if seen >= rank {
                return Some(LATENCY_MIN_S * LATENCY_BIN_RATIO.powi(i as i32 + 1));
            }
        }
        None
    }
}

/// Summary of a finished run.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Frames read.
    pub frames: u64,
    /// Windows made.
    pub windows: u64,
    /// Windows flagged.
    pub flagged_windows: u64,
    /// Windows classified.
    pub classified: u64,
    /// Accelerometer blocks lost.
    pub lost_blocks: u64,
    /// Undecodable frames.
    pub decode_errors: u64,
    /// Frames with inconsistent headers, dropped.
    pub corrupt_blocks: u64,
    /// Corrupted samples repaired.
    pub repaired_samples: u64,
    /// Position readings refused.
    pub rejected_position: u64,
    /// Alarms delivered.
    pub alarms: u64,
    /// Alarm revisions delivered (better positions for alarms delivered before).
    pub alarm_revisions: u64,
    /// Vehicle alarms delivered.
    pub vehicle_alarms: u64,
    /// Single-axle defects dropped because the other axles passed the spot clean.
    pub lone_sightings: u64,
    /// Defects near the start seen only by the channels of wheels found defective.
    pub wheel_sightings: u64,
    /// Alarms already journalled.
    pub duplicate_alarms: u64,
    /// Failed classifications.
    pub model_errors: u64,
    /// Alarms missing from the JSON-lines log because writing it failed (journalled).
    pub unlogged_alarms: u64,
    /// Status samples that could not be published.
    pub status_errors: u64,
    /// Alarm latency (window close → published), median, ms.
    pub alarm_latency_p50_ms: Option<f64>,
    /// Alarm latency, 99th percentile, ms.
    pub alarm_latency_p99_ms: Option<f64>,
    /// Journal commit time per alarm, median, ms.
    pub journal_commit_p50_ms: Option<f64>,
    /// Journal commit time, 99th percentile, ms.
    pub journal_commit_p99_ms: Option<f64>,
    /// Wall-clock seconds.
    pub seconds: f64,
}

/// Where alarms go, in order: the journal, then iceoryx2, then the log and the callback.
pub struct Sinks {
    /// The journal (required).
    pub journal: Journal,
    /// The iceoryx2 services, when enabled.
    pub bus: Option<ServiceSettings>,
    /// JSON-lines log.
    pub jsonl: Option<std::fs::File>,
    /// Called with every delivered alarm, track or vehicle (progress output, tests).
    pub on_alarm: Box<dyn FnMut(&Record) + Send>,
    /// Seconds between status samples.
    pub status_period_s: f64,
}

/// A stage that could not go on.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The journal failed: alarms can no longer be kept, so the pipeline stops.
    #[error(transparent)]
    Journal(#[from] crate::journal::JournalError),
    /// iceoryx2 failed.
    #[error(transparent)]
    Bus(#[from] crate::bus::BusError),
    /// A stage thread panicked.
    #[error("the {0} thread panicked")]
    Panic(&'static str),
}

/// Frames in flight between the source and the feature thread.
const FRAME_QUEUE: usize = 4096;
/// Frames per hand-over from the source to the feature thread when the source has them all
/// at hand (a file read as fast as possible): one frame at a time, the two threads wake each
/// other for every frame — on one core, over 10,000 context switches a second.
pub const FILE_BATCH: usize = 256;
/// Windows in flight between the feature and classifier threads.
const WINDOW_QUEUE: usize = 64;
/// Feature buffers allocated at start: the queue, the window being classified and the
/// windows one frame can complete (a transform block of one channel, ~12 at 33 m/s), with room.
const FEATURE_BUFFERS: usize = WINDOW_QUEUE + 32;

/// Runs the pipeline over `frames` until they end; returns the summary. `source` makes alarm
/// ids unique per run (replays of one log share it, so a restart records nothing twice).
/// Frames go to the feature thread in batches of up to `batch`: 1 for a live or paced source
/// (no frame waits for the next), [`FILE_BATCH`] for a file read as fast as possible.
#[allow(clippy::too_many_arguments)]
pub fn run(
    settings: &Settings,
    classifier: Classifier,
    source: &str,
    frames: impl Iterator<Item = LogRecord> + Send,
    batch: usize,
    sinks: Sinks,
    counters: Arc<Counters>,
) -> Result<Summary, PipelineError> {
    let t0 = Instant::now();
    let cfg = settings.features.clone();
    let batch = batch.max(1);
    let (frame_tx, frame_rx) = sync_channel::<Vec<LogRecord>>((FRAME_QUEUE / batch).max(1));
    let (win_tx, win_rx) = sync_channel::<Staged>(WINDOW_QUEUE);
    // Feature buffers of classified windows go back to the feature thread for reuse.
    let (spent_tx, spent_rx) = sync_channel::<Vec<f32>>(FEATURE_BUFFERS);
    let (alarm_tx, alarm_rx) = sync_channel::<(Record, Option<Instant>)>(1024);
    let model_label = classifier.info().label();
    let result = std::thread::scope(|s| {
        let c = counters.clone();
        let (rules, geometry) = (settings.window_rules(), settings.geometry());
        let route = settings.route.map().cloned();
        let gnss = settings.gnss.clone();
        let cfg_f = cfg.clone();
        let features = s.spawn(move || {
            let _span = tracing::info_span!("features").entered();
            lower_priority();
            let mut ex = FeatureExtractor::new(&cfg_f, rules, geometry);
            ex.watch_wheels(source);
            ex.set_gnss_model(gnss.model());
            if let Some(r) = route {
                ex.set_route(r);
            }
            ex.set_feature_pool(FeaturePool::filled(
                FEATURE_BUFFERS,
                cfg_f.scales * cfg_f.columns,
            ));
            let mut n = 0u64;
            let mut placed = None;
            let mut send = |ex: &mut FeatureExtractor, ws: Vec<LocatedWindow>, streaming: bool| {
                // A wheel found defective goes first: it masks what its channel sees next.
                for v in ex.take_vehicle_alarms() {
                    if win_tx.send(Staged::Wheel(v)).is_err() {
                        return false;
                    }
                }
                if let Some(p) = ex.placement().filter(|p| placement_news(&placed, p)) {
                    placed = Some(p);
                    if win_tx.send(Staged::Placement(p)).is_err() {
                        return false;
                    }
                }
                for w in ws {
                    let closed_at = streaming.then(Instant::now);
                    let located = locate(ex, w, &cfg_f, closed_at);
                    if win_tx.send(Staged::Window(Box::new(located))).is_err() {
                        return false;
                    }
                }
                true
            };
            for rec in frame_rx.into_iter().flatten() {
                n += 1;
                for features in spent_rx.try_iter() {
                    ex.recycle(features);
                }
                let ws = ex.push(&rec);
                if !send(&mut ex, ws, true) {
                    return;
                }
                if n.is_multiple_of(256) {
                    publish_counts(&c, &ex, rec.time_s());
                }
            }
            let last = ex.finish();
            send(&mut ex, last, false);
            publish_counts(&c, &ex, f64::NAN);
        });
        let c = counters.clone();
        let settings_c = settings.clone();
        let classify = s.spawn(move || {
            let _span = tracing::info_span!("classify").entered();
            lower_priority();
            let mut logic = AlarmLogic::new(
                settings_c.alarms.clone(),
                settings_c.features.window_m,
                source,
                &model_label,
            );
            // The feature thread watches the wheels.
            logic.hold_until_wheels_judged(crate::wheel::JUDGED_AFTER_M);
            let mut placer = AlarmPlacer::new(
                settings_c.route.map().map(|m| m.route.clone()),
                settings_c.gnss.sigma_m,
            );
            let mut out = Vec::new();
            // Alarms carry the close of the window that completed them, for the latency.
            let deliver = |out: &mut Vec<Alarm>, closed_at: Option<Instant>| {
                for a in out.drain(..) {
                    if alarm_tx.send((Record::Track(a), closed_at)).is_err() {
                        return false;
                    }
                }
                true
            };
            for staged in win_rx {
                let Located {
                    window: mut lw,
                    impact,
                    impact_power,
                    low,
                    closed_at,
                } = match staged {
                    Staged::Window(w) => *w,
                    Staged::Placement(p) => {
                        let mut revised = placer.update(p);
                        if !deliver(&mut revised, None) {
                            return;
                        }
                        continue;
                    }
                    Staged::Wheel(v) => {
                        let ch = 2 * (v.axle.saturating_sub(1))
                            + u8::from(v.rail == crate::alarm::Rail::Right);
                        logic.mask_channel(ch, v.defect.masked_classes());
                        if alarm_tx
                            .send((Record::Vehicle(v), Some(Instant::now())))
                            .is_err()
                        {
                            return;
                        }
                        continue;
                    }
                };
                let verdict = lw
                    .window
                    .flags
                    .usable()
                    .then(|| classifier.classify(&lw.window.features));
                // Never blocks: with the feature thread's pool full the buffer is freed.
                let _ = spent_tx.try_send(std::mem::take(&mut lw.window.features));
                let w = &lw.window;
                let p = match verdict {
                    None => continue,
                    Some(Ok(p)) => p,
                    Some(Err(e)) => {
                        c.model_errors.fetch_add(1, Ordering::Relaxed);
                        tracing::error!(channel = w.channel, start_m = w.start_m, "{e}");
                        continue;
                    }
                };
                c.classified.fetch_add(1, Ordering::Relaxed);
                logic.push(
                    Verdict {
                        channel: w.channel,
                        start_m: w.start_m,
                        end_m: w.end_m,
                        time_s: w.time_s.1,
                        speed_mps: w.speed_mps,
                        sigma_m: lw.sigma_m,
                        bridged: w.flags.lost_samples > 0,
                        impact_power,
                        probabilities: p,
                        impact,
                        low,
                    },
                    &mut out,
                );
                // A weld or joint at a listed one may place earlier alarms better: their
                // revisions follow the new alarms.
                let mut revised = Vec::new();
                for a in &mut out {
                    revised.extend(placer.place(a));
                }
                if !deliver(&mut out, closed_at) || !deliver(&mut revised, None) {
                    return;
                }
            }
            logic.finish(&mut out);
            let mut revised = Vec::new();
            for a in &mut out {
                revised.extend(placer.place(a));
            }
            if deliver(&mut out, None) {
                deliver(&mut revised, None);
            }
            tracing::debug!(
                sightings = placer.landmark_sightings(),
                "welds and joints seen at listed ones"
            );
            c.lone_sightings
                .store(logic.lone_sightings, Ordering::Relaxed);
            c.wheel_sightings
                .store(logic.wheel_sightings, Ordering::Relaxed);
        });
        let c = counters.clone();
        let (ready_tx, ready_rx) = sync_channel::<bool>(1);
        let sink = s.spawn(move || sink_loop(sinks, alarm_rx, &c, ready_tx));
        // Nothing is read before the sinks are open: a bus that cannot be opened stops the
        // run at once instead of at its first alarm.
        if ready_rx.recv().unwrap_or(false) {
            // The source runs on the caller's thread: a blocking iterator (file or CAN queue).
            let mut frames = frames.peekable();
            while frames.peek().is_some() {
                let recs: Vec<LogRecord> = frames.by_ref().take(batch).collect();
                counters
                    .frames
                    .fetch_add(recs.len() as u64, Ordering::Relaxed);
                if frame_tx.send(recs).is_err() {
                    break;
                }
            }
        }
        drop(frame_tx);
        let f = features.join();
        let k = classify.join();
        let r = sink.join().map_err(|_| PipelineError::Panic("sink"))?;
        f.map_err(|_| PipelineError::Panic("feature"))?;
        k.map_err(|_| PipelineError::Panic("classifier"))?;
        r
    });
    result?;
    let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
    Ok(Summary {
        frames: g(&counters.frames),
        windows: g(&counters.windows),
        flagged_windows: g(&counters.flagged_windows),
        classified: g(&counters.classified),
        lost_blocks: g(&counters.lost_blocks),
        decode_errors: g(&counters.decode_errors),
        corrupt_blocks: g(&counters.corrupt_blocks),
        repaired_samples: g(&counters.repaired_samples),
        rejected_position: g(&counters.rejected_position),
        alarms: g(&counters.alarms),
        alarm_revisions: g(&counters.alarm_revisions),
        vehicle_alarms: g(&counters.vehicle_alarms),
        lone_sightings: g(&counters.lone_sightings),
        wheel_sightings: g(&counters.wheel_sightings),
        duplicate_alarms: g(&counters.duplicate_alarms),
        model_errors: g(&counters.model_errors),
        unlogged_alarms: g(&counters.unlogged_alarms),
        status_errors: g(&counters.status_errors),
        alarm_latency_p50_ms: counters.alarm_latency.quantile_s(0.5).map(|s| s * 1e3),
        alarm_latency_p99_ms: counters.alarm_latency.quantile_s(0.99).map(|s| s * 1e3),
        journal_commit_p50_ms: counters.journal_commit.quantile_s(0.5).map(|s| s * 1e3),
        journal_commit_p99_ms: counters.journal_commit.quantile_s(0.99).map(|s| s * 1e3),
        seconds: t0.elapsed().as_secs_f64(),
    })
}

/// What the feature stage hands the classifier stage.
enum Staged {
    /// A window to classify.
    Window(Box<Located>),
    /// A wheel found defective.
    Wheel(VehicleAlarm),
    /// The run placed better on the map.
    Placement(crate::placement::Placement),
}

/// A placement worth passing on: the first, or one whose start moved or whose σ fell by more
/// than a little (the alarm placer decides what is worth a revision).
fn placement_news(
    last: &Option<crate::placement::Placement>,
    now: &crate::placement::Placement,
) -> bool {
    match last {
        None => true,
        Some(l) => {
            l.start.reverse != now.start.reverse
                || (l.start.start_m - now.start.start_m).abs() > 0.02
                || now.sigma_m < 0.97 * l.sigma_m
        }
    }
}

fn publish_counts(c: &Counters, ex: &FeatureExtractor, host_s: f64) {
    let s = ex.stats();
    c.windows.store(s.windows, Ordering::Relaxed);
    c.flagged_windows
        .store(s.flagged_windows, Ordering::Relaxed);
    c.lost_blocks.store(s.lost_blocks, Ordering::Relaxed);
    c.decode_errors.store(s.decode_errors, Ordering::Relaxed);
    c.corrupt_blocks.store(s.corrupt_blocks, Ordering::Relaxed);
    c.repaired_samples
        .store(s.repaired_samples, Ordering::Relaxed);
    c.rejected_position
        .store(s.rejected_position, Ordering::Relaxed);
    if host_s.is_finite() {
        let p = ex.position_at(host_s);
        if let Ok(mut l) = c.last_position.lock() {
            *l = (host_s, p.chainage_m, p.lat, p.lon, p.speed_mps, p.valid);
        }
    }
}

/// Niceness of the compute stages (features, classifier). Sharing a core with them, the
/// light and latency-bound threads — CAN readers (a starved socket drops frames) and the
/// alarm sink — then run first.
pub const COMPUTE_NICE: i32 = 10;

/// Lowers the calling thread's priority to [`COMPUTE_NICE`] (on Linux niceness is per
/// thread). Lowering needs no privilege; a failure costs only latency, so it is logged.
fn lower_priority() {
    // SAFETY: system calls about the calling thread; no memory is passed.
    let rc = unsafe {
        libc::setpriority(
            libc::PRIO_PROCESS,
            libc::gettid() as libc::id_t,
            COMPUTE_NICE,
        )
    };
    if rc != 0 {
        let e = std::io::Error::last_os_error();
        tracing::warn!(error = %e, "cannot lower the compute threads' priority");
    }
}

/// Delivers one alarm: journal, then publication, then the log. An alarm already in the
/// journal is published only if it was not before (a crash between commit and publication).
/// `closed_at`: when the window that completed it closed, for the latency to publication.
fn deliver(
    a: &Alarm,
    closed_at: Option<Instant>,
    journal: &mut Journal,
    bus: Option<&AlarmBus>,
    jsonl: &mut Option<std::fs::File>,
    on_alarm: &mut (dyn FnMut(&Record) + Send),
    c: &Counters,
) -> Result<(), PipelineError> {
    let _span = tracing::info_span!("deliver", id = %a.id).entered();
    let t = Instant::now();
    let fresh = journal.commit(a)?;
    c.journal_commit.record(t.elapsed());
    if !fresh && journal.is_published(&a.id)? == Some(true) {
        c.duplicate_alarms.fetch_add(1, Ordering::Relaxed);
        return Ok(());
    }
    if let Some(b) = bus {
        let (got, connected) = b.publish(a)?;
        if got < connected {
            c.undelivered
                .fetch_add((connected - got) as u64, Ordering::Relaxed);
            tracing::warn!(id = %a.id, got, connected, "a subscriber's buffer is full: alarm not delivered to it (journalled)");
        }
    }
    if let Some(t) = closed_at {
        c.alarm_latency.record(t.elapsed());
    }
    journal.mark_published(&a.id)?;
    let record = Record::Track(a.clone());
    write_line(jsonl, &record, c);
    if a.revision == 0 {
        c.alarms.fetch_add(1, Ordering::Relaxed);
    } else {
        c.alarm_revisions.fetch_add(1, Ordering::Relaxed);
    }
    on_alarm(&record);
    Ok(())
}

/// Delivers one vehicle alarm: journal, then the log. A wheel already in the journal (a
/// replay after a restart) is not delivered again.
fn deliver_vehicle(
    v: VehicleAlarm,
    journal: &mut Journal,
    bus: Option<&AlarmBus>,
    jsonl: &mut Option<std::fs::File>,
    on_alarm: &mut (dyn FnMut(&Record) + Send),
    c: &Counters,
) -> Result<(), PipelineError> {
    let _span = tracing::info_span!("deliver_vehicle", id = %v.id).entered();
    if !journal.commit_vehicle(&v)? {
        return Ok(());
    }
    if let Some(b) = bus {
        b.publish_vehicle(&v)?;
    }
    let record = Record::Vehicle(v);
    write_line(jsonl, &record, c);
    c.vehicle_alarms.fetch_add(1, Ordering::Relaxed);
    on_alarm(&record);
    Ok(())
}

/// Appends one record to the JSON-lines log, an optional sink: a failure is reported and
/// counted, and detection goes on. After one the log is closed, so that no torn line is
/// followed by whole ones; the journal keeps every alarm (`axlewatch alarms` exports it).
fn write_line(jsonl: &mut Option<std::fs::File>, record: &Record, c: &Counters) {
    let Some(f) = jsonl.as_mut() else {
        if c.unlogged_alarms.load(Ordering::Relaxed) > 0 {
            c.unlogged_alarms.fetch_add(1, Ordering::Relaxed);
        }
        return;
    };
    let line = serde_json::to_string(record).expect("alarm records serialise") + "\n";
    if let Err(e) = f.write_all(line.as_bytes()) {
        c.unlogged_alarms.fetch_add(1, Ordering::Relaxed);
        tracing::error!(error = %e, "cannot write the JSON-lines alarm log: closed; alarms go on to the journal and iceoryx2");
        *jsonl = None;
    }
}

/// Reports a failure of an optional sink once, then at 2, 4, 8 … failures, so that a sink
/// failing for hours does not flood the log.
fn report_sink_error(counter: &AtomicU64, what: &str, e: &dyn std::fmt::Display) {
    let n = counter.fetch_add(1, Ordering::Relaxed) + 1;
    if n.is_power_of_two() {
        tracing::error!(error = %e, failures = n, "{what}; detection goes on");
    }
}

fn sink_loop(
    sinks: Sinks,
    rx: Receiver<(Record, Option<Instant>)>,
    c: &Counters,
    ready: std::sync::mpsc::SyncSender<bool>,
) -> Result<(), PipelineError> {
    let _span = tracing::info_span!("sink").entered();
    let Sinks {
        mut journal,
        bus,
        mut jsonl,
        mut on_alarm,
        status_period_s,
    } = sinks;
    // iceoryx2 ports stay on the thread that made them.
    let opened = (|| {
        let bus = match bus {
            Some(s) => Some(AlarmBus::open(&s)?),
            None => None,
        };
        for a in journal.unpublished()? {
            tracing::info!(id = %a.id, "publishing an alarm journalled before a restart");
            deliver(
                &a,
                None,
                &mut journal,
                bus.as_ref(),
                &mut jsonl,
                &mut *on_alarm,
                c,
            )?;
        }
        Ok::<_, PipelineError>(bus)
    })();
    let _ = ready.send(opened.is_ok());
    let bus = opened?;
    let period = Duration::from_secs_f64(status_period_s.max(0.01));
    let mut next = Instant::now() + period;
    let (mut last_frames, mut last_windows, mut last_lost) = (0u64, 0u64, 0u64);
    loop {
        let wait = next.saturating_duration_since(Instant::now());
        match rx.recv_timeout(wait) {
            Ok((Record::Track(a), closed_at)) => {
                deliver(
                    &a,
                    closed_at,
                    &mut journal,
                    bus.as_ref(),
                    &mut jsonl,
                    &mut *on_alarm,
                    c,
                )?;
            }
            Ok((Record::Vehicle(v), _)) => {
                deliver_vehicle(v, &mut journal, bus.as_ref(), &mut jsonl, &mut *on_alarm, c)?;
            }
            Err(RecvTimeoutError::Disconnected) => break,
            Err(RecvTimeoutError::Timeout) => {}
        }
        if Instant::now() >= next {
            next += period;
            if let Some(b) = &bus {
                let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
                let (frames, windows, lost) = (g(&c.frames), g(&c.windows), g(&c.lost_blocks));
                let pos = c.last_position.lock().map(|p| *p).unwrap_or_default();
                let dt = period.as_secs_f64();
                let sent = b.status(StatusPayload {
                    time_s: std::time::SystemTime::now()
                        .duration_since(std::time::UNIX_EPOCH)
                        .map(|d| d.as_secs_f64())
                        .unwrap_or_default(),
                    chainage_m: pos.1,
                    lat: pos.2,
                    lon: pos.3,
                    speed_mps: pos.4,
                    frames_per_s: (frames - last_frames) as f64 / dt,
                    windows_per_s: (windows - last_windows) as f64 / dt,
                    frames,
                    windows,
                    flagged_windows: g(&c.flagged_windows),
                    lost_blocks: lost,
                    decode_errors: g(&c.decode_errors),
                    dropped_frames: g(&c.dropped_frames),
                    alarms: g(&c.alarms),
                    undelivered: g(&c.undelivered),
                    corrupt_blocks: g(&c.corrupt_blocks),
                    repaired_samples: g(&c.repaired_samples),
                    rejected_position: g(&c.rejected_position),
                    healthy: u8::from(frames > last_frames && lost == last_lost),
                    position_valid: u8::from(pos.5),
                    reserved: [0; 6],
                });
                if let Err(e) = sent {
                    report_sink_error(&c.status_errors, "cannot publish the status", &e);
                }
                (last_frames, last_windows, last_lost) = (frames, windows, lost);
            }
        }
    }
    if let Some(f) = jsonl.as_mut() {
        if let Err(e) = f.sync_all() {
            c.unlogged_alarms.fetch_add(1, Ordering::Relaxed);
            tracing::error!(error = %e, "cannot sync the JSON-lines alarm log: its last lines may be lost");
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compute_threads_lower_only_their_own_priority() {
        let nice_of_this_thread =
            || unsafe { libc::getpriority(libc::PRIO_PROCESS, libc::gettid() as libc::id_t) };
        let before = nice_of_this_thread();
        let inside = std::thread::spawn(move || {
            lower_priority();
            nice_of_this_thread()
        })
        .join()
        .unwrap();
        assert_eq!(inside, COMPUTE_NICE.max(before));
        assert_eq!(
            nice_of_this_thread(),
            before,
            "the spawning thread keeps its priority"
        );
    }

    #[test]
    fn latency_quantiles_are_within_a_bin_of_the_exact_ones() {
        let h = LatencyHistogram::default();
        assert_eq!(h.quantile_s(0.5), None);
        // 1..=1000 ms: exact median 500 ms, p99 990 ms.
        for ms in 1..=1000u64 {
            h.record(Duration::from_millis(ms));
        }
        assert_eq!(h.count(), 1000);
        let p50 = h.quantile_s(0.5).unwrap();
        let p99 = h.quantile_s(0.99).unwrap();
        assert!((0.5..0.5 * 1.026).contains(&p50), "{p50}");
        assert!((0.99..0.99 * 1.026).contains(&p99), "{p99}");
        // Out of range values land in the end bins instead of being lost.
        h.record(Duration::from_secs(1000));
        h.record(Duration::ZERO);
        assert_eq!(h.count(), 1002);
    }
}
