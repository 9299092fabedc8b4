//! Distance windows: per channel, fixed lengths of track cut into distance columns, each
//! column the mean wavelet power of the samples whose chainage falls in it.
//!
//! Columns lie on a grid from chainage 0 (`window_m / columns` wide); window k starts at
//! column k·(hop/column). A window is emitted once a sample beyond its end has arrived, so its
//! time span varies with speed. Windows below a minimum speed, with too many samples lost, or
//! without a valid position are flagged — the daemon does not classify flagged windows.

use crate::wps::FeatureConfig;
use std::collections::VecDeque;

/// Why a window is not fit to classify.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct WindowFlags {
    /// Mean speed below the minimum.
    pub low_speed: bool,
    /// More than the allowed fraction of its samples were lost (sequence gaps).
    pub degraded: bool,
    /// Some of its samples had no valid position.
    pub no_position: bool,
    /// Some columns held no sample and copy a neighbour.
    pub empty_columns: u16,
    /// Samples lost on the bus and bridged by a straight line (below the `degraded`
    /// fraction the window is still classified).
    pub lost_samples: u32,
}

impl WindowFlags {
    /// Whether the window may be classified.
    pub fn usable(&self) -> bool {
        !(self.low_speed || self.degraded || self.no_position)
    }
}

/// One window of one channel.
#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    /// Channel.
    pub channel: u8,
    /// Window number k (start = k·hop).
    pub index: u64,
    /// Chainage of the start.
    pub start_m: f64,
    /// Chainage of the end.
    pub end_m: f64,
    /// Time of the first and last sample in it.
    pub time_s: (f64, f64),
    /// Mean speed over its samples.
    pub speed_mps: f64,
    /// Samples in it.
    pub samples: u64,
    /// Flags.
    pub flags: WindowFlags,
    /// Features `[scale][column]`, row-major (`scales × columns`).
    pub features: Vec<f32>,
}

/// Rules for flagging, beyond the feature configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowRules {
    /// Below this mean speed a window is flagged `low_speed`.
    pub min_speed_mps: f64,
    /// Above this fraction of lost samples a window is flagged `degraded`.
    pub max_lost_fraction: f64,
}

impl Default for WindowRules {
    fn default() -> Self {
        WindowRules {
            min_speed_mps: 3.0,
            max_lost_fraction: 0.05,
        }
    }
}

#[derive(Clone)]
struct Column {
    sum: Vec<f64>,
    /// Feature values of the mean power, once a window has needed them (empty until then,
    /// emptied by every later sample): with the hop half a window, each column is in two.
    feature: Vec<f32>,
    count: u32,
    lost: u32,
    no_position: u32,
    speed_sum: f64,
    t_first: f64,
    t_last: f64,
}

impl Column {
    fn new(scales: usize) -> Column {
        Column {
            sum: vec![0.0; scales],
            feature: Vec::with_capacity(scales),
            count: 0,
            lost: 0,
            no_position: 0,
            speed_sum: 0.0,
            t_first: f64::INFINITY,
            t_last: f64::NEG_INFINITY,
        }
    }

    /// Empties the column for reuse, keeping its buffers.
    fn reset(&mut self) {
        let (mut sum, mut feature) = (
            std::mem::take(&mut self.sum),
            std::mem::take(&mut self.feature),
        );
        sum.fill(0.0);
        feature.clear();
        *self = Column {
            sum,
            feature,
            ..Column::new(0)
        };
    }
}

/// Feature buffers of windows that have been used, kept for the next windows. Without it
/// each window's buffer (128 KiB by default) is allocated and freed, and the heap grows and
/// shrinks by megabytes with the number of windows waiting for the classifier.
#[derive(Debug)]
pub struct FeaturePool {
    spare: Vec<Vec<f32>>,
    capacity: usize,
}

impl Default for FeaturePool {
    fn default() -> Self {
        FeaturePool {
            spare: Vec::new(),
            capacity: Self::DEFAULT_CAPACITY,
        }
    }
}

