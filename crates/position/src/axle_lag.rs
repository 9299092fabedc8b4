//! The odometer's scale from the car's own axle spacing.
//!
//! A trailing axle rolls over the same rail as the axle ahead of it on that rail, a known
//! distance later: its axle-box signal repeats the leading axle's, shifted by the spacing
//! (12.6 m between the same axles of a metro car's two bogies). Measured in odometer
//! distance, that shift is `scale × spacing`, so cross-correlating the two signals on a grid
//! of odometer distance measures the tachometer's scale error directly — to ~1e-4 per 6.4 m
//! segment in the simulator, where GNSS (2.5 m, correlated over 20 s) needs kilometres for
//! 1e-3. Pairs: axle 1 with axle 3 and axle 2 with axle 4, each rail.

use std::collections::VecDeque;

/// Odometer grid step the signals are resampled onto, m.
pub const GRID_M: f64 = 0.002;
/// Length of the leading axle's segment correlated per measurement, m.
pub const SEGMENT_M: f64 = 6.4;
/// The scale is searched within this factor of 1 (as the GNSS estimate is clamped)...
pub const SCALE_SEARCH: f64 = 0.05;
/// ...and, once this many measurements agree, within this factor of their median.
pub const SETTLED_AFTER: usize = 5;
/// Relative half-width of the search once settled.
pub const SETTLED_SEARCH: f64 = 0.003;
/// A measurement counts only with at least this normalised correlation at its peak.
pub const MIN_CORRELATION: f64 = 0.8;
/// Measurements the estimate is the median of.
pub const HISTORY: usize = 31;
/// Consecutive samples further apart than this (m of odometer) are not interpolated between.
pub const MAX_STEP_M: f64 = 0.5;

/// One channel's samples on the odometer grid.
#[derive(Debug, Default)]
struct Track {
    /// Grid index of `values[0]`.
    first: i64,
    values: VecDeque<f32>,
    last: Option<(f64, f64)>,
}

impl Track {
    fn push(&mut self, odometer_m: f64, value: f64) {
        let Some((d0, v0)) = self.last else {
            self.first = (odometer_m / GRID_M).ceil() as i64;
            self.last = Some((odometer_m, value));
            return;
        };
        if odometer_m <= d0 {
            return; // standing, or not yet past the last sample
        }
        if odometer_m - d0 > MAX_STEP_M {
            // A gap or an odometer jump: nothing to interpolate across; start over here.
            self.values.clear();
            self.first = (odometer_m / GRID_M).ceil() as i64;
            self.last = Some((odometer_m, value));
            return;
        }
        let mut k = self.end();
        while k as f64 * GRID_M <= odometer_m {
            let w = (k as f64 * GRID_M - d0) / (odometer_m - d0);
            self.values.push_back((v0 + w * (value - v0)) as f32);
            k += 1;
        }
        self.last = Some((odometer_m, value));
    }

    fn end(&self) -> i64 {
        self.first + self.values.len() as i64
    }

    fn slice(&self, from: i64, len: usize) -> Option<Vec<f32>> {
        let start = usize::try_from(from - self.first).ok()?;
        (start + len <= self.values.len()).then(|| {
            self.values
                .range(start..start + len)
                .copied()
                .collect::<Vec<f32>>()
        })
    }

    fn drop_before(&mut self, k: i64) {
        while self.first < k && !self.values.is_empty() {
            self.values.pop_front();
            self.first += 1;
        }
    }
}

#[derive(Debug)]
struct Pair {
    lead: usize,
    trail: usize,
    spacing_m: f64,
    /// Grid index of the next leading segment.
    next: Option<i64>,
}

/// Scale estimate from the axle pairs of one car.
#[derive(Debug)]
pub struct AxleLagScale {
    tracks: Vec<Track>,
    pairs: Vec<Pair>,
    history: VecDeque<f64>,
    current: Option<(f64, f64)>,
    /// Segments correlated.
    pub measured: u64,
    /// Of which accepted as measurements (a peak inside the search with at least
    /// [`MIN_CORRELATION`]).
    pub accepted: u64,
}

impl AxleLagScale {
    /// For axles at `axle_offsets_m` behind the odometer's reference point; channel
    /// `2 × (axle − 1) + rail`.
    pub fn new(axle_offsets_m: [f64; 4]) -> AxleLagScale {
        let mut pairs = Vec::new();
        for (a, b) in [(0usize, 2usize), (1, 3)] {
            let spacing_m = axle_offsets_m[b] - axle_offsets_m[a];
            if spacing_m > SEGMENT_M {
                for rail in 0..2 {
                    pairs.push(Pair {
                        lead: 2 * a + rail,
                        trail: 2 * b + rail,
                        spacing_m,
                        next: None,
                    });
                }
            }
        }
        AxleLagScale {
            tracks: (0..8).map(|_| Track::default()).collect(),
            pairs,
            history: VecDeque::new(),
            current: None,
            measured: 0,
            accepted: 0,
        }
    }

