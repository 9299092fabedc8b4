//! The sink stage: every alarm into the journal first (committed, so none is lost), then
//! published on iceoryx2, then the optional JSON-lines log and the caller's callback; and the
//! 1 Hz status sample. The journal and the publication are required: their failure stops the
//! run. The log and the status are optional: their failure is reported and counted, and
//! detection goes on.

use crate::alarm::{Alarm, Record};
use crate::bus::{AlarmBus, ServiceSettings, StatusPayload};
use crate::counters::Counters;
use crate::journal::Journal;
use crate::wheel::VehicleAlarm;
use std::io::Write;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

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

/// How often a run's counters are journalled (and once more at its end), for the report of a
/// journal: what a crash loses is at most this much of them.
const HEALTH_PERIOD: Duration = Duration::from_secs(60);

fn unix_now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or_default()
}

/// A required sink failed.
#[derive(Debug, thiserror::Error)]
pub enum SinkError {
    /// The journal failed: alarms can no longer be kept, so the pipeline stops.
    #[error(transparent)]
    Journal(#[from] crate::journal::JournalError),
    /// iceoryx2 failed.
    #[error(transparent)]
    Bus(#[from] crate::bus::BusError),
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
) -> Result<(), SinkError> {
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
) -> Result<(), SinkError> {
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
/// counted (alarms only: a coverage line lost is not an alarm lost), and detection goes on. After one the log is closed, so that no torn line is
/// followed by whole ones; the journal keeps every alarm (`axlewatch alarms` exports it).
fn write_line(jsonl: &mut Option<std::fs::File>, record: &Record, c: &Counters) {
    let alarm = !matches!(record, Record::Coverage(_));
    let Some(f) = jsonl.as_mut() else {
        if alarm && c.alarm_log_failed.load(Ordering::Relaxed) {
            c.unlogged_alarms.fetch_add(1, Ordering::Relaxed);
        }
        return;
    };
    let line = serde_json::to_string(record).expect("alarm records serialise") + "\n";
    if let Err(e) = f.write_all(line.as_bytes()) {
        c.alarm_log_failed.store(true, Ordering::Relaxed);
        c.unlogged_alarms
            .fetch_add(u64::from(alarm), Ordering::Relaxed);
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

/// Runs the sink stage until `rx` closes; `ready` says whether the sinks opened.
pub fn sink_loop(
    sinks: Sinks,
    source: &str,
    rx: Receiver<(Record, Option<Instant>)>,
    c: &Counters,
    ready: std::sync::mpsc::SyncSender<bool>,
) -> Result<(), SinkError> {
    let _span = tracing::info_span!("sink").entered();
    let (t0, started_s) = (Instant::now(), unix_now_s());
    let record_health = |journal: &mut Journal| {
        let summary = crate::counters::Summary::of(c, t0.elapsed().as_secs_f64());
        journal.record_health(source, started_s, unix_now_s(), &summary)
    };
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
        Ok::<_, SinkError>(bus)
    })();
    let _ = ready.send(opened.is_ok());
    let bus = opened?;
    let period = Duration::from_secs_f64(status_period_s.max(0.01));
    let mut next = Instant::now() + period;
    let mut next_health = Instant::now() + HEALTH_PERIOD;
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
            Ok((Record::Coverage(s), _)) => {
                // Journalled and logged; a replay after a restart adds nothing twice.
                if journal.commit_coverage(&s)? {
                    let record = Record::Coverage(s);
                    write_line(&mut jsonl, &record, c);
                    on_alarm(&record);
                }
            }
            Err(RecvTimeoutError::Disconnected) => break,
            Err(RecvTimeoutError::Timeout) => {}
        }
        if Instant::now() >= next_health {
            next_health += HEALTH_PERIOD;
            record_health(&mut journal)?;
        }
        if Instant::now() >= next {
            next += period;
            if let Some(b) = &bus {
                let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
                let (frames, windows, lost) = (g(&c.frames), g(&c.windows), g(&c.lost_blocks));
                let pos = c.last_position.lock().map(|p| *p).unwrap_or_default();
                let silent = c.channels_silent.load(Ordering::Relaxed);
                let dt = period.as_secs_f64();
                let sent = b.status(StatusPayload {
                    time_s: unix_now_s(),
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
                    healthy: u8::from(frames > last_frames && lost == last_lost && silent == 0),
                    position_valid: u8::from(pos.5),
                    channels_heard: c.channels_heard.load(Ordering::Relaxed),
                    channels_silent: silent,
                    reserved: [0; 4],
                });
                if let Err(e) = sent {
                    report_sink_error(&c.status_errors, "cannot publish the status", &e);
                }
                (last_frames, last_windows, last_lost) = (frames, windows, lost);
            }
        }
    }
    record_health(&mut journal)?;
    if let Some(f) = jsonl.as_mut() {
        if let Err(e) = f.sync_all() {
            c.unlogged_alarms.fetch_add(1, Ordering::Relaxed);
            tracing::error!(error = %e, "cannot sync the JSON-lines alarm log: its last lines may be lost");
        }
    }
    Ok(())
}