impl FeaturePool {
    /// Most buffers an empty pool keeps; more are freed.
    pub const DEFAULT_CAPACITY: usize = 128;

    /// A pool holding `count` buffers of `len` values, written so that their memory is
    /// resident from the start (a pool that grows to its high-water mark during a run shows
    /// as memory growth), keeping at most `count`.
    pub fn filled(count: usize, len: usize) -> FeaturePool {
        FeaturePool {
            spare: (0..count).map(|_| vec![f32::NAN; len]).collect(),
            capacity: count,
        }
    }

    /// Takes back the feature buffer of a window that is no longer needed.
    pub fn give(&mut self, features: Vec<f32>) {
        if self.spare.len() < self.capacity {
            self.spare.push(features);
        }
    }

    /// Buffers kept now.
    pub fn len(&self) -> usize {
        self.spare.len()
    }

    /// Whether none is kept.
    pub fn is_empty(&self) -> bool {
        self.spare.is_empty()
    }

    /// A buffer of `len` values; what they hold is unspecified.
    fn take(&mut self, len: usize) -> Vec<f32> {
        let mut b = self.spare.pop().unwrap_or_default();
        b.resize(len, 0.0);
        b
    }
}

/// Consecutive samples of one column placed on the track, their wavelet power summed.
#[derive(Debug, Clone, Copy)]
pub struct PlacedRun<'a> {
    /// Chainage (fused position) of the samples, all in one column.
    pub chainage_m: f64,
    /// How many samples.
    pub samples: u32,
    /// Time of the first and the last.
    pub time_s: (f64, f64),
    /// Sum of their speeds.
    pub speed_sum_mps: f64,
    /// Power per scale, summed over the samples.
    pub power: &'a [f32],
    /// The samples were lost on the bus and stand in for them (their power is not used).
    pub lost: bool,
    /// Of the samples, those without a valid position.
    pub no_position: u32,
}

impl PlacedRun<'_> {
    /// A single sample.
    pub fn one(chainage_m: f64, time_s: f64, speed_mps: f64, power: &[f32]) -> PlacedRun<'_> {
        PlacedRun {
            chainage_m,
            samples: 1,
            time_s: (time_s, time_s),
            speed_sum_mps: speed_mps,
            power,
            lost: false,
            no_position: 0,
        }
    }
}

/// Cuts one channel's stream into windows.
pub struct Windower {
    channel: u8,
    cfg: FeatureConfig,
    rules: WindowRules,
    column_m: f64,
    per_hop: i64,
    /// Columns from `first_col` on.
    columns: VecDeque<Column>,
    /// Columns no window needs any more, for reuse.
    spare_columns: Vec<Column>,
    first_col: i64,
    next_window: i64,
    /// Chainage jumps (more than two windows ahead of the open ones) the windower restarted at.
    pub jumps: u64,
}

impl Windower {
    /// A windower for a validated configuration.
    pub fn new(channel: u8, cfg: &FeatureConfig, rules: WindowRules) -> Windower {
        let column_m = cfg.column_m();
        Windower {
            channel,
            cfg: cfg.clone(),
            rules,
            column_m,
            per_hop: (cfg.hop_m / column_m).round() as i64,
            columns: VecDeque::new(),
            spare_columns: Vec::new(),
            first_col: 0,
            next_window: 0,
            jumps: 0,
        }
    }

    /// The column a chainage falls in (a run's samples must share theirs).
    pub fn column_of(&self, chainage_m: f64) -> i64 {
        (chainage_m / self.column_m).floor() as i64
    }

