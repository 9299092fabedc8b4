//! Wheel defects: what travels with the car, not with the track.
//!
//! A wheel flat strikes the rail once per revolution; an out-of-round tread of order `n`
//! lifts and drops the axle box `n` times per revolution. Either way the wheel's own channel
//! repeats itself every wheel circumference of travelled distance, at every chainage, while
//! the other axles over the same rail see nothing periodic there. Track defects are at one
//! chainage and under every axle.
//!
//! So each channel's signal is resampled on a grid of travelled distance and, every
//! [`HOP_M`], the last [`BLOCK_M`] of it is folded at the circumference (found within
//! [`CIRCUMFERENCE_SEARCH`] of the nominal by the autocorrelation peak): the synchronous
//! average. Its share of the block's variance — the *coherence* — is ~1/revolutions for a
//! sound wheel on random track and approaches 1 for a defective one. It is computed for the
//! signal (an out-of-round tread is a tone in distance) and for its energy envelope (a flat's
//! impacts). A channel is suspect in a block when its coherence is [`MIN_COHERENCE`] and
//! [`MIN_CONTRAST`] times the median of the other channels' (sleeper spacing and other
//! periodic track features excite every axle alike); [`CONFIRM_BLOCKS`] suspect blocks in
//! a row make one vehicle alarm per wheel and defect. A synchronous average whose power lies
//! mostly in one harmonic is an out-of-round tread of that order; otherwise a flat.

use axlewatch_wire::protocol::Rail;
use axlewatch_wire::utc::rfc3339;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Distance grid the signals are resampled onto, m.
pub const GRID_M: f64 = 0.004;
/// Length of signal analysed at once, m (~24 revolutions of an 840 mm wheel).
pub const BLOCK_M: f64 = 64.0;
/// Distance between analyses, m.
pub const HOP_M: f64 = 32.0;
/// The circumference is searched within this factor of the nominal (wheel wear, re-profiling).
pub const CIRCUMFERENCE_SEARCH: f64 = 0.04;
/// A channel is suspect only with at least this coherence...
pub const MIN_COHERENCE: f64 = 0.25;
/// ...and this many times the median coherence of the other channels.
pub const MIN_CONTRAST: f64 = 3.0;
/// Suspect blocks in a row that make an alarm (with 2, the development routes had two short
/// bursts of an echo of a flat raise an alarm; with 3 the first alarm comes ~32 m later).
pub const CONFIRM_BLOCKS: usize = 3;
/// A synchronous average with this share of its power in one harmonic is out-of-round.
pub const TONAL_SHARE: f64 = 0.5;
/// Travel after which a channel's wheel has been judged: the end of its [`CONFIRM_BLOCKS`]th
/// block, the earliest a vehicle alarm can come.
pub const JUDGED_AFTER_M: f64 = BLOCK_M + (CONFIRM_BLOCKS as f64 - 1.0) * HOP_M;
/// A wheelset and a bogie are rigid: a defective wheel shakes the other wheel's axle box and
/// the bogie's other axle too, weaker and at its circumference. A channel is taken for such
/// an echo when another's periodic power at a circumference within [`SAME_WHEEL_M`] is this
/// many times its own.
pub const ECHO_RATIO: f64 = 4.0;
/// Circumferences this close are taken for one wheel's, m.
pub const SAME_WHEEL_M: f64 = 0.005;
/// Bins of the synchronous average over one revolution.
const BINS: usize = 256;
/// Highest harmonic order considered for an out-of-round tread.
pub const MAX_ORDER: usize = 40;
/// Envelope smoothing, grid points (a flat's impact rings for a few centimetres).
const ENVELOPE_POINTS: usize = 8;
/// Samples further apart than this are not interpolated between, m.
const MAX_STEP_M: f64 = 0.5;

/// What is wrong with a wheel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum WheelDefect {
    /// A flat spot: one impact per revolution.
    WheelFlat,
    /// A harmonic out-of-roundness (polygonal wheel).
    OutOfRound,
}

