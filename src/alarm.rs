//! From classified windows to alarms a maintenance crew can act on.
//!
//! A window whose most probable class is a defect (TSS2..TSS10) above that class's threshold
//! is a *sighting* — or, for the classes whose signature is an impact ([`IMPACT_CLASSES`]),
//! one whose defect classes together pass the threshold of the likeliest of them, so that an
//! impact the model splits between healthy track and a squat is a squat —, located within
//! the window where that class's signature is loudest
//! ([`crate::locate`]). Sightings
//! on one rail within `merge_radius_m` of where another put the defect are one defect: the two
//! overlapping windows of one axle count once, successive axles are *confirmations*. An
//! extended defect (corrugation, a run of fastener defects) is loudest in different places in
//! an axle's two windows, often metres apart, so the window after one that saw it extended is
//! the same defect wherever it puts it; the defect lies where the axles' windows put it (each
//! axle's mean, the median over the axles). A defect closes once every axle that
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
//! defect ([`AlarmLogic::mask_channel`]). A masked axle cannot confirm a defect either, so
//! the confirmations asked of a defect drop by the axles masked over its rail, to two.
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

mod record;
pub use record::{record_schema, Alarm, Record, Verdict};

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

/// The best sighting of one axle.
#[derive(Debug, Clone)]
struct AxleSighting {
    confidence: f32,
    /// Whether this window may raise an alarm alone (see [`AxleSighting::rank`]).
    alone: bool,
    /// Where each of this axle's windows over the defect locates it: the two overlapping
    /// windows of a fastener run or a corrugation put it metres apart, each at the loudest
    /// part of what it holds; between them lies the defect.
    spots: Vec<Spot>,
    /// The end of this axle's last window over the defect, m.
    last_end_m: f64,
    /// Whether one of those windows called it an extended defect ([`EXTENDED_CLASSES`]).
    extended: bool,
    /// Where the class's power stands out: the union over this axle's windows that saw it.
    extent_m: (f64, f64),
    /// The severity, dB: the most any of those windows gives (one holds the defect whole).
    severity_db: f64,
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

    /// Where this axle's windows put the defect: the mean of their spots.
    fn mean_spot(&self) -> Spot {
        mean_of(&self.spots)
    }

    /// Adds the record of another window of this axle over the same defect.
    fn absorb(&mut self, other: &AxleSighting) {
        self.extent_m = union(self.extent_m, other.extent_m);
        self.severity_db = self.severity_db.max(other.severity_db);
        self.spots.extend_from_slice(&other.spots);
        self.last_end_m = self.last_end_m.max(other.last_end_m);
        self.extended |= other.extended;
    }
}

