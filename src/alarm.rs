//! From classified windows to alarms a maintenance crew can act on.
//!
//! A window whose most probable class is a defect (TSS2..TSS10) above that class's threshold
//! is a *sighting*, located within the window where that class's signature is loudest
//! ([`crate::locate`]). Sightings
//! on one rail within `merge_radius_m` are one defect: the two overlapping windows of one axle
//! count once, successive axles are *confirmations*. A defect closes once every axle that
//! reports on its rail has passed it (or nothing has been seen near it for
//! [`STALE_AFTER_S`]); it becomes an alarm when confirmed by `min_confirmations` axles or when
//! one window alone reached `high_confidence` — for a class located by impact power, a window
//! none of whose samples was lost: the straight line that bridges a lost block alters the
//! high frequencies impacts are recognised by, so such a window needs a second axle (welds and
//! fastener defects, 30–60 Hz over ~0.1 s, are not at stake). Each defect yields at most one
//! alarm.
//!
//! A defect on the track is under every axle of its rail. So one axle alone raises no alarm
//! when another axle over that rail passed the spot with a clean window (no lost samples) and
//! saw nothing there: what one wheel alone sees is that wheel's (a flat, an out-of-round
//! tread) or the model's error. A single window still raises one where the other axles'
//! channels are dead (no window there), degraded (lost samples) or masked by a known wheel
//! defect ([`AlarmLogic::mask_channel`]).
//!
//! A wheel is judged only after [`crate::wheel::JUDGED_AFTER_M`] of travel, so a flat's
//! impacts near the start of a run would raise track alarms before its vehicle alarm masks
//! them. With [`AlarmLogic::hold_until_wheels_judged`], defects that close before every
//! reporting channel has travelled that far are held and judged once it has, without the
//! sightings that the masks known by then cover.
//!
//! The wheelset is rigid: an impact on one rail also shakes the other rail's axle box, and the
//! model may call that a defect too. A defect with, on the other rail within
//! `merge_radius_m`, one whose impact power is [`CROSSTALK_RATIO`] times its own is that
//! one's echo and raises no alarm.

use crate::config::AlarmSettings;
use crate::locate::{located_low, Spot};
use crate::model::CLASSES;
pub use crate::protocol::Rail;
use axlewatch_wire::utc::rfc3339;
use serde::{Deserialize, Serialize};

/// A candidate that no axle has added to for this long (sensor lost, train stopped) closes.
pub const STALE_AFTER_S: f64 = 30.0;

/// How much more impact power (≥ [`crate::locate::LOCATE_IMPACT_MIN_HZ`], at the peak
/// column) the other rail must show at the same place for a defect to be its echo through the
/// wheelset. In the simulator an impact's echo is 14–20× weaker than the impact; real defects on both rails
/// (corrugation, fasteners) and welds, which have little impact power, are within 3×.
pub const CROSSTALK_RATIO: f64 = 4.0;

/// Closed candidates remembered for the echo test of the other rail's.
const CLOSED_MEMORY: usize = 32;

/// How far behind a channel's latest window its clean coverage is remembered, m: past the
/// last axle (14.8 m behind the first) with room for a candidate that waits on a silent one.
const COVERAGE_MEMORY_M: f64 = 2000.0;

/// One classified window.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// Accelerometer channel (axle = channel / 2 + 1, rail = channel % 2: 0 left, 1 right).
    pub channel: u8,
    /// Window start chainage (of this axle), m.
    pub start_m: f64,
    /// Window end chainage, m.
    pub end_m: f64,
    /// Host time at the window's end, Unix seconds.
    pub time_s: f64,
    /// Mean speed over the window.
    pub speed_mps: f64,
    /// Chainage uncertainty.
    pub sigma_m: f64,
    /// Whether some of its samples were lost and bridged.
    pub bridged: bool,
    /// Power in the impact band (≥ [`crate::locate::LOCATE_IMPACT_MIN_HZ`]) at the impact
    /// spot's column.
    pub impact_power: f64,
    /// Class probabilities TSS1..TSS10.
    pub probabilities: [f32; CLASSES],
    /// Where in the window the most power at or above
    /// [`crate::locate::LOCATE_IMPACT_MIN_HZ`] is.
    pub impact: Spot,
    /// Where in the window the most power in [`crate::locate::LOCATE_LOW_HZ`] is.
    pub low: Spot,
}

impl Verdict {
    /// Where a defect of class `k` (0-based) lies in this window.
    pub fn spot(&self, k: usize) -> Spot {
        if located_low(k) {
            self.low
        } else {
            self.impact
        }
    }
}