impl WheelDefect {
    /// The record's name.
    pub fn name(self) -> &'static str {
        match self {
            WheelDefect::WheelFlat => "wheel_flat",
            WheelDefect::OutOfRound => "out_of_round",
        }
    }

    /// The track classes (bit k: 0-based class k) the defect's signal is taken for in its
    /// channel: a flat's impacts look like every impact class, an out-of-round tread's tone
    /// like corrugation.
    pub fn masked_classes(self) -> u16 {
        let bits = |ks: &[usize]| ks.iter().fold(0u16, |m, &k| m | 1 << k);
        match self {
            // TSS2 squat, TSS3 corrugation, TSS4 joint, TSS5 joint squat, TSS8..10.
            WheelDefect::WheelFlat => bits(&[1, 2, 3, 4, 7, 8, 9]),
            // TSS3 corrugation, TSS8 corrugation with fastener defect.
            WheelDefect::OutOfRound => bits(&[2, 7]),
        }
    }
}

/// A vehicle alarm: one defective wheel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct VehicleAlarm {
    /// Unique and deterministic for a source.
    pub id: String,
    /// When it was raised, RFC 3339 UTC.
    pub time_utc: String,
    /// The same, Unix seconds.
    pub time_s: f64,
    /// When its channel first looked suspect (the first of the confirming blocks), Unix s.
    pub first_seen_s: f64,
    /// The axle's chainage when raised, m.
    pub chainage_m: f64,
    /// The car's axle 1..=4 (numbered from its A end, whichever end leads).
    pub axle: u8,
    /// The wheel's side of the car, facing its A end.
    pub rail: Rail,
    /// What is wrong.
    pub defect: WheelDefect,
    /// The measured rolling circumference of the wheel, m.
    pub circumference_m: f64,
    /// Out-of-round: the harmonic order (waves per revolution).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub order: Option<u32>,
    /// Out-of-round: the axle box's acceleration amplitude at that order, m/s².
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub amplitude_mps2: Option<f64>,
    /// Out-of-round: the radial amplitude that acceleration means for an axle box that
    /// follows the tread rigidly, a / (2π f)², mm. Below the wheel–rail resonances only;
    /// in the simulator it reads 0.85–3.3× the true amplitude (docs/results.md).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub amplitude_mm: Option<f64>,
    /// Speed over the confirming blocks, m/s.
    pub speed_mps: f64,
    /// Flat: the mean peak acceleration of its impacts in the synchronous average, m/s².
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub impact_mps2: Option<f64>,
    /// Coherence of the channel over the confirming blocks (see the module).
    pub coherence: f64,
    /// The same, as a median of the other channels'.
    pub others_coherence: f64,
    /// min(1, coherence / (2 × [`MIN_COHERENCE`])) × the share of confirming blocks agreeing
    /// on the defect: a strength, not a calibrated probability.
    pub confidence: f32,
}

/// One channel's samples on the distance grid.
#[derive(Debug, Default)]
struct Track {
    first: i64,
    values: VecDeque<f32>,
    last: Option<(f64, f64)>,
    next_analysis: Option<i64>,
    /// Host time and chainage of the last analysis (or of the start).
    analysed: Option<(f64, f64)>,
}

impl Track {
    fn push(&mut self, at_m: f64, value: f64) {
        let Some((d0, v0)) = self.last else {
            self.restart(at_m, value);
            return;
        };
        if at_m <= d0 {
            return;
        }
        if at_m - d0 > MAX_STEP_M {
            self.restart(at_m, value);
            return;
        }
        let mut k = self.first + self.values.len() as i64;
        while k as f64 * GRID_M <= at_m {
            let w = (k as f64 * GRID_M - d0) / (at_m - d0);
            self.values.push_back((v0 + w * (value - v0)) as f32);
            k += 1;
        }
        self.last = Some((at_m, value));
    }

    fn restart(&mut self, at_m: f64, value: f64) {
        self.values.clear();
        self.first = (at_m / GRID_M).ceil() as i64;
        self.last = Some((at_m, value));
        self.next_analysis = None;
        self.analysed = None;
    }
}

/// What one block of one channel showed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlockStats {
    /// Circumference the block folds best at, m.
    pub circumference_m: f64,
    /// Synchronous average's share of the signal's variance.
    pub coherence: f64,
    /// The same for the energy envelope.
    pub envelope_coherence: f64,
    /// Dominant harmonic of the signal's synchronous average.
    pub order: usize,
    /// Its share of the synchronous average's power.
    pub tonal_share: f64,
    /// Its amplitude, m/s².
    pub order_amplitude_mps2: f64,
    /// Peak of the synchronous average's |signal|, m/s².
    pub peak_mps2: f64,
    /// Mean square of the block, (m/s²)².
    pub power: f64,
}

