//! What a run counts: the counters the stages share (read by the status publisher while it
//! runs), the latency histograms, and the summary a finished run returns.

use hdrhistogram::Histogram;
use serde::Serialize;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Duration;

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
    /// Inputs that fell silent: an accelerometer channel, the odometry, the GNSS fix.
    pub silences: AtomicU64,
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
    /// Whether a write to the JSON-lines alarm log failed (it is closed since).
    pub alarm_log_failed: std::sync::atomic::AtomicBool,
    /// Status samples that could not be published.
    pub status_errors: AtomicU64,
    /// Accelerometer channels heard in this run (bit c: channel c).
    pub channels_heard: std::sync::atomic::AtomicU8,
    /// Accelerometer channels heard before but silent now (bit c: channel c).
    pub channels_silent: std::sync::atomic::AtomicU8,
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

/// A latency histogram (HdrHistogram, microseconds from 10 µs to 100 s, two significant
/// digits): constant memory on a run of any length, quantiles to within 1%.
#[derive(Debug)]
pub struct LatencyHistogram {
    us: Mutex<Histogram<u64>>,
}

/// The shortest and the longest latency told apart, µs; longer ones count as the longest.
const LATENCY_MIN_US: u64 = 10;
const LATENCY_MAX_US: u64 = 100_000_000;

impl Default for LatencyHistogram {
    fn default() -> Self {
        LatencyHistogram {
            us: Mutex::new(
                Histogram::new_with_bounds(LATENCY_MIN_US, LATENCY_MAX_US, 2)
                    .expect("valid histogram bounds"),
            ),
        }
    }
}

impl LatencyHistogram {
    /// Records one latency.
    pub fn record(&self, d: Duration) {
        let us = u64::try_from(d.as_micros()).unwrap_or(u64::MAX);
        if let Ok(mut h) = self.us.lock() {
            h.saturating_record(us);
        }
    }

    /// Latencies recorded.
    pub fn count(&self) -> u64 {
        self.us.lock().map(|h| h.len()).unwrap_or(0)
    }

    /// The `q`-quantile in seconds (the upper edge of its bucket); `None` before any record.
    pub fn quantile_s(&self, q: f64) -> Option<f64> {
        let h = self.us.lock().ok()?;
        (!h.is_empty()).then(|| h.value_at_quantile(q.clamp(0.0, 1.0)) as f64 * 1e-6)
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
    /// Inputs that fell silent (each logged when it did and when it was heard again).
    pub silences: u64,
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

impl Summary {
    /// The summary of a run that took `seconds`, from its counters.
    pub fn of(c: &Counters, seconds: f64) -> Summary {
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        Summary {
            frames: g(&c.frames),
            windows: g(&c.windows),
            flagged_windows: g(&c.flagged_windows),
            classified: g(&c.classified),
            lost_blocks: g(&c.lost_blocks),
            decode_errors: g(&c.decode_errors),
            corrupt_blocks: g(&c.corrupt_blocks),
            repaired_samples: g(&c.repaired_samples),
            rejected_position: g(&c.rejected_position),
            alarms: g(&c.alarms),
            alarm_revisions: g(&c.alarm_revisions),
            vehicle_alarms: g(&c.vehicle_alarms),
            lone_sightings: g(&c.lone_sightings),
            silences: g(&c.silences),
            wheel_sightings: g(&c.wheel_sightings),
            duplicate_alarms: g(&c.duplicate_alarms),
            model_errors: g(&c.model_errors),
            unlogged_alarms: g(&c.unlogged_alarms),
            status_errors: g(&c.status_errors),
            alarm_latency_p50_ms: c.alarm_latency.quantile_s(0.5).map(|s| s * 1e3),
            alarm_latency_p99_ms: c.alarm_latency.quantile_s(0.99).map(|s| s * 1e3),
            journal_commit_p50_ms: c.journal_commit.quantile_s(0.5).map(|s| s * 1e3),
            journal_commit_p99_ms: c.journal_commit.quantile_s(0.99).map(|s| s * 1e3),
            seconds,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn latency_quantiles_are_within_one_percent_of_the_exact_ones() {
        let h = LatencyHistogram::default();
        assert_eq!(h.quantile_s(0.5), None);
        // 1..=1000 ms: exact median 500 ms, p99 990 ms.
        for ms in 1..=1000u64 {
            h.record(Duration::from_millis(ms));
        }
        assert_eq!(h.count(), 1000);
        let p50 = h.quantile_s(0.5).unwrap();
        let p99 = h.quantile_s(0.99).unwrap();
        assert!((0.5..0.5 * 1.01).contains(&p50), "{p50}");
        assert!((0.99..0.99 * 1.01).contains(&p99), "{p99}");
        // Out of range values land in the end bins instead of being lost.
        h.record(Duration::from_secs(1000));
        h.record(Duration::ZERO);
        assert_eq!(h.count(), 1002);
    }
}