    /// The same car running with its other end (axle 4) leading: each pair's trailing axle
    /// now leads. Measurements start again.
    pub fn b_end_leading(axle_offsets_m: [f64; 4]) -> AxleLagScale {
        let mut s = AxleLagScale::new(axle_offsets_m);
        for p in &mut s.pairs {
            std::mem::swap(&mut p.lead, &mut p.trail);
        }
        s
    }

    /// One accelerometer sample of `channel` at an odometer distance (uncorrected for scale).
    /// Returns true when a new measurement changed the estimate.
    pub fn push(&mut self, channel: usize, odometer_m: f64, value: f64) -> bool {
        let Some(t) = self.tracks.get_mut(channel) else {
            return false;
        };
        t.push(odometer_m, value);
        let mut changed = false;
        for i in 0..self.pairs.len() {
            let p = &self.pairs[i];
            if p.lead == channel || p.trail == channel {
                changed |= self.measure(i);
            }
        }
        changed
    }

    /// The scale (odometer distance per true distance) and its relative standard error, once
    /// three measurements agree.
    pub fn estimate(&self) -> Option<(f64, f64)> {
        self.current
    }

    fn update(&mut self) {
        self.current = None;
        if self.history.len() < 3 {
            return;
        }
        let mut v: Vec<f64> = self.history.iter().copied().collect();
        v.sort_by(f64::total_cmp);
        let median = v[v.len() / 2];
        let mut dev: Vec<f64> = v.iter().map(|x| (x - median).abs()).collect();
        dev.sort_by(f64::total_cmp);
        // 1.4826 × MAD ≈ σ; the median of n has ~1.25 σ/√n.
        let sigma = 1.4826 * dev[dev.len() / 2] * 1.25 / (v.len() as f64).sqrt();
        self.current = Some((median, sigma.max(1e-5)));
    }

    fn search(&self) -> (f64, f64) {
        match self.estimate() {
            Some((s, _)) if self.history.len() >= SETTLED_AFTER => {
                (s * (1.0 - SETTLED_SEARCH), s * (1.0 + SETTLED_SEARCH))
            }
            _ => (1.0 - SCALE_SEARCH, 1.0 + SCALE_SEARCH),
        }
    }

    fn measure(&mut self, i: usize) -> bool {
        let seg = (SEGMENT_M / GRID_M).round() as usize;
        let p = &self.pairs[i];
        let (lead, trail) = (&self.tracks[p.lead], &self.tracks[p.trail]);
        if lead.values.len() < seg {
            return false;
        }
        let (lo, hi) = self.search();
        let start = match p.next {
            Some(k) if k >= lead.first => k,
            _ => lead.first,
        };
        let lag_lo = (lo * p.spacing_m / GRID_M).floor() as i64;
        let lag_hi = (hi * p.spacing_m / GRID_M).ceil() as i64;
        if lead.end() < start + seg as i64 || trail.end() < start + lag_hi + seg as i64 + 2 {
            self.pairs[i].next = Some(start);
            return false;
        }
        let spacing_m = p.spacing_m;
        let (lead_ch, trail_ch) = (p.lead, p.trail);
        let x = lead.slice(start, seg);
        let y = trail.slice(start + lag_lo - 1, seg + (lag_hi - lag_lo) as usize + 3);
        self.pairs[i].next = Some(start + seg as i64);
        self.prune(lead_ch, trail_ch, start + seg as i64, lag_lo);
        // None: the trailing axle's grid starts later than this segment needs; skip ahead.
        let (Some(x), Some(y)) = (x, y) else {
            return false;
        };
        self.measured += 1;
        let mean = |v: &[f32]| v.iter().map(|&a| a as f64).sum::<f64>() / v.len() as f64;
        let mx = mean(&x);
        let xc: Vec<f64> = x.iter().map(|&a| a as f64 - mx).collect();
        let xx: f64 = xc.iter().map(|a| a * a).sum();
        // Correlation at lag offsets 0..=n+1 of y (offset 1 is lag_lo).
        let n = (lag_hi - lag_lo) as usize;
        let corr = |o: usize| -> (f64, f64) {
            let w = &y[o..o + seg];
            let my = mean(w);
            let (mut xy, mut yy) = (0.0, 0.0);
            for (a, &b) in xc.iter().zip(w) {
                let b = b as f64 - my;
                xy += a * b;
                yy += b * b;
            }
            (xy, yy)
        };
        let mut best = (0usize, f64::MIN, 0.0);
        for o in 1..=n + 1 {
            let (xy, yy) = corr(o);
            if xy > best.1 {
                best = (o, xy, yy);
            }
        }
        let (o, xy, yy) = best;
        let rho = xy / (xx * yy).sqrt().max(1e-30);
        // NaN (a silent segment) fails too.
        if rho.is_nan() || rho < MIN_CORRELATION || o == 1 || o == n + 1 {
            return false;
        }
        let (c0, c2) = (corr(o - 1).0, corr(o + 1).0);
        let denom = c0 - 2.0 * xy + c2;
        let frac = if denom < 0.0 {
            (0.5 * (c0 - c2) / denom).clamp(-0.5, 0.5)
        } else {
            0.0
        };
        let lag_m = (lag_lo as f64 + (o as f64 - 1.0) + frac) * GRID_M;
        self.accepted += 1;
        self.history.push_back(lag_m / spacing_m);
        if self.history.len() > HISTORY {
            self.history.pop_front();
        }
        self.update();
        true
    }