/// An alarm: the JSON-lines record, the journal's row and the iceoryx2 payload's content.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Alarm {
    /// Unique and deterministic for a source: replaying a run gives the same ids.
    pub id: String,
    /// When the first confirming window ended, RFC 3339 UTC.
    pub time_utc: String,
    /// The same, Unix seconds.
    pub time_s: f64,
    /// Located chainage (mean of the confirming axles' peak locations), m.
    pub chainage_m: f64,
    /// Latitude, degrees (WGS 84).
    pub lat: f64,
    /// Longitude, degrees (WGS 84).
    pub lon: f64,
    /// 1σ along-track uncertainty of `lat`/`lon` (and `route_chainage_m`), m: with a track
    /// map the placement filter's ([`crate::placement`]), without one the GNSS receiver's.
    pub position_sigma_m: f64,
    /// With a track map: where `lat`/`lon` lie along the map's line from its first vertex, m
    /// (the key passes are merged on); absent without a map.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub route_chainage_m: Option<f64>,
    /// With a track map: the rail named in the map's direction (left of a traveller going
    /// towards increasing route chainage): `rail` on a run along the map, the other one on a
    /// run against it. Absent without a map.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub route_rail: Option<Rail>,
    /// 0 when first published; a later, better position publishes the alarm again with the
    /// same id and a higher revision (the latest revision replaces the earlier ones).
    #[serde(default)]
    pub revision: u32,
    /// Speed when seen.
    pub speed_mps: f64,
    /// Which rail.
    pub rail: Rail,
    /// The axles (1..4) that saw it.
    pub axles: Vec<u8>,
    /// 1..=10.
    pub tss: u8,
    /// The class's name.
    pub class: String,
    /// Mean probability of `tss` over the confirming windows.
    pub confidence: f32,
    /// Mean class probabilities over the confirming windows.
    pub probabilities: [f32; CLASSES],
    /// Axles that saw it.
    pub confirmations: u32,
    /// The model that classified it.
    pub model: String,
}

/// A line of the JSON-lines alarm log: `"target": "track"` for a track defect, `"vehicle"`
/// for a defective wheel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "target", rename_all = "lowercase")]
pub enum Record {
    /// A defect on the track.
    Track(Alarm),
    /// A defect of the car's own wheels.
    Vehicle(crate::wheel::VehicleAlarm),
}

/// The best sighting of one axle.
#[derive(Debug, Clone)]
struct AxleSighting {
    confidence: f32,
    /// Whether this window may raise an alarm alone (see [`AxleSighting::rank`]).
    alone: bool,
    /// Where this window locates the sighting's class.
    at: Spot,
    verdict: Verdict,
}

impl AxleSighting {
    /// Which of two sightings of one axle to keep: one that may raise an alarm alone before
    /// one that may not (a surer one must not hide it), then the surer. A window with bridged
    /// samples may not when its class is located by impact power: the bridge's straight line
    /// alters the high frequencies impacts are recognised by, but not the 30–60 Hz cycles of
    /// a weld or fastener defect, over ~0.1 s.
    fn rank(&self) -> (bool, f32) {
        (self.alone, self.confidence)
    }
}

#[derive(Debug, Clone)]
struct Candidate {
    rail: Rail,
    /// Best sighting per axle (index axle − 1).
    axles: [Option<AxleSighting>; 4],
    last_time_s: f64,
}

impl Candidate {
    /// Where the candidate lies: the mean of its sightings (axles ≤ merge radius apart, so
    /// the mean latitude/longitude is on the track at the mean chainage).
    fn at(&self) -> Spot {
        let (mut sum, mut n) = ((0.0, 0.0, 0.0), 0.0);
        for p in self.axles.iter().flatten().map(|s| &s.at) {
            sum = (sum.0 + p.chainage_m, sum.1 + p.lat, sum.2 + p.lon);
            n += 1.0;
        }
        let n = f64::max(n, 1.0);
        Spot {
            chainage_m: sum.0 / n,
            lat: sum.1 / n,
            lon: sum.2 / n,
        }
    }

    fn impact_power(&self) -> f64 {
        self.axles
            .iter()
            .flatten()
            .map(|s| s.verdict.impact_power)
            .fold(0.0, f64::max)
    }

    fn max_confidence(&self) -> f32 {
        self.axles
            .iter()
            .flatten()
            .filter(|s| s.alone)
            .map(|s| s.confidence)
            .fold(0.0, f32::max)
    }
}

