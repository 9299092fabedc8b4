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
mod tests;