    /// Adds a run of samples; appends the windows it completed to `out`, their feature
    /// buffers taken from `pool`.
    pub fn push(&mut self, s: PlacedRun<'_>, pool: &mut FeaturePool, out: &mut Vec<Window>) {
        let c = self.column_of(s.chainage_m);
        if c < 0 {
            return;
        }
        let span = self.cfg.columns as i64;
        if !self.columns.is_empty() && c >= self.next_window * self.per_hop + 3 * span {
            // A jump (a position reset, a corrupted odometer reading that got through): close
            // the windows that hold samples, then start afresh at the new chainage — never
            // emit the empty windows in between (a 2^31 mm jump would be 671k of them).
            let filled_end = self.first_col + self.columns.len() as i64;
            while self.next_window * self.per_hop < filled_end {
                self.emit(pool, out);
            }
            while let Some(c) = self.columns.pop_front() {
                self.recycle(c);
            }
            self.jumps += 1;
        }
        if self.columns.is_empty() {
            // First sample: start at the first window that begins at or after it.
            self.next_window = (c + self.per_hop - 1).div_euclid(self.per_hop);
            self.first_col = self.next_window * self.per_hop;
        }
        // Emit every window whose end lies before this sample's column.
        while c >= self.next_window * self.per_hop + self.cfg.columns as i64 {
            self.emit(pool, out);
        }
        if c < self.first_col {
            return; // behind the oldest open window (reverse running or position jitter)
        }
        let idx = (c - self.first_col) as usize;
        while self.columns.len() <= idx {
            let c = self.new_column();
            self.columns.push_back(c);
        }
        let col = &mut self.columns[idx];
        if s.lost {
            col.lost += s.samples;
        } else {
            for (a, p) in col.sum.iter_mut().zip(s.power) {
                *a += *p as f64;
            }
            col.count += s.samples;
            col.feature.clear();
        }
        col.no_position += s.no_position;
        col.speed_sum += s.speed_sum_mps;
        col.t_first = col.t_first.min(s.time_s.0);
        col.t_last = col.t_last.max(s.time_s.1);
    }

    fn new_column(&mut self) -> Column {
        self.spare_columns
            .pop()
            .unwrap_or_else(|| Column::new(self.cfg.scales))
    }

    fn recycle(&mut self, mut c: Column) {
        c.reset();
        self.spare_columns.push(c);
    }