/// The alarm logic of one run.
pub struct AlarmLogic {
    settings: AlarmSettings,
    source: String,
    model: String,
    window_m: f64,
    open: Vec<Candidate>,
    /// (rail, chainage, impact power) of recently closed candidates.
    closed: std::collections::VecDeque<(Rail, f64, f64)>,
    /// Latest window start per channel.
    progress_m: Vec<Option<f64>>,
    /// Per channel, the stretches its clean windows covered, in chainage order.
    coverage: Vec<std::collections::VecDeque<(f64, f64)>>,
    /// Per channel, the classes (bit k: 0-based class k) whose sightings a known wheel
    /// defect masks; a masked channel is no witness that the track is healthy.
    masked: Vec<u16>,
    /// Defects dropped as the echo of a stronger one on the other rail.
    pub echoes: u64,
    /// Single-axle defects dropped because another axle passed the spot clean.
    pub lone_sightings: u64,
    /// Held defects left with no sighting once the wheel masks known at judgment applied.
    pub wheel_sightings: u64,
    /// With [`Self::hold_until_wheels_judged`]: the travel after which a channel is judged.
    hold_m: Option<f64>,
    /// First window start per channel.
    first_m: Vec<Option<f64>>,
    /// Latest window time per channel.
    seen_s: Vec<Option<f64>>,
    /// Defects closed while holding.
    held: Vec<Candidate>,
}

impl AlarmLogic {
    /// Alarm logic for windows of `window_m`; `source` makes ids unique per run and `model`
    /// labels the records.
    pub fn new(settings: AlarmSettings, window_m: f64, source: &str, model: &str) -> AlarmLogic {
        AlarmLogic {
            settings,
            source: source.to_string(),
            model: model.to_string(),
            window_m,
            open: Vec::new(),
            closed: std::collections::VecDeque::new(),
            echoes: 0,
            lone_sightings: 0,
            wheel_sightings: 0,
            hold_m: None,
            first_m: vec![None; crate::protocol::MAX_CHANNELS as usize],
            seen_s: vec![None; crate::protocol::MAX_CHANNELS as usize],
            held: Vec::new(),
            progress_m: vec![None; crate::protocol::MAX_CHANNELS as usize],
            coverage: vec![Default::default(); crate::protocol::MAX_CHANNELS as usize],
            masked: vec![0; crate::protocol::MAX_CHANNELS as usize],
        }
    }

    /// From now on, `channel`'s sightings of the classes in `classes` (bit k: 0-based class
    /// k) are its wheel's, not the track's: they make no candidate, and the channel is no
    /// witness of healthy track. Masks add up.
    pub fn mask_channel(&mut self, channel: u8, classes: u16) {
        if let Some(m) = self.masked.get_mut(channel as usize) {
            *m |= classes;
        }
    }

    /// Whether a known wheel defect masks `channel`'s sightings of class `k` (0-based).
    fn masks(&self, channel: usize, k: usize) -> bool {
        self.masked
            .get(channel)
            .is_some_and(|m| m & (1 << k as u16) != 0)
    }

    /// Holds the defects that close before every channel that reports has travelled
    /// `judged_after_m` from its first window (the wheel monitor's verdict), and judges them
    /// then, without the sightings masked by then.
    pub fn hold_until_wheels_judged(&mut self, judged_after_m: f64) {
        self.hold_m = Some(judged_after_m);
    }

    /// Whether some channel still reporting at `now_s` has not yet travelled the hold
    /// distance (one silent for [`STALE_AFTER_S`] holds nothing up).
    fn holding(&self, now_s: f64) -> bool {
        let Some(h) = self.hold_m else { return false };
        (0..self.first_m.len()).any(|ch| {
            matches!(
                (self.first_m[ch], self.progress_m[ch], self.seen_s[ch]),
                (Some(f), Some(p), Some(t)) if p - f < h && now_s - t <= STALE_AFTER_S
            )
        })
    }

    /// Remembers that `channel` looked at `start_m..end_m` with a clean window.
    fn cover(&mut self, channel: usize, start_m: f64, end_m: f64) {
        let Some(c) = self.coverage.get_mut(channel) else {
            return;
        };
        match c.back_mut() {
            Some(last) if start_m <= last.1 && end_m >= last.0 => {
                *last = (last.0.min(start_m), last.1.max(end_m));
            }
            _ => c.push_back((start_m, end_m)),
        }
        while c
            .front()
            .is_some_and(|f| f.1 < end_m - COVERAGE_MEMORY_M && c.len() > 1)
        {
            c.pop_front();
        }
    }

    /// Whether an axle other than `except` (0-based) over `rail` passed `at_m` with a clean,
    /// unmasked window.
    fn witnessed_clean(&self, rail: Rail, at_m: f64, except: usize) -> bool {
        (0..4).filter(|&a| a != except).any(|axle| {
            let ch = 2 * axle + usize::from(rail == Rail::Right);
            self.masked[ch] == 0
                && self.coverage[ch]
                    .iter()
                    .any(|&(a, b)| a <= at_m && at_m <= b)
        })
    }

    /// Candidates not yet closed.
    pub fn open_candidates(&self) -> usize {
        self.open.len()
    }