    /// Drops what no later measurement of pair `i` needs (a channel belongs to one pair).
    fn prune(&mut self, lead: usize, trail: usize, next: i64, lag_lo: i64) {
        self.tracks[lead].drop_before(next);
        self.tracks[trail].drop_before(next + lag_lo - 2);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A rail "fingerprint": a sum of incommensurate sines of rail position.
    fn rail(x_m: f64) -> f64 {
        (x_m * 37.1).sin() + 0.7 * (x_m * 91.3 + 1.0).sin() + 0.5 * (x_m * 213.7 + 2.0).sin()
    }

    #[test]
    fn finds_the_odometer_scale_from_the_axle_spacing() {
        let offsets = [0.0, 2.2, 12.6, 14.8];
        for scale in [0.99, 1.0, 1.0073] {
            let mut est = AxleLagScale::new(offsets);
            // Axle 1 runs 120 m in 0.5 mm true steps; each axle reads the rail where it is.
            let mut x = 0.0;
            while x < 120.0 {
                let odometer_m = x * scale;
                for (ax, off) in offsets.iter().enumerate() {
                    for rail_side in 0..2 {
                        let p = x - off;
                        let v = rail(p + 1000.0 * rail_side as f64);
                        est.push(2 * ax + rail_side, odometer_m, v);
                    }
                }
                x += 0.0005;
            }
            let (s, sigma) = est.estimate().expect("an estimate after 120 m");
            assert!((s - scale).abs() < 2e-4, "scale {scale}: got {s} ± {sigma}");
            assert!(est.accepted >= 20, "{} of {}", est.accepted, est.measured);
        }
    }

    #[test]
    fn finds_the_scale_with_the_other_end_leading() {
        let offsets = [0.0, 2.2, 12.6, 14.8];
        let scale = 1.0041;
        let mut est = AxleLagScale::b_end_leading(offsets);
        let mut wrong_way = AxleLagScale::new(offsets);
        // Axle 4 leads: axle k is 14.8 − offset_k behind it.
        let mut x = 0.0;
        while x < 120.0 {
            for (ax, off) in offsets.iter().enumerate() {
                for rail_side in 0..2 {
                    let v = rail(x - (14.8 - off) + 1000.0 * rail_side as f64);
                    est.push(2 * ax + rail_side, x * scale, v);
                    wrong_way.push(2 * ax + rail_side, x * scale, v);
                }
            }
            x += 0.0005;
        }
        let (s, sigma) = est.estimate().expect("an estimate after 120 m");
        assert!((s - scale).abs() < 2e-4, "got {s} ± {sigma}");
        // The A-end pairing finds no scale, or a wrong one.
        let wrong = wrong_way.estimate();
        assert!(
            wrong.is_none_or(|(w, _)| (w - scale).abs() > 0.005),
            "A-end pairs on a B-end run: {wrong:?}"
        );
    }

    #[test]
    fn unrelated_signals_give_no_estimate() {
        let mut est = AxleLagScale::new([0.0, 2.2, 12.6, 14.8]);
        let mut lcg = 7u64;
        let mut noise = || {
            lcg = lcg.wrapping_mul(6364136223846793005).wrapping_add(1);
            (lcg >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let mut x = 0.0;
        while x < 80.0 {
            for ch in 0..8 {
                est.push(ch, x, noise());
            }
            x += 0.001;
        }
        assert!(est.measured > 0);
        assert_eq!(est.estimate(), None, "{} accepted", est.accepted);
    }

    #[test]
    fn memory_stays_bounded_on_a_long_run() {
        let mut est = AxleLagScale::new([0.0, 2.2, 12.6, 14.8]);
        let mut x = 0.0;
        while x < 400.0 {
            for ch in 0..8 {
                let off = [0.0, 2.2, 12.6, 14.8][ch / 2];
                est.push(ch, x, rail(x - off));
            }
            x += 0.002;
        }
        let held: usize = est.tracks.iter().map(|t| t.values.len()).sum();
        // Each channel holds at most a segment plus the spacing and search: ~20 m of grid.
        assert!(held < 8 * 11_000, "{held} grid values held");
    }
}