impl BlockStats {
    /// The larger of the two coherences.
    pub fn strength(&self) -> f64 {
        self.coherence.max(self.envelope_coherence)
    }

    /// Power of what repeats every revolution, by the stronger of the two coherences: the
    /// quantity two channels are compared by to tell a wheel from its echo.
    pub fn coherent_power(&self) -> f64 {
        self.strength() * self.power
    }

    /// What the block looks like, if defective.
    pub fn defect(&self) -> WheelDefect {
        if self.tonal_share >= TONAL_SHARE && self.coherence >= self.envelope_coherence * 0.5 {
            WheelDefect::OutOfRound
        } else {
            WheelDefect::WheelFlat
        }
    }
}

/// Normalised autocorrelation of `x` (mean removed) at integer `lag`.
fn autocorrelation(x: &[f32], lag: usize) -> f64 {
    if lag >= x.len() {
        return 0.0;
    }
    let (a, b) = (&x[..x.len() - lag], &x[lag..]);
    let (mut ab, mut aa, mut bb) = (0f64, 0f64, 0f64);
    for (&p, &q) in a.iter().zip(b) {
        ab += p as f64 * q as f64;
        aa += p as f64 * p as f64;
        bb += q as f64 * q as f64;
    }
    if aa <= 0.0 || bb <= 0.0 {
        0.0
    } else {
        ab / (aa * bb).sqrt()
    }
}

fn demean(x: &mut [f32]) {
    let mean = x.iter().map(|&v| v as f64).sum::<f64>() / x.len().max(1) as f64;
    x.iter_mut().for_each(|v| *v -= mean as f32);
}

/// The synchronous average of `x` (grid step [`GRID_M`]) folded at `period_m`, in [`BINS`]
/// bins, and its share of the variance of `x`: the variance of the bin means over that of x.
fn synchronous_average(x: &[f32], period_m: f64) -> (Vec<f64>, f64) {
    let mut sum = vec![0f64; BINS];
    let mut n = vec![0u32; BINS];
    let per_bin = period_m / BINS as f64;
    for (i, &v) in x.iter().enumerate() {
        let phase = (i as f64 * GRID_M).rem_euclid(period_m);
        let b = ((phase / per_bin) as usize).min(BINS - 1);
        sum[b] += v as f64;
        n[b] += 1;
    }
    let mean: Vec<f64> = sum
        .iter()
        .zip(&n)
        .map(|(&s, &k)| if k > 0 { s / k as f64 } else { 0.0 })
        .collect();
    let total = x.iter().map(|&v| (v as f64).powi(2)).sum::<f64>() / x.len().max(1) as f64;
    let coherent = mean.iter().map(|m| m * m).sum::<f64>() / BINS as f64;
    (mean, if total > 0.0 { coherent / total } else { 0.0 })
}