    /// Adds one classified window; alarms that closed are appended to `out`.
    pub fn push(&mut self, v: Verdict, out: &mut Vec<Alarm>) {
        let ch = v.channel as usize;
        if ch < self.progress_m.len() {
            self.first_m[ch].get_or_insert(v.start_m);
            self.seen_s[ch] = Some(v.time_s);
            self.progress_m[ch] = Some(self.progress_m[ch].map_or(v.start_m, |p| p.max(v.start_m)));
        }
        if !v.bridged {
            self.cover(ch, v.start_m, v.end_m);
        }
        let (k, p) = crate::model::argmax(&v.probabilities);
        let axle = (v.channel / 2) as usize;
        let masked = self.masks(ch, k);
        if k != 0 && !masked && p as f64 >= self.settings.min_confidence[k] && axle < 4 {
            let rail = Rail::of_channel(v.channel);
            let r = self.settings.merge_radius_m;
            let time_s = v.time_s;
            let at = v.spot(k);
            let sighting = AxleSighting {
                confidence: p,
                alone: !v.bridged || located_low(k),
                at,
                verdict: v.clone(),
            };
            match self
                .open
                .iter_mut()
                .filter(|c| c.rail == rail)
                .map(|c| ((c.at().chainage_m - at.chainage_m).abs(), c))
                .filter(|(d, _)| *d <= r)
                .min_by(|a, b| a.0.total_cmp(&b.0))
            {
                Some((_, c)) => {
                    if c.axles[axle]
                        .as_ref()
                        .is_none_or(|s| s.rank() < sighting.rank())
                    {
                        c.axles[axle] = Some(sighting);
                    }
                    c.last_time_s = c.last_time_s.max(time_s);
                }
                None => {
                    let mut axles: [Option<AxleSighting>; 4] = Default::default();
                    axles[axle] = Some(sighting);
                    self.open.push(Candidate {
                        rail,
                        axles,
                        last_time_s: time_s,
                    });
                }
            }
        }
        self.close(Some(v.time_s), out);
    }

    /// Closes every open candidate (end of the run).
    pub fn finish(&mut self, out: &mut Vec<Alarm>) {
        self.close(None, out);
    }

    fn close(&mut self, now_s: Option<f64>, out: &mut Vec<Alarm>) {
        let reach = self.settings.merge_radius_m + self.window_m;
        let mut i = 0;
        while i < self.open.len() {
            let c = &self.open[i];
            let at = c.at().chainage_m;
            let rail = c.rail;
            let passed = |(ch, p): (usize, &Option<f64>)| {
                Rail::of_channel(ch as u8) != rail || p.is_none_or(|p| p > at + reach)
            };
            let done = match now_s {
                None => true,
                Some(t) => {
                    self.progress_m.iter().enumerate().all(passed)
                        || t - c.last_time_s > STALE_AFTER_S
                }
            };
            if done {
                let c = self.open.swap_remove(i);
                self.closed.push_back((rail, at, c.impact_power()));
                if self.closed.len() > CLOSED_MEMORY {
                    self.closed.pop_front();
                }
                if now_s.is_some_and(|t| self.holding(t)) {
                    self.held.push(c);
                } else {
                    self.judge(c, out);
                }
            } else {
                i += 1;
            }
        }
        if !self.held.is_empty() && now_s.is_none_or(|t| !self.holding(t)) {
            for c in std::mem::take(&mut self.held) {
                self.judge(c, out);
            }
        }
        out.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
    }

    /// A closed defect: an echo, one axle's alone, or an alarm.
    fn judge(&mut self, mut c: Candidate, out: &mut Vec<Alarm>) {
        // Sightings a wheel mask learnt since are the wheel's.
        for (axle, s) in c.axles.iter_mut().enumerate() {
            let ch = 2 * axle + usize::from(c.rail == Rail::Right);
            let k = s
                .as_ref()
                .map(|s| crate::model::argmax(&s.verdict.probabilities).0);
            if k.is_some_and(|k| self.masks(ch, k)) {
                *s = None;
            }
        }
        if c.axles.iter().all(Option::is_none) {
            self.wheel_sightings += 1;
            return;
        }
        let (rail, at) = (c.rail, c.at().chainage_m);
        let power = c.impact_power();
        let echo = self.louder_on_other_rail(rail, at, power);
        tracing::debug!(
            ?rail,
            chainage_m = at,
            impact_power = power,
            echo,
            "defect closed"
        );
        let lone = c.axles.iter().flatten().count() == 1;
        let lone_axle = c.axles.iter().position(Option::is_some).unwrap_or(0);
        if echo {
            self.echoes += 1;
        } else if lone
            && self.settings.min_confirmations > 1
            && self.witnessed_clean(rail, at, lone_axle)
        {
            tracing::debug!(
                ?rail,
                chainage_m = at,
                axle = lone_axle + 1,
                "one axle alone, the others passed clean"
            );
            self.lone_sightings += 1;
        } else if let Some(a) = self.alarm_of(&c) {
            out.push(a);
        }
    }