/// The mean chainage and latitude/longitude of `spots` (metres apart at most, so the mean
/// latitude/longitude is on the track at the mean chainage).
fn mean_of(spots: &[Spot]) -> Spot {
    let (mut sum, n) = ((0.0, 0.0, 0.0), spots.len().max(1) as f64);
    for p in spots {
        sum = (sum.0 + p.chainage_m, sum.1 + p.lat, sum.2 + p.lon);
    }
    Spot {
        chainage_m: sum.0 / n,
        lat: sum.1 / n,
        lon: sum.2 / n,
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
    /// Where the candidate lies: the median over its axles of where each axle's windows put
    /// it (one axle's stray spot does not move it).
    fn at(&self) -> Spot {
        let mut by_axle: Vec<Spot> = self.axles.iter().flatten().map(|s| s.mean_spot()).collect();
        by_axle.sort_by(|a, b| a.chainage_m.total_cmp(&b.chainage_m));
        let n = by_axle.len();
        if n == 0 {
            return mean_of(&[]);
        }
        mean_of(&by_axle[(n - 1) / 2..=n / 2])
    }

    /// The place at `chainage_m`, near the candidate: its latitude/longitude carried along
    /// the line through its windows' spots.
    fn moved_to(&self, chainage_m: f64) -> Spot {
        let at = self.at();
        let spots = self.axles.iter().flatten().flat_map(|s| &s.spots);
        let (lo, hi) = spots.fold((at, at), |(lo, hi), s| {
            (
                if s.chainage_m < lo.chainage_m { *s } else { lo },
                if s.chainage_m > hi.chainage_m { *s } else { hi },
            )
        });
        let span_m = hi.chainage_m - lo.chainage_m;
        let f = if span_m > 0.1 {
            (chainage_m - at.chainage_m) / span_m
        } else {
            0.0
        };
        Spot {
            chainage_m,
            lat: at.lat + f * (hi.lat - lo.lat),
            lon: at.lon + f * (hi.lon - lo.lon),
        }
    }

    /// How far `at_m` is from the nearest place a window of this candidate put the defect.
    fn distance_m(&self, at_m: f64) -> f64 {
        self.axles
            .iter()
            .flatten()
            .flat_map(|s| &s.spots)
            .map(|p| (p.chainage_m - at_m).abs())
            .fold(f64::INFINITY, f64::min)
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
        let (k, p) = best_defect_class(&v.probabilities);
        // An impact the model splits between healthy track and an impact defect is that
        // defect: the defect classes together decide. Other classes must be likelier than
        // healthy track themselves (their signatures are what healthy track varies in).
        let p_sighting = if IMPACT_CLASSES.contains(&k) {
            1.0 - v.probabilities[0]
        } else if p > v.probabilities[0] {
            p
        } else {
            0.0
        };
        let axle = (v.channel / 2) as usize;
        let masked = self.masks(ch, k);
        if !masked && p_sighting as f64 >= self.settings.min_confidence[k] && axle < 4 {
            let rail = Rail::of_channel(v.channel);
            let r = self.settings.merge_radius_m;
            let time_s = v.time_s;
            let at = v.spot(k);
            let extended = EXTENDED_CLASSES.contains(&k);
            let mut sighting = AxleSighting {
                confidence: p,
                alone: !v.bridged || located_low(k),
                spots: vec![at],
                last_end_m: v.end_m,
                extended,
                extent_m: v.extent_m(k),
                severity_db: v.contrast_db(k),
                verdict: v.clone(),
            };
            // One defect: within the merge radius of where a window put it, or, for an
            // extended one, in the window after one of this axle's that saw it extended.
            let next_window = |c: &Candidate| {
                extended
                    && c.axles[axle]
                        .as_ref()
                        .is_some_and(|s| s.extended && s.last_end_m > v.start_m)
            };
            match self
                .open
                .iter_mut()
                .filter(|c| c.rail == rail)
                .map(|c| (c.distance_m(at.chainage_m), next_window(c), c))
                .filter(|(d, next, _)| *d <= r || *next)
                .min_by(|a, b| a.0.total_cmp(&b.0))
            {
                Some((_, _, c)) => {
                    // The axle's windows over one defect: the surest speaks for it, the
                    // places and the extent are all of theirs.
                    match &mut c.axles[axle] {
                        Some(s) if s.rank() >= sighting.rank() => s.absorb(&sighting),
                        slot => {
                            if let Some(s) = slot {
                                sighting.absorb(s);
                            }
                            *slot = Some(sighting);
                        }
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
                .map(|s| best_defect_class(&s.verdict.probabilities).0);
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

    /// Axles that must confirm a defect of class `k` (0-based) on `rail`: an axle whose
    /// wheel's known defect masks that class there can neither confirm it nor deny it, so it
    /// is not asked — down to two (one axle alone stays the wheel's or the model's word).
    fn confirmations_needed(&self, rail: Rail, k: usize) -> u32 {
        let masked = (0..4)
            .filter(|&axle| self.masks(2 * axle + usize::from(rail == Rail::Right), k))
            .count() as u32;
        let floor = self.settings.min_confirmations.min(2);
        self.settings
            .min_confirmations
            .saturating_sub(masked)
            .max(floor)
    }

    fn alarm_of(&self, c: &Candidate) -> Option<Alarm> {
        let seen: Vec<(u8, &AxleSighting)> = c
            .axles
            .iter()
            .enumerate()
            .filter_map(|(i, s)| s.as_ref().map(|s| (i as u8 + 1, s)))
            .collect();
        let confirmations = seen.len() as u32;
        let mut mean = [0f32; CLASSES];
        for (_, s) in &seen {
            for (m, p) in mean.iter_mut().zip(s.verdict.probabilities) {
                *m += p / confirmations as f32;
            }
        }
        let (k, confidence) = best_defect_class(&mean);
        if confirmations < self.confirmations_needed(c.rail, k)
            && (c.max_confidence() as f64) < self.settings.high_confidence
        {
            return None;
        }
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
        let extent = EXTENDED_CLASSES
            .contains(&k)
            .then(|| agreed_extent_m(&seen));
        // An extended defect is where its extent is, not where its loudest column was.
        let at = match extent {
            Some((from, to)) => c.moved_to(0.5 * (from + to)),
            None => c.at(),
        };
        let chainage_m = at.chainage_m;
        let severity_db = median(sorted(seen.iter().map(|(_, s)| s.severity_db).collect())) as f32;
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
            // Where the defect lies, not only where the window was.
            position_sigma_m: first.sigma_m.hypot(crate::locate::LOCATION_SIGMA_M[k]),
            route_chainage_m: None,
            route_rail: None,
            from_m: extent.map(|e| e.0),
            to_m: extent.map(|e| e.1),
            route_from_m: None,
            route_to_m: None,
            severity_db: Some(severity_db),
            line: None,
            track: None,
            km: None,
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
            evidence: seen
                .iter()
                .filter_map(|(_, s)| s.verdict.evidence.clone())
                .collect(),
        })
    }
}

/// Classes (0-based) of defects that extend along the rail, whose alarms carry where they
/// start and end: TSS3 corrugation, TSS7 fastener defects (a run of them), TSS8 both.
const EXTENDED_CLASSES: [usize; 3] = [2, 6, 7];

/// Classes (0-based) whose signature is an impact at a point: TSS2 squats, TSS4 joints, TSS5
/// joint squats, TSS9 and TSS10 (those with fastener defects). Chosen on the development
/// routes against every class: the others' extra sightings were false alarms (docs/results.md).
const IMPACT_CLASSES: [usize; 5] = [1, 3, 4, 8, 9];

/// Where an extended defect starts and ends, of the axles' sightings of it. An axle also
/// hears its bogie partner pass over it, through the bogie frame, a wheelbase later or
/// earlier along its own chainage: a leading axle's extent runs long at the end, a trailing
/// axle's at the start. The upper median of the starts and the lower median of the ends are
/// where both halves agree; where they agree nowhere, the medians.
fn agreed_extent_m(seen: &[(u8, &AxleSighting)]) -> (f64, f64) {
    let starts = sorted(seen.iter().map(|(_, s)| s.extent_m.0).collect());
    let ends = sorted(seen.iter().map(|(_, s)| s.extent_m.1).collect());
    let n = starts.len();
    let agreed = (starts[n / 2], ends[(n - 1) / 2]);
    if agreed.0 <= agreed.1 {
        agreed
    } else {
        (median(starts), median(ends))
    }
}

fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

/// The median of sorted values.
fn median(v: Vec<f64>) -> f64 {
    let n = v.len();
    0.5 * (v[(n - 1) / 2] + v[n / 2])
}

/// The smallest interval holding both.
fn union(a: (f64, f64), b: (f64, f64)) -> (f64, f64) {
    (a.0.min(b.0), a.1.max(b.1))
}

/// The most probable defect class (0-based, never TSS1) and its probability.
fn best_defect_class(p: &[f32; CLASSES]) -> (usize, f32) {
    (1..CLASSES).fold((1, p[1]), |b, k| if p[k] > b.1 { (k, p[k]) } else { b })
}

#[cfg(test)]
mod tests;