/// Analyses one block of one channel, folding at the best circumference within the search.
pub fn analyse(block: &[f32], nominal_circumference_m: f64) -> BlockStats {
    let mut x = block.to_vec();
    demean(&mut x);
    // The energy envelope, smoothed: a flat's impact is a short burst of many frequencies.
    let mut env: Vec<f32> = Vec::with_capacity(x.len());
    let mut acc = 0f64;
    for (i, &v) in x.iter().enumerate() {
        acc += (v as f64).powi(2);
        if i >= ENVELOPE_POINTS {
            acc -= (x[i - ENVELOPE_POINTS] as f64).powi(2);
        }
        env.push(acc.max(0.0) as f32);
    }
    demean(&mut env);
    let lo = ((nominal_circumference_m * (1.0 - CIRCUMFERENCE_SEARCH)) / GRID_M).floor() as usize;
    let hi = ((nominal_circumference_m * (1.0 + CIRCUMFERENCE_SEARCH)) / GRID_M).ceil() as usize;
    let score = |lag: usize| autocorrelation(&x, lag).max(autocorrelation(&env, lag));
    let scores: Vec<f64> = (lo..=hi).map(score).collect();
    let best = scores
        .iter()
        .enumerate()
        .fold((0, f64::MIN), |b, (i, &s)| if s > b.1 { (i, s) } else { b })
        .0;
    // Sub-grid peak: a parabola through the best lag and its neighbours.
    let frac = if best > 0 && best + 1 < scores.len() {
        let (a, b, c) = (scores[best - 1], scores[best], scores[best + 1]);
        let d = a - 2.0 * b + c;
        if d < 0.0 {
            (0.5 * (a - c) / d).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    } else {
        0.0
    };
    let period_m = ((lo + best) as f64 + frac) * GRID_M;
    let (avg, coherence) = synchronous_average(&x, period_m);
    let (_, envelope_coherence) = synchronous_average(&env, period_m);
    // Harmonics of the average (a plain DFT: 256 points, 40 orders).
    let total: f64 = avg.iter().map(|m| m * m).sum::<f64>();
    let (mut order, mut best_power) = (1usize, 0f64);
    for n in 1..=MAX_ORDER {
        let (mut re, mut im) = (0f64, 0f64);
        for (j, &m) in avg.iter().enumerate() {
            let th = 2.0 * std::f64::consts::PI * (n * j) as f64 / BINS as f64;
            re += m * th.cos();
            im -= m * th.sin();
        }
        // Parseval: a harmonic's share of the sum of squares is 2|X_n|²/N.
        let power = 2.0 * (re * re + im * im) / BINS as f64;
        if power > best_power {
            (order, best_power) = (n, power);
        }
    }
    BlockStats {
        circumference_m: period_m,
        coherence,
        envelope_coherence,
        order,
        tonal_share: if total > 0.0 { best_power / total } else { 0.0 },
        order_amplitude_mps2: (2.0 * best_power / BINS as f64).sqrt(),
        peak_mps2: avg.iter().fold(0f64, |m, v| m.max(v.abs())),
        power: x.iter().map(|&v| (v as f64).powi(2)).sum::<f64>() / x.len().max(1) as f64,
    }
}

#[derive(Debug, Default, Clone)]
struct Suspicion {
    /// Suspect blocks in a row: (host time, chainage, stats, others' median, speed).
    run: Vec<(f64, f64, BlockStats, f64, f64)>,
    /// The defect alarmed for this wheel: one alarm a wheel, whatever later blocks read.
    raised: Option<WheelDefect>,
}

/// The wheel-defect monitor of one car: every channel, analysed block by block.
#[derive(Debug)]
pub struct WheelMonitor {
    nominal_circumference_m: f64,
    source: String,
    tracks: Vec<Track>,
    /// Latest block statistics per channel.
    latest: Vec<Option<BlockStats>>,
    suspicion: Vec<Suspicion>,
    found: Vec<VehicleAlarm>,
    /// Blocks analysed.
    pub blocks: u64,
}

impl WheelMonitor {
    /// For wheels of `wheel_diameter_m` (nominal), `channels` accelerometers (channel
    /// `2 × (axle − 1) + side`); `source` makes alarm ids unique per run.
    pub fn new(wheel_diameter_m: f64, channels: usize, source: &str) -> WheelMonitor {
        WheelMonitor {
            nominal_circumference_m: std::f64::consts::PI * wheel_diameter_m,
            source: source.to_string(),
            tracks: (0..channels).map(|_| Track::default()).collect(),
            latest: vec![None; channels],
            suspicion: vec![Suspicion::default(); channels],
            found: Vec::new(),
            blocks: 0,
        }
    }

    /// One sample of `channel` at the axle's chainage `at_m` (host time `time_s`).
    pub fn push(&mut self, channel: usize, at_m: f64, time_s: f64, value: f64) {
        let Some(t) = self.tracks.get_mut(channel) else {
            return;
        };
        t.push(at_m, value);
        let since = *t.analysed.get_or_insert((time_s, at_m));
        let block = (BLOCK_M / GRID_M) as usize;
        let end = t.first + t.values.len() as i64;
        let due = *t.next_analysis.get_or_insert(t.first + block as i64);
        if end < due {
            return;
        }
        t.next_analysis = Some(due + (HOP_M / GRID_M) as i64);
        let start = t.values.len() - block.min(t.values.len());
        let x: Vec<f32> = t.values.range(start..).copied().collect();
        // Only the last block is ever needed again.
        while t.values.len() > block {
            t.values.pop_front();
            t.first += 1;
        }
        if x.len() < block {
            return;
        }
        t.analysed = Some((time_s, at_m));
        let speed_mps = if time_s > since.0 {
            (at_m - since.1) / (time_s - since.0)
        } else {
            0.0
        };
        let stats = analyse(&x, self.nominal_circumference_m);
        self.blocks += 1;
        self.latest[channel] = Some(stats);
        self.judge(channel, at_m, time_s, speed_mps, stats);
    }

    /// Compares a channel's new block with the other channels' latest ones.
    fn judge(&mut self, channel: usize, at_m: f64, time_s: f64, speed_mps: f64, s: BlockStats) {
        // The other axles: this wheel's partner on the axle may carry its echo.
        let mut others: Vec<f64> = self
            .latest
            .iter()
            .enumerate()
            .filter(|(c, _)| *c / 2 != channel / 2)
            .filter_map(|(_, l)| l.map(|o| o.strength()))
            .collect();

        if others.len() < 2 {
            return; // nothing to compare with: a car-wide periodic signal is not a wheel's
        }
        others.sort_by(f64::total_cmp);
        let median = others[others.len() / 2];
        // A defective wheel shakes its axle's other box and its bogie's other axle too: at
        // the same circumference, much weaker.
        let echo = self.latest.iter().enumerate().any(|(c, l)| {
            c != channel
                && l.is_some_and(|o| {
                    (o.circumference_m - s.circumference_m).abs() <= SAME_WHEEL_M
                        && o.coherent_power() >= ECHO_RATIO * s.coherent_power()
                })
        });
        let suspect =
            !echo && s.strength() >= MIN_COHERENCE && s.strength() >= MIN_CONTRAST * median;
        let sus = &mut self.suspicion[channel];
        if !suspect {
            sus.run.clear();
            return;
        }
        sus.run.push((time_s, at_m, s, median, speed_mps));
        if sus.run.len() < CONFIRM_BLOCKS {
            return;
        }
        let recent = &sus.run[sus.run.len() - CONFIRM_BLOCKS..];
        let defect = s.defect();
        if let Some(raised) = sus.raised {
            if raised != defect {
                // An out-of-round tread's peaks can fold like a flat's impacts (and back):
                // the crew has the wheel already, a second alarm would be a second wheel.
                tracing::debug!(
                    channel,
                    raised = raised.name(),
                    reads = defect.name(),
                    "wheel reads another kind"
                );
            }
            return;
        }
        let agreeing = recent.iter().filter(|r| r.2.defect() == defect).count();
        if agreeing < CONFIRM_BLOCKS {
            return;
        }
        sus.raised = Some(defect);
        let n = recent.len() as f64;
        let coherence = recent.iter().map(|r| r.2.strength()).sum::<f64>() / n;
        let others_coherence = recent.iter().map(|r| r.3).sum::<f64>() / n;
        let axle = (channel / 2 + 1) as u8;
        let rail = Rail::of_channel(channel as u8);
        let first_seen_s = recent[0].0;
        let speed_mps = recent.iter().map(|r| r.4).sum::<f64>() / n;
        let circumference_m = recent.iter().map(|r| r.2.circumference_m).sum::<f64>() / n;
        let tone_hz = s.order as f64 * speed_mps / circumference_m;
        let amplitude_mm = (defect == WheelDefect::OutOfRound && tone_hz > 0.0)
            .then(|| 1e3 * s.order_amplitude_mps2 / (2.0 * std::f64::consts::PI * tone_hz).powi(2));
        self.found.push(VehicleAlarm {
            id: format!(
                "{}:wheel:{axle}{}:{}",
                self.source,
                if rail == Rail::Left { "L" } else { "R" },
                defect.name()
            ),
            time_utc: rfc3339(time_s),
            time_s,
            first_seen_s,
            chainage_m: at_m,
            axle,
            rail,
            defect,
            circumference_m,
            order: (defect == WheelDefect::OutOfRound).then_some(s.order as u32),
            amplitude_mps2: (defect == WheelDefect::OutOfRound).then_some(s.order_amplitude_mps2),
            amplitude_mm,
            speed_mps,
            impact_mps2: (defect == WheelDefect::WheelFlat).then_some(s.peak_mps2),
            coherence,
            others_coherence,
            confidence: ((coherence / (2.0 * MIN_COHERENCE)).min(1.0)) as f32,
        });
        tracing::info!(
            axle,
            ?rail,
            defect = defect.name(),
            coherence,
            others_coherence,
            "wheel defect"
        );
    }

    /// Vehicle alarms raised since the last call.
    pub fn take(&mut self) -> Vec<VehicleAlarm> {
        std::mem::take(&mut self.found)
    }

    /// Latest block statistics of every channel (inspection, tests).
    pub fn latest(&self) -> &[Option<BlockStats>] {
        &self.latest
    }
}

#[cfg(test)]
mod tests;