    /// Whether the other rail has, within the merge radius of `at_m`, a defect (open or just
    /// closed) with [`CROSSTALK_RATIO`] times `power`.
    fn louder_on_other_rail(&self, rail: Rail, at_m: f64, power: f64) -> bool {
        let r = self.settings.merge_radius_m;
        let open = self
            .open
            .iter()
            .map(|c| (c.rail, c.at().chainage_m, c.impact_power()));
        let closed = self.closed.iter().copied();
        open.chain(closed).any(|(r2, at2, p2)| {
            r2 != rail && (at2 - at_m).abs() <= r && p2 >= CROSSTALK_RATIO * power
        })
    }

    fn alarm_of(&self, c: &Candidate) -> Option<Alarm> {
        let seen: Vec<(u8, &AxleSighting)> = c
            .axles
            .iter()
            .enumerate()
            .filter_map(|(i, s)| s.as_ref().map(|s| (i as u8 + 1, s)))
            .collect();
        let confirmations = seen.len() as u32;
        if confirmations < self.settings.min_confirmations
            && (c.max_confidence() as f64) < self.settings.high_confidence
        {
            return None;
        }
        let mut mean = [0f32; CLASSES];
        for (_, s) in &seen {
            for (m, p) in mean.iter_mut().zip(s.verdict.probabilities) {
                *m += p / confirmations as f32;
            }
        }
        let (k, confidence) = best_defect_class(&mean);
        if (confidence as f64) < self.settings.min_alarm_confidence[k] {
            tracing::debug!(
                tss = k + 1,
                confidence,
                "below the class's alarm confidence"
            );
            return None;
        }
        let first = seen
            .iter()
            .map(|(_, s)| &s.verdict)
            .min_by(|a, b| a.time_s.total_cmp(&b.time_s))
            .expect("a candidate has a sighting");
        let at = c.at();
        let chainage_m = at.chainage_m;
        Some(Alarm {
            id: format!(
                "{}:{}:{:.3}:{:.6}",
                self.source,
                match c.rail {
                    Rail::Left => "L",
                    Rail::Right => "R",
                },
                chainage_m,
                first.time_s
            ),
            time_utc: rfc3339(first.time_s),
            time_s: first.time_s,
            chainage_m,
            lat: at.lat,
            lon: at.lon,
            position_sigma_m: first.sigma_m,
            route_chainage_m: None,
            route_rail: None,
            revision: 0,
            speed_mps: first.speed_mps,
            rail: c.rail,
            axles: seen.iter().map(|(a, _)| *a).collect(),
            tss: k as u8 + 1,
            class: crate::TRACK_SERVICE_STATES[k].to_string(),
            confidence,
            probabilities: mean,
            confirmations,
            model: self.model.clone(),
        })
    }
}