    fn emit(&mut self, pool: &mut FeaturePool, out: &mut Vec<Window>) {
        let start = self.next_window * self.per_hop;
        let n = self.cfg.columns;
        let scales = self.cfg.scales;
        let off = (start - self.first_col).max(0) as usize;
        while self.columns.len() < off + n {
            let c = self.new_column();
            self.columns.push_back(c);
        }
        let mut features = pool.take(scales * n);
        let (mut samples, mut lost, mut no_pos, mut speed_sum) = (0u64, 0u64, 0u64, 0.0f64);
        let (mut t0, mut t1) = (f64::INFINITY, f64::NEG_INFINITY);
        // Mean power per column, as features (each column's once: the hop is half a window).
        // Empty columns take the nearest filled one before them (after, at the start).
        let mut src = Vec::with_capacity(n);
        let mut first_filled = None;
        for (j, c) in self.columns.range_mut(off..off + n).enumerate() {
            samples += (c.count + c.lost) as u64;
            lost += c.lost as u64;
            no_pos += c.no_position as u64;
            speed_sum += c.speed_sum;
            t0 = t0.min(c.t_first);
            t1 = t1.max(c.t_last);
            if c.count > 0 {
                if c.feature.is_empty() {
                    let count = c.count as f64;
                    let cfg = &self.cfg;
                    c.feature
                        .extend(c.sum.iter().map(|s| cfg.feature(s / count)));
                }
                first_filled.get_or_insert(j);
                src.push(j);
            } else {
                src.push(src.last().copied().unwrap_or(usize::MAX));
            }
        }
        let empty = src.iter().enumerate().filter(|&(j, &s)| s != j).count() as u16;
        match first_filled {
            Some(first) => {
                for s in src.iter_mut().take_while(|s| **s == usize::MAX) {
                    *s = first;
                }
                // `[scale][column]` from per-column vectors, a few columns at a time so that
                // each store fills a run of the row (column by column, every store is a
                // cache line of its own).
                const RUN: usize = 16;
                for (j0, srcs) in src.chunks(RUN).enumerate() {
                    let mut cols: [&[f32]; RUN] = [&[]; RUN];
                    for (c, &s) in cols.iter_mut().zip(srcs) {
                        *c = &self.columns[off + s].feature;
                    }
                    let cols = &cols[..srcs.len()];
                    for (k, row) in features.chunks_exact_mut(n).enumerate() {
                        for (o, c) in row[j0 * RUN..j0 * RUN + cols.len()].iter_mut().zip(cols) {
                            *o = c[k];
                        }
                    }
                }
            }
            None => features.fill(self.cfg.feature(0.0)),
        }
        let speed = if samples > 0 {
            speed_sum / samples as f64
        } else {
            0.0
        };
        let flags = WindowFlags {
            low_speed: speed < self.rules.min_speed_mps,
            degraded: samples == 0 || lost as f64 > self.rules.max_lost_fraction * samples as f64,
            no_position: no_pos > 0,
            empty_columns: empty,
            lost_samples: lost.min(u32::MAX as u64) as u32,
        };
        out.push(Window {
            channel: self.channel,
            index: self.next_window as u64,
            start_m: start as f64 * self.column_m,
            end_m: (start + n as i64) as f64 * self.column_m,
            time_s: (t0, t1),
            speed_mps: speed,
            samples,
            flags,
            features,
        });
        self.next_window += 1;
        // Drop columns no later window needs.
        let keep_from = self.next_window * self.per_hop;
        while self.first_col < keep_from {
            let Some(c) = self.columns.pop_front() else {
                break;
            };
            self.recycle(c);
            self.first_col += 1;
        }
        if self.columns.is_empty() {
            self.first_col = keep_from;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(samples: &[(f64, f64, bool)], power_at: impl Fn(f64) -> f32) -> Vec<Window> {
        let cfg = FeatureConfig::default();
        let mut w = Windower::new(0, &cfg, WindowRules::default());
        let mut pool = FeaturePool::default();
        let mut out = Vec::new();
        let mut p = vec![0f32; cfg.scales];
        for (i, &(x, v, lost)) in samples.iter().enumerate() {
            p.iter_mut().for_each(|q| *q = power_at(x));
            w.push(
                PlacedRun {
                    lost,
                    ..PlacedRun::one(x, i as f64 / 10240.0, v, &p)
                },
                &mut pool,
                &mut out,
            );
        }
        out
    }

    fn constant_speed(from_m: f64, to_m: f64, v: f64) -> Vec<(f64, f64, bool)> {
        let dx = v / 10240.0;
        (0..((to_m - from_m) / dx) as usize)
            .map(|i| (from_m + i as f64 * dx, v, false))
            .collect()
    }

    #[test]
    fn windows_are_fixed_in_distance_and_overlap_by_the_hop() {
        let out = run(&constant_speed(0.0, 30.0, 20.0), |_| 1.0);
        // Windows of 6.4 m every 3.2 m, complete before 30 m: starts 0, 3.2, ..., 22.4.
        assert_eq!(out.len(), 8);
        for (k, w) in out.iter().enumerate() {
            assert!(
                (w.start_m - 3.2 * k as f64).abs() < 1e-9
                    && (w.end_m - w.start_m - 6.4).abs() < 1e-9
            );
            assert!(
                w.flags.usable() && w.flags.empty_columns == 0,
                "{:?}",
                w.flags
            );
            // 6.4 m at 20 m/s = 0.32 s = 3277 samples.
            assert!((w.samples as i64 - 3277).abs() <= 2, "{}", w.samples);
        }
        // At half the speed a window spans twice the time.
        let slow = run(&constant_speed(0.0, 14.0, 10.0), |_| 1.0);
        assert!((slow[0].time_s.1 - slow[0].time_s.0 - 0.64).abs() < 0.01);
    }

    #[test]
    fn power_lands_in_the_column_of_its_chainage() {
        // Power 100 only between 4.00 and 4.025 m: column 160 of window 0, 32 of window 1.
        let out = run(&constant_speed(0.0, 20.0, 15.0), |x| {
            if (4.0..4.025).contains(&x) {
                100.0
            } else {
                0.0
            }
        });
        let cfg = FeatureConfig::default();
        let hot = cfg.feature(100.0);
        let cold = cfg.feature(0.0);
        let n = cfg.columns;
        assert_eq!(out[0].features[160], hot);
        assert_eq!(out[0].features[159], cold);
        assert_eq!(out[0].features[5 * n + 160], hot, "every scale row");
        assert_eq!(out[1].features[32], hot);
        assert_eq!(out[2].features.iter().filter(|&&v| v == hot).count(), 0);
    }

    #[test]
    fn a_chainage_jump_restarts_the_windows_instead_of_emitting_empty_ones() {
        let mut samples = constant_speed(0.0, 10.0, 20.0);
        // 2,000 km ahead: a corrupted odometer reading that got through.
        samples.extend(constant_speed(2_000_000.0, 2_000_010.0, 20.0));
        let out = run(&samples, |_| 1.0);
        assert!(out.len() <= 6, "{} windows", out.len());
        assert!(out.iter().any(|w| w.start_m >= 2_000_000.0));
    }

    #[test]
    fn slow_windows_and_lost_samples_are_flagged() {
        let mut s = constant_speed(0.0, 7.0, 2.0);
        let out = run(&s, |_| 1.0);
        assert!(out[0].flags.low_speed && !out[0].flags.usable());
        s = constant_speed(0.0, 14.0, 20.0);
        // Lose 5% of the samples of the first window (a burst of lost frames).
        for v in s.iter_mut().skip(1000).take(170) {
            v.2 = true;
        }
        let out = run(&s, |_| 1.0);
        assert!(out[0].flags.degraded, "{:?}", out[0].flags);
        assert!(!out[2].flags.degraded);
    }

    fn sample(chainage_m: f64, power: &[f32]) -> PlacedRun<'_> {
        PlacedRun::one(chainage_m, 0.0, 20.0, power)
    }

    #[test]
    fn a_run_counts_as_its_samples() {
        let cfg = FeatureConfig::default();
        let (mut pool, mut one_by_one, mut as_runs) =
            (FeaturePool::default(), Vec::new(), Vec::new());
        let mut a = Windower::new(0, &cfg, WindowRules::default());
        let mut b = Windower::new(0, &cfg, WindowRules::default());
        let dx = 20.0 / 10240.0;
        // Runs of up to 9 samples of one column, some lost, some without position.
        let mut i = 0u64;
        while as_runs.len() < 3 {
            let x0 = i as f64 * dx;
            let col = a.column_of(x0);
            let lost = i % 5000 < 300;
            let mut n = 0u32;
            let mut sum = vec![0f32; cfg.scales];
            let (mut speed_sum, t0) = (0.0, i as f64 / 10240.0);
            while n < 9 && a.column_of((i + n as u64) as f64 * dx) == col {
                let k = i + n as u64;
                let p: Vec<f32> = (0..cfg.scales)
                    .map(|s| ((k + s as u64) % 17) as f32)
                    .collect();
                let speed = 20.0 + (k % 3) as f64;
                let sample = PlacedRun {
                    lost,
                    no_position: u32::from(k.is_multiple_of(7000)),
                    ..PlacedRun::one(k as f64 * dx, k as f64 / 10240.0, speed, &p)
                };
                a.push(sample, &mut pool, &mut one_by_one);
                sum.iter_mut().zip(&p).for_each(|(s, v)| *s += v);
                speed_sum += speed;
                n += 1;
            }
            let no_position = (i..i + n as u64).filter(|k| k.is_multiple_of(7000)).count() as u32;
            let run = PlacedRun {
                chainage_m: x0,
                samples: n,
                time_s: (t0, (i + n as u64 - 1) as f64 / 10240.0),
                speed_sum_mps: speed_sum,
                power: &sum,
                lost,
                no_position,
            };
            b.push(run, &mut pool, &mut as_runs);
            i += n as u64;
        }
        assert!(one_by_one.len() >= 3);
        for (x, y) in one_by_one.iter().zip(&as_runs) {
            assert_eq!(x.flags, y.flags);
            assert_eq!(
                (x.samples, x.time_s, x.index),
                (y.samples, y.time_s, y.index)
            );
            assert!((x.speed_mps - y.speed_mps).abs() < 1e-9);
            for (u, v) in x.features.iter().zip(&y.features) {
                assert!((u - v).abs() < 1e-5, "{u} vs {v}");
            }
        }
        assert!(as_runs
            .iter()
            .any(|w| w.flags.lost_samples > 0 && w.flags.no_position));
    }

    #[test]
    fn a_reused_buffer_has_every_value_rewritten() {
        let cfg = FeatureConfig::default();
        let mut w = Windower::new(0, &cfg, WindowRules::default());
        let (mut pool, mut out) = (FeaturePool::default(), Vec::new());
        let stale = vec![f32::NAN; cfg.scales * cfg.columns];
        let stale_ptr = stale.as_ptr();
        pool.give(stale);
        let p = vec![1f32; cfg.scales];
        // Samples every 10 cm only: most columns are empty and copy a neighbour.
        for i in 0..100 {
            w.push(sample(i as f64 * 0.1, &p), &mut pool, &mut out);
        }
        assert_eq!(
            out[0].features.as_ptr(),
            stale_ptr,
            "the given buffer is reused"
        );
        assert!(out[0].flags.empty_columns > 0);
        assert!(out[0].features.iter().all(|v| *v == cfg.feature(1.0)));
    }

    #[test]
    fn a_filled_pool_hands_out_its_buffers_and_keeps_no_more_than_it_had() {
        let mut pool = FeaturePool::filled(3, 10);
        let taken: Vec<Vec<f32>> = (0..4).map(|_| pool.take(10)).collect();
        assert!(pool.is_empty());
        assert!(taken.iter().all(|b| b.len() == 10));
        for b in taken {
            pool.give(b);
        }
        assert_eq!(pool.len(), 3, "the fourth buffer is freed, not kept");
    }

    #[test]
    fn a_late_sample_reaches_the_next_window_sharing_its_column() {
        let cfg = FeatureConfig::default();
        let mut w = Windower::new(0, &cfg, WindowRules::default());
        let (mut pool, mut out) = (FeaturePool::default(), Vec::new());
        let (quiet, loud) = (vec![1f32; cfg.scales], vec![1e6f32; cfg.scales]);
        let dx = 20.0 / 10240.0;
        let mut x = 0.0;
        while out.is_empty() {
            w.push(sample(x, &quiet), &mut pool, &mut out);
            x += dx;
        }
        // Column 200 (5.0 m) is in windows 0 and 1; window 0 is out, a sample arrives late.
        w.push(sample(5.01, &loud), &mut pool, &mut out);
        while out.len() < 2 {
            w.push(sample(x, &quiet), &mut pool, &mut out);
            x += dx;
        }
        let n = cfg.columns;
        assert_eq!(out[0].features[200], cfg.feature(1.0));
        assert!(
            out[1].features[72] > cfg.feature(1.0),
            "{}",
            out[1].features[72]
        );
        assert_eq!(out[1].features[71], cfg.feature(1.0));
        assert_eq!(out[1].features[3 * n + 72], out[1].features[72]);
    }

    #[test]
    fn memory_stays_bounded_over_a_long_run() {
        let cfg = FeatureConfig::default();
        let mut w = Windower::new(0, &cfg, WindowRules::default());
        let mut pool = FeaturePool::default();
        let mut out = Vec::new();
        let p = vec![1f32; cfg.scales];
        for i in 0..2_000_000u64 {
            let x = i as f64 * 20.0 / 10240.0;
            w.push(PlacedRun::one(x, 0.0, 20.0, &p), &mut pool, &mut out);
            assert!(w.columns.len() <= cfg.columns + 2);
            assert!(w.spare_columns.len() <= cfg.columns + 2);
            for win in out.drain(..) {
                pool.give(win.features);
            }
            assert!(pool.len() <= 1);
        }
    }
}
