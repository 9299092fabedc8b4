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
use crate::candump::LogRecord;
use crate::config::{Settings, SettingsError};
pub use crate::counters::{Counters, LatencyHistogram, Summary};
use crate::coverage::Coverage;
use crate::evidence::WindowEvidence;
use crate::features::{FeatureExtractor, LocatedWindow};
use crate::geotag::AlarmPlacer;
use crate::input_watch::{heard_channels, Change, Input, InputWatch};
use crate::locate::{locate, Located};
use crate::model::Classifier;
use crate::route::RunOnRoute;
use crate::sink::sink_loop;
pub use crate::sink::{SinkError, Sinks};
use crate::wheel::VehicleAlarm;
use crate::window::FeaturePool;
use crate::wps::FeatureConfig;
use std::sync::atomic::Ordering;
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::sync::Arc;
use std::time::Instant;

/// A stage that could not go on.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// A required sink (the journal, iceoryx2) failed.
    #[error(transparent)]
    Sink(#[from] SinkError),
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

/// The detector built from its settings: what the stages run with that is read and checked
/// once, before any frame (the classifier, the track map). Settings stay plain data.
pub struct Detector {
    plan: Plan,
    classifier: Classifier,
}

/// What the stages read: the settings and what was built from them.
struct Plan {
    settings: Settings,
    /// The model's feature settings (see [`Classifier::features`]).
    features: FeatureConfig,
    route: Option<RunOnRoute>,
}

impl Detector {
    /// Builds the stages' inputs from `settings` (`origin` names them in errors: the file,
    /// the command line).
    pub fn build(
        settings: Settings,
        classifier: Classifier,
        origin: &str,
    ) -> Result<Detector, SettingsError> {
        let route = settings.route.build(origin)?;
        let features = classifier.features().clone();
        Ok(Detector {
            plan: Plan {
                settings,
                features,
                route,
            },
            classifier,
        })
    }

    /// Runs the pipeline over `frames` until they end; returns the summary. `source` makes
    /// alarm ids unique per run (replays of one log share it, so a restart records nothing
    /// twice). Frames go to the feature thread in batches of up to `batch`: 1 for a live or
    /// paced source (no frame waits for the next), [`FILE_BATCH`] for a file read as fast
    /// as possible.
    pub fn run(
        self,
        source: &str,
        frames: impl Iterator<Item = LogRecord> + Send,
        batch: usize,
        sinks: Sinks,
        counters: Arc<Counters>,
    ) -> Result<Summary, PipelineError> {
        let Detector { plan, classifier } = self;
        let plan = &plan;
        let t0 = Instant::now();
        let batch = batch.max(1);
        let (frame_tx, frame_rx) = sync_channel::<Vec<LogRecord>>((FRAME_QUEUE / batch).max(1));
        let (win_tx, win_rx) = sync_channel::<Staged>(WINDOW_QUEUE);
        // Feature buffers of classified windows go back to the feature thread for reuse.
        let (spent_tx, spent_rx) = sync_channel::<Vec<f32>>(FEATURE_BUFFERS);
        let (alarm_tx, alarm_rx) = sync_channel::<(Record, Option<Instant>)>(1024);
        let result = std::thread::scope(|s| {
            let c = counters.clone();
            let features =
                s.spawn(move || feature_stage(plan, source, frame_rx, spent_rx, win_tx, &c));
            let c = counters.clone();
            let classify = s.spawn(move || {
                classify_stage(plan, source, classifier, win_rx, spent_tx, alarm_tx, &c)
            });
            let c = counters.clone();
            let (ready_tx, ready_rx) = sync_channel::<bool>(1);
            let sink = s.spawn(move || sink_loop(sinks, source, alarm_rx, &c, ready_tx));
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
            r.map_err(PipelineError::from)
        });
        result?;
        Ok(Summary::of(&counters, t0.elapsed().as_secs_f64()))
    }
}

/// The feature stage (its own thread, lowered priority): frames → windows, each located by
/// both bands; wheels found defective and a better placement on the map go first.
fn feature_stage(
    plan: &Plan,
    source: &str,
    frames: Receiver<Vec<LogRecord>>,
    spent: Receiver<Vec<f32>>,
    out: SyncSender<Staged>,
    c: &Counters,
) {
    let _span = tracing::info_span!("features").entered();
    lower_priority();
    let (settings, cfg_f) = (&plan.settings, &plan.features);
    let mut ex = FeatureExtractor::new(cfg_f, settings.window_rules(), settings.geometry());
    ex.watch_wheels(source);
    ex.set_gnss_model(settings.gnss.model());
    if let Some(r) = plan.route.clone() {
        ex.set_route(r);
    }
    ex.set_feature_pool(FeaturePool::filled(
        FEATURE_BUFFERS,
        cfg_f.scales * cfg_f.columns,
    ));
    let mut n = 0u64;
    let mut placed = None;
    let mut turns = 0;
    let mut watch = InputWatch::default();
    let mut send = |ex: &mut FeatureExtractor, ws: Vec<LocatedWindow>, streaming: bool| {
        // A wheel found defective goes first: it masks what its channel sees next.
        for v in ex.take_vehicle_alarms() {
            if out.send(Staged::Wheel(v)).is_err() {
                return false;
            }
        }
        if ex.turns() != turns {
            turns = ex.turns();
            placed = None;
            if out.send(Staged::NewPass).is_err() {
                return false;
            }
        }
        if let Some(p) = ex.placement().filter(|p| placement_news(&placed, p)) {
            placed = Some(p);
            if out.send(Staged::Placement(p)).is_err() {
                return false;
            }
        }
        for w in ws {
            let closed_at = streaming.then(Instant::now);
            let located = locate(ex, w, cfg_f, closed_at);
            if out.send(Staged::Window(Box::new(located))).is_err() {
                return false;
            }
        }
        true
    };
    for rec in frames.into_iter().flatten() {
        n += 1;
        for features in spent.try_iter() {
            ex.recycle(features);
        }
        let ws = ex.push(&rec);
        if !send(&mut ex, ws, true) {
            return;
        }
        if n.is_multiple_of(256) {
            publish_counts(c, &ex, rec.time_s());
            for change in watch.check(rec.time_s(), ex.last_heard()) {
                log_silence(&change);
            }
            c.silences.store(watch.silences, Ordering::Relaxed);
            c.channels_heard
                .store(heard_channels(ex.last_heard()), Ordering::Relaxed);
            c.channels_silent
                .store(watch.silent_channels(), Ordering::Relaxed);
        }
    }
    let last = ex.finish();
    send(&mut ex, last, false);
    publish_counts(c, &ex, f64::NAN);
}

/// The classifier stage (its own thread, lowered priority): each usable window through the
/// model, the verdicts through the alarm logic, the alarms placed on the map and handed to
/// the sink with the close of the window that completed them (for the latency).
fn classify_stage(
    plan: &Plan,
    source: &str,
    classifier: Classifier,
    windows: Receiver<Staged>,
    spent: SyncSender<Vec<f32>>,
    alarms: SyncSender<(Record, Option<Instant>)>,
    c: &Counters,
) {
    let _span = tracing::info_span!("classify").entered();
    lower_priority();
    let mut logic = AlarmLogic::new(
        plan.settings.alarms.clone(),
        plan.features.window_m,
        source,
        &classifier.info().label(),
    );
    // The feature thread watches the wheels.
    logic.hold_until_wheels_judged(crate::wheel::JUDGED_AFTER_M);
    let mut placer = AlarmPlacer::new(
        plan.route.as_ref().map(|m| m.route.clone()),
        plan.settings.gnss.sigma_m,
    );
    let mut out = Vec::new();
    let mut coverage = Coverage::new(source);
    // The latest window's time: what closes the coverage at a turn and at the end (the run's
    // own clock, so that a replay writes the same records).
    let mut last_s = 0.0;
    // The alarm logic works by the car's sides (the channels); alarms name the rail in the
    // direction of travel, the other one with the B end leading.
    let mut b_end_leading = false;
    let travel_rail = |out: &mut Vec<Alarm>, b_end_leading: bool| {
        if b_end_leading {
            for a in out.iter_mut() {
                a.rail = a.rail.other();
            }
        }
    };
    // Alarms carry the close of the window that completed them, for the latency.
    let deliver = |out: &mut Vec<Alarm>, closed_at: Option<Instant>| {
        for a in out.drain(..) {
            if alarms.send((Record::Track(a), closed_at)).is_err() {
                return false;
            }
        }
        true
    };
    // The coverage's closed stretches, placed on the map.
    let report_coverage = |coverage: &mut Coverage, placer: &AlarmPlacer, b_end_leading: bool| {
        for mut s in coverage.take(b_end_leading) {
            placer.place_stretch(&mut s);
            if alarms.send((Record::Coverage(s), None)).is_err() {
                return false;
            }
        }
        true
    };
    for staged in windows {
        let located = match staged {
            Staged::Window(w) => *w,
            Staged::NewPass => {
                coverage.finish(last_s);
                if !report_coverage(&mut coverage, &placer, b_end_leading) {
                    return;
                }
                placer.new_pass();
                continue;
            }
            Staged::Placement(p) => {
                let mut revised = placer.update(p);
                if !deliver(&mut revised, None) {
                    return;
                }
                continue;
            }
            Staged::Wheel(v) => {
                let ch =
                    2 * (v.axle.saturating_sub(1)) + u8::from(v.rail == crate::alarm::Rail::Right);
                logic.mask_channel(ch, v.defect.masked_classes());
                if alarms
                    .send((Record::Vehicle(v), Some(Instant::now())))
                    .is_err()
                {
                    return;
                }
                continue;
            }
        };
        let w = &located.window.window;
        last_s = w.time_s.1;
        coverage.window(w.channel, w.start_m, w.end_m, &w.flags, last_s);
        if !report_coverage(&mut coverage, &placer, located.window.b_end_leading) {
            return;
        }
        let verdict = w.flags.usable().then(|| classifier.classify(&w.features));
        // The severity of what the model calls a defect and the window reduced for people,
        // while it is at hand.
        let called = match &verdict {
            Some(Ok(p)) => Some(crate::model::argmax(p)).filter(|(k, _)| *k != 0),
            _ => None,
        };
        let (impact_contrast_db, low_contrast_db, corrugation_extent_m, evidence) = match called {
            Some((k, pk)) => {
                let at = located.spot(k);
                let (i, l) = located.severities_db(&plan.features);
                let e = WindowEvidence::of(
                    &w.features,
                    &plan.features,
                    w.channel,
                    (w.start_m, w.end_m),
                    (k as u8 + 1, pk),
                    at.chainage_m,
                );
                let corrugation = located.corrugation_extent_m(&plan.features);
                (i, l, Some(corrugation), Some(std::sync::Arc::new(e)))
            }
            None => (0.0, 0.0, None, None),
        };
        let Located {
            window: mut lw,
            impact,
            impact_power,
            low,
            low_power,
            impact_extent_m,
            low_extent_m,
            closed_at,
            ..
        } = located;
        // Never blocks: with the feature thread's pool full the buffer is freed.
        let _ = spent.try_send(std::mem::take(&mut lw.window.features));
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
        b_end_leading = lw.b_end_leading;
        // Every window's evidence, for whoever studies the alarm logic offline
        // (`RUST_LOG=axlewatch::pipeline=trace --log-format json`).
        tracing::trace!(
            channel = w.channel,
            start_m = w.start_m,
            end_m = w.end_m,
            bridged = w.flags.lost_samples > 0,
            impact_power,
            impact_m = impact.chainage_m,
            impact_extent_m = ?impact_extent_m,
            low_m = low.chainage_m,
            low_power,
            low_extent_m = ?low_extent_m,
            corrugation_extent_m = ?corrugation_extent_m,
            probabilities = ?p,
            "window classified"
        );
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
                impact_extent_m,
                low_extent_m,
                corrugation_extent_m,
                impact_contrast_db,
                low_contrast_db,
                evidence,
            },
            &mut out,
        );
        travel_rail(&mut out, b_end_leading);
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
    travel_rail(&mut out, b_end_leading);
    let mut revised = Vec::new();
    for a in &mut out {
        revised.extend(placer.place(a));
    }
    if deliver(&mut out, None) && deliver(&mut revised, None) {
        coverage.finish(last_s);
        report_coverage(&mut coverage, &placer, b_end_leading);
    }
    tracing::debug!(
        sightings = placer.landmark_sightings(),
        "welds and joints seen at listed ones"
    );
    c.lone_sightings
        .store(logic.lone_sightings, Ordering::Relaxed);
    c.wheel_sightings
        .store(logic.wheel_sightings, Ordering::Relaxed);
}

/// What the feature stage hands the classifier stage.
enum Staged {
    /// A window to classify.
    Window(Box<Located>),
    /// A wheel found defective.
    Wheel(VehicleAlarm),
    /// The run placed better on the map.
    Placement(crate::placement::Placement),
    /// The train turned round: a new pass along the map.
    NewPass,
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

/// A sensor that fell silent is a warning naming it; heard again, a note of how long.
fn log_silence(c: &Change) {
    let (what, lost, means) = match c.input {
        Input::Channel(ch) => (
            format!(
                "accelerometer channel {ch} (axle {}, {})",
                ch / 2 + 1,
                if ch % 2 == 0 { "left" } else { "right" }
            ),
            "silent",
            "its windows are lost",
        ),
        Input::Odometry => ("odometry".into(), "silent", "windows get no chainage"),
        Input::GnssFix => (
            "GNSS fix".into(),
            "lost",
            "positions are dead-reckoned from the odometer",
        ),
    };
    let silent_s = (c.silent_s * 10.0).round() / 10.0;
    if c.silent {
        tracing::warn!(
            last_heard_s = c.last_heard_s,
            "{what} {lost} for {silent_s} s: {means}"
        );
    } else {
        tracing::info!("{what} back after {silent_s} s");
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
}