/// The most probable defect class (0-based, never TSS1) and its probability.
fn best_defect_class(p: &[f32; CLASSES]) -> (usize, f32) {
    (1..CLASSES).fold((1, p[1]), |b, k| if p[k] > b.1 { (k, p[k]) } else { b })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn verdict(channel: u8, start_m: f64, peak_m: f64, tss: usize, p: f32, t: f64) -> Verdict {
        let mut probabilities = [(1.0 - p) / 9.0; CLASSES];
        probabilities[tss - 1] = p;
        Verdict {
            channel,
            start_m,
            end_m: start_m + 6.4,
            time_s: t,
            speed_mps: 10.0,
            sigma_m: 0.3,
            bridged: false,
            impact_power: 1.0,
            probabilities,
            impact: Spot {
                chainage_m: peak_m,
                lat: 31.2,
                lon: 121.4,
            },
            low: Spot {
                chainage_m: peak_m,
                lat: 31.2,
                lon: 121.4,
            },
        }
    }

    fn logic(min_confirmations: u32) -> AlarmLogic {
        AlarmLogic::new(
            AlarmSettings {
                min_confirmations,
                ..AlarmSettings::default()
            },
            6.4,
            "test",
            "m",
        )
    }

    /// Feeds the windows of 4 axles (channels 0, 2, 4, 6: left rail) over 0..200 m, with a
    /// defect seen by `seeing` axles at 100.2 m (two overlapping windows each).
    fn run(l: &mut AlarmLogic, seeing: &[u8], p: f32) -> Vec<Alarm> {
        let mut out = Vec::new();
        let offsets = [0.0, 2.2, 12.6, 14.8];
        let mut t = 0.0;
        for step in 0..70 {
            let front = step as f64 * 3.2;
            for (axle, off) in offsets.iter().enumerate() {
                let start = front - off;
                if start < 0.0 {
                    continue;
                }
                t += 0.01;
                let ch = 2 * axle as u8;
                let holds = start <= 100.2 && 100.2 < start + 6.4;
                let v = if holds && seeing.contains(&(axle as u8 + 1)) {
                    verdict(ch, start, 100.2 + 0.05 * axle as f64, 2, p, t)
                } else {
                    verdict(ch, start, start + 3.2, 1, 0.9, t)
                };
                l.push(v, &mut out);
            }
        }
        l.finish(&mut out);
        out
    }

    #[test]
    fn successive_axles_make_one_confirmed_alarm() {
        let mut l = logic(2);
        let a = run(&mut l, &[1, 2, 3, 4], 0.8);
        assert_eq!(a.len(), 1, "{a:#?}");
        assert_eq!(a[0].confirmations, 4);
        assert_eq!(a[0].axles, vec![1, 2, 3, 4]);
        assert_eq!(a[0].tss, 2);
        assert_eq!(a[0].rail, Rail::Left);
        assert!(
            (a[0].chainage_m - 100.275).abs() < 1e-9,
            "{}",
            a[0].chainage_m
        );
        assert!((a[0].confidence - 0.8).abs() < 1e-6);
        assert_eq!(l.open_candidates(), 0);
    }

    #[test]
    fn one_axle_is_not_enough_unless_very_sure_and_alone_on_its_rail() {
        assert!(run(&mut logic(2), &[3], 0.8).is_empty());
        // Sure, but the other three axles passed the spot with clean windows: the wheel's.
        let mut l = logic(2);
        assert!(run(&mut l, &[3], 0.99).is_empty());
        assert_eq!(l.lone_sightings, 1);
        // Alone on its rail (the others dead): one sure window is enough.
        let mut l = logic(2);
        let mut out = Vec::new();
        l.push(verdict(4, 98.0, 100.2, 2, 0.99, 1.0), &mut out);
        l.push(verdict(4, 200.0, 203.0, 1, 0.9, 2.0), &mut out);
        l.finish(&mut out);
        assert_eq!((out.len(), out[0].confirmations), (1, 1));
        // An operator asking for one confirmation gets single-axle alarms.
        assert_eq!(run(&mut logic(1), &[3], 0.8).len(), 1);
    }

    /// Axle 3 alone sees a sure defect at 100.2 m; the other axles' windows over the spot are
    /// `bridged` (lost samples) or the axles are `masked`.
    fn lone_sighting_with(bridged: bool, masked: bool) -> Vec<Alarm> {
        let mut l = logic(2);
        if masked {
            for ch in [0, 2, 6] {
                l.mask_channel(ch, u16::MAX);
            }
        }
        let mut out = Vec::new();
        for (i, ch) in [0u8, 2, 4, 6].into_iter().enumerate() {
            let mut v = if ch == 4 {
                verdict(ch, 97.0, 100.2, 2, 0.99, 1.0 + i as f64)
            } else {
                verdict(ch, 97.0, 100.0, 1, 0.9, 1.0 + i as f64)
            };
            v.bridged = bridged && ch != 4;
            l.push(v, &mut out);
        }
        for ch in [0u8, 2, 4, 6] {
            l.push(verdict(ch, 200.0, 203.0, 1, 0.9, 10.0), &mut out);
        }
        l.finish(&mut out);
        out
    }

    #[test]
    fn a_lone_sure_window_counts_where_the_other_axles_are_degraded_or_masked() {
        assert!(lone_sighting_with(false, false).is_empty());
        assert_eq!(lone_sighting_with(true, false).len(), 1, "others degraded");
        assert_eq!(lone_sighting_with(false, true).len(), 1, "others masked");
    }

    #[test]
    fn a_masked_channel_makes_no_candidate_of_the_classes_its_wheel_masks() {
        let squat_bit = 1 << 1;
        for (mask, expected) in [(0u16, 1usize), (squat_bit, 0), (1 << 5, 1)] {
            let mut l = logic(1);
            l.mask_channel(4, mask);
            let mut out = Vec::new();
            l.push(verdict(4, 98.0, 100.0, 2, 0.9, 1.0), &mut out);
            l.finish(&mut out);
            assert_eq!(out.len(), expected, "mask {mask:#b}");
        }
    }

    #[test]
    fn a_window_with_bridged_samples_alone_raises_no_impact_alarm() {
        let single = |tss: usize, bridged: bool| {
            let mut l = logic(2);
            let mut out = Vec::new();
            let mut v = verdict(0, 100.0, 102.0, tss, 0.99, 1.0);
            v.bridged = bridged;
            l.push(v, &mut out);
            l.finish(&mut out);
            out.len()
        };
        assert_eq!(single(2, false), 1, "a whole window that sure is enough");
        assert_eq!(single(2, true), 0, "a bridged gap alters the impact band");
        assert_eq!(single(7, true), 1, "a fastener defect shows at 30-60 Hz");
        assert_eq!(single(6, true), 1, "a weld shows at 30-60 Hz");
    }

    #[test]
    fn a_surer_bridged_window_does_not_hide_a_whole_one_that_is_sure_enough() {
        for bridged_first in [false, true] {
            let mut l = logic(2);
            let mut out = Vec::new();
            let whole = verdict(0, 100.0, 102.0, 2, 0.97, 1.0);
            let mut bridged = verdict(0, 100.1, 102.1, 2, 0.99, 1.1);
            bridged.bridged = true;
            let (a, b) = if bridged_first {
                (bridged, whole)
            } else {
                (whole, bridged)
            };
            l.push(a, &mut out);
            l.push(b, &mut out);
            l.finish(&mut out);
            assert_eq!(out.len(), 1, "bridged first: {bridged_first}");
            assert_eq!(out[0].confirmations, 1);
        }
    }

    #[test]
    fn the_echo_of_an_impact_on_the_other_rail_raises_no_alarm() {
        // Axle by axle, both rails' windows at one place: the left one loud (the impact), the
        // right one 15x quieter (its echo through the wheelset) or nearly as loud (a defect on
        // both rails).
        let both = |right_power: f64| {
            let mut l = logic(2);
            let mut out = Vec::new();
            for axle in 0..4u8 {
                let t = 1.0 + axle as f64;
                let mut left = verdict(2 * axle, 100.0, 102.0, 4, 0.9, t);
                left.impact_power = 15.0;
                let mut right = verdict(2 * axle + 1, 100.0, 102.02, 2, 0.9, t);
                right.impact_power = right_power;
                l.push(left, &mut out);
                l.push(right, &mut out);
            }
            l.finish(&mut out);
            let rails: Vec<Rail> = out.iter().map(|a| a.rail).collect();
            (rails, l.echoes)
        };
        assert_eq!(both(1.0), (vec![Rail::Left], 1));
        let (rails, echoes) = both(5.0);
        assert_eq!((rails.len(), echoes), (2, 0), "{rails:?}");
    }

    #[test]
    fn alarms_close_once_the_last_axle_has_passed() {
        let mut l = logic(2);
        let mut out = Vec::new();
        for axle in 0..4u8 {
            l.push(
                verdict(2 * axle, 98.0, 100.0, 4, 0.9, 1.0 + axle as f64),
                &mut out,
            );
        }
        assert!(out.is_empty() && l.open_candidates() == 1);
        // Left-rail channels move on; a right-rail window changes nothing.
        l.push(verdict(1, 200.0, 203.0, 1, 0.9, 5.0), &mut out);
        assert!(out.is_empty());
        for axle in 0..4u8 {
            l.push(verdict(2 * axle, 120.0, 123.0, 1, 0.9, 6.0), &mut out);
        }
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].tss, 4);
    }

    #[test]
    fn defects_on_other_rails_or_further_apart_stay_apart() {
        let mut l = logic(1);
        let mut out = Vec::new();
        l.push(verdict(0, 98.0, 100.0, 2, 0.9, 1.0), &mut out);
        l.push(verdict(1, 98.0, 100.0, 2, 0.9, 1.0), &mut out);
        l.push(verdict(2, 98.0, 101.5, 2, 0.9, 1.1), &mut out);
        l.finish(&mut out);
        assert_eq!(out.len(), 3);
    }

    #[test]
    fn below_threshold_is_no_sighting() {
        let mut l = AlarmLogic::new(
            AlarmSettings {
                min_confirmations: 1,
                min_confidence: [0.95; CLASSES],
                ..AlarmSettings::default()
            },
            6.4,
            "t",
            "m",
        );
        let mut out = Vec::new();
        l.push(verdict(0, 98.0, 100.0, 2, 0.9, 1.0), &mut out);
        l.finish(&mut out);
        assert!(out.is_empty());
    }

    /// Four axles on the left rail over 0..300 m; `seeing` axles see a squat at 40.2 m; the
    /// wheels of `defective` axles are found defective (squats masked) when the train is at
    /// 130 m. Returns the alarms with the time each came out.
    fn near_the_start(hold: bool, seeing: &[u8], defective: &[u8]) -> (Vec<(Alarm, f64)>, u64) {
        let mut l = logic(2);
        if hold {
            l.hold_until_wheels_judged(crate::wheel::JUDGED_AFTER_M);
        }
        let (mut out, mut timed) = (Vec::new(), Vec::new());
        let offsets = [0.0, 2.2, 12.6, 14.8];
        let mut t = 0.0;
        for step in 0..100 {
            let front = step as f64 * 3.2;
            if (front - 130.0).abs() < 1.6 {
                for &a in defective {
                    l.mask_channel(2 * (a - 1), 1 << 1);
                }
            }
            for (axle, off) in offsets.iter().enumerate() {
                let start = front - off;
                if start < 0.0 {
                    continue;
                }
                t += 0.01;
                let holds = start <= 40.2 && 40.2 < start + 6.4;
                let v = if holds && seeing.contains(&(axle as u8 + 1)) {
                    verdict(2 * axle as u8, start, 40.2, 2, 0.9, t)
                } else {
                    verdict(2 * axle as u8, start, start + 3.2, 1, 0.9, t)
                };
                l.push(v, &mut out);
                timed.extend(out.drain(..).map(|a| (a, front)));
            }
        }
        l.finish(&mut out);
        timed.extend(out.drain(..).map(|a| (a, f64::INFINITY)));
        (timed, l.wheel_sightings)
    }

    #[test]
    fn defects_near_the_start_wait_for_the_wheels_to_be_judged() {
        // A flat on axle 3 and its echo on axle 4, before the monitor's verdict: without the
        // hold, a confirmed squat alarm; with it, the masks remove both sightings.
        let (a, _) = near_the_start(false, &[3, 4], &[3, 4]);
        assert_eq!(a.len(), 1, "{a:#?}");
        assert!(a[0].1 < 130.0, "out before the verdict, at {}", a[0].1);
        let (a, wheel) = near_the_start(true, &[3, 4], &[3, 4]);
        assert!(a.is_empty(), "{a:#?}");
        assert_eq!(wheel, 1);
        // Sound wheels: the same defect is an alarm, once every channel passed 128 m.
        let (a, wheel) = near_the_start(true, &[3, 4], &[]);
        assert_eq!((a.len(), wheel), (1, 0), "{a:#?}");
        let front = a[0].1;
        assert!((128.0..150.0).contains(&front), "released at {front}");
        // A track defect under every axle stays one, without the defective wheel's sighting.
        let (a, _) = near_the_start(true, &[1, 2, 3, 4], &[3]);
        assert_eq!(a.len(), 1, "{a:#?}");
        assert_eq!(a[0].0.axles, vec![1, 2, 4]);
    }

    #[test]
    fn a_channel_gone_silent_holds_nothing_up() {
        let mut l = logic(1);
        l.hold_until_wheels_judged(crate::wheel::JUDGED_AFTER_M);
        let mut out = Vec::new();
        // Channel 3 (right rail) reports once and falls silent; channel 0 sees a defect,
        // passes it (it closes) and goes on past the hold distance.
        l.push(verdict(3, 0.0, 3.0, 1, 0.9, 0.0), &mut out);
        l.push(verdict(0, 10.0, 12.0, 2, 0.9, 1.0), &mut out);
        for i in 0..10 {
            l.push(
                verdict(0, 20.0 + 12.0 * i as f64, 22.0, 1, 0.9, 2.0 + i as f64),
                &mut out,
            );
        }
        assert_eq!(l.open_candidates(), 0);
        assert!(out.is_empty(), "held while channel 3 may still report");
        l.push(verdict(0, 140.0, 142.0, 1, 0.9, 25.0), &mut out);
        assert!(
            out.is_empty(),
            "channel 3 silent for less than {STALE_AFTER_S} s"
        );
        l.push(
            verdict(0, 143.0, 145.0, 1, 0.9, 1.0 + STALE_AFTER_S),
            &mut out,
        );
        assert_eq!(
            out.len(),
            1,
            "released once channel 3 is silent for {STALE_AFTER_S} s"
        );
    }

    #[test]
    fn a_silent_axle_does_not_hold_alarms_forever() {
        let mut l = logic(1);
        let mut out = Vec::new();
        l.push(verdict(0, 98.0, 100.0, 2, 0.9, 1.0), &mut out);
        // Channel 2 reported once, long ago, then went silent.
        l.push(verdict(2, 50.0, 53.0, 1, 0.9, 1.0), &mut out);
        l.push(verdict(0, 300.0, 303.0, 1, 0.9, 40.0), &mut out);
        assert_eq!(out.len(), 1);
    }

    #[test]
    fn welds_and_fasteners_are_located_in_their_band_impacts_in_theirs() {
        let mut v = verdict(0, 100.0, 103.0, 6, 0.9, 1.0);
        v.low.chainage_m = 104.5;
        assert_eq!(v.spot(5).chainage_m, 104.5, "TSS6 weld");
        assert_eq!(v.spot(6).chainage_m, 104.5, "TSS7 fastener");
        for k in [1, 2, 3, 4, 7, 8, 9] {
            assert_eq!(v.spot(k).chainage_m, 103.0, "TSS{}", k + 1);
        }
        // And the alarm is where the class says.
        let mut l = logic(1);
        let mut out = Vec::new();
        l.push(v, &mut out);
        l.finish(&mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].chainage_m, 104.5);
    }
}
