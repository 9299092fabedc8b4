//! Position: sensor clocks onto the host clock, and odometry fused with GNSS into a chainage
//! (distance along the run) and a latitude/longitude with an uncertainty.
//!
//! - Clocks: every sensor stamps its frames with its own free-running microsecond clock. The
//!   host receive time is that stamp plus an offset, a drift (≤ ±100 ppm) and a positive
//!   transmission latency; the smallest (receive − stamp) of each second is the latency-free
//!   offset, and a line through the last 60 of them gives offset and drift.
//! - Chainage: the tachometer's distance, held at the last good speed while it reports slip or
//!   slide, and divided by its scale factor. The scale factor is estimated by least squares of
//!   the GNSS path length (a polyline of fixes at least 50 m apart) against odometer distance,
//!   anchored at the start of the run, once 200 m have been run — until the axle spacing
//!   gives a better one ([`crate::axle_lag`], after ~20 m), which then replaces it.
//! - Latitude/longitude: with a track map ([`crate::route`]), the map's point at the chainage;
//!   without, the GNSS fixes interpolated by chainage, extrapolated along the last heading
//!   through an outage.

use crate::placement::{GnssErrorModel, Placement, PlacementFilter};
use crate::route::{GeoPoint, RunOnRoute, RunStart, MAX_OFF_ROUTE_M};
use std::collections::VecDeque;

/// Offset and drift of one sensor clock relative to the host clock.
#[derive(Debug, Clone)]
pub struct ClockSync {
    modulus_us: u64,
    last_raw: Option<u64>,
    unwrapped_us: u64,
    bucket: Option<(i64, f64, f64)>,
    minima: VecDeque<(f64, f64)>,
    fit: Option<(f64, f64, f64)>,
}

impl ClockSync {
    /// A clock whose stamps wrap at `modulus_us`.
    pub fn new(modulus_us: u64) -> ClockSync {
        ClockSync {
            modulus_us,
            last_raw: None,
            unwrapped_us: 0,
            bucket: None,
            minima: VecDeque::new(),
            fit: None,
        }
    }

    /// Unwraps a stamp to seconds of sensor time (monotonic while frames are < half a wrap apart).
    pub fn unwrap_s(&mut self, raw_us: u32) -> f64 {
        let raw = raw_us as u64 % self.modulus_us;
        match self.last_raw {
            None => self.unwrapped_us = raw,
            Some(prev) => {
                let step = (raw + self.modulus_us - prev) % self.modulus_us;
                if step < self.modulus_us / 2 {
                    self.unwrapped_us += step;
                } else {
                    self.unwrapped_us -= self.modulus_us - step;
                }
            }
        }
        self.last_raw = Some(raw);
        self.unwrapped_us as f64 * 1e-6
    }

    /// Adds an observation: sensor time and host receive time of the same frame.
    pub fn observe(&mut self, sensor_s: f64, host_s: f64) {
        let d = host_s - sensor_s;
        let sec = sensor_s.floor() as i64;
        match &mut self.bucket {
            Some((b, t, m)) if *b == sec => {
                if d < *m {
                    *m = d;
                    *t = sensor_s;
                }
            }
            _ => {
                if let Some((_, t, m)) = self.bucket.take() {
                    self.minima.push_back((t, m));
                    if self.minima.len() > 60 {
                        self.minima.pop_front();
                    }
                    self.refit();
                }
                self.bucket = Some((sec, sensor_s, d));
            }
        }
        if self.minima.is_empty() {
            // Until the first second is complete: the best offset so far, no drift.
            let (_, _, m) = self.bucket.expect("just set");
            self.fit = Some((sensor_s, m, 0.0));
        }
    }

    fn refit(&mut self) {
        let n = self.minima.len() as f64;
        let mt = self.minima.iter().map(|p| p.0).sum::<f64>() / n;
        let md = self.minima.iter().map(|p| p.1).sum::<f64>() / n;
        let sxx: f64 = self.minima.iter().map(|p| (p.0 - mt).powi(2)).sum();
        let sxy: f64 = self.minima.iter().map(|p| (p.0 - mt) * (p.1 - md)).sum();
        let slope = if self.minima.len() >= 5 && sxx > 0.0 {
            (sxy / sxx).clamp(-2e-4, 2e-4)
        } else {
            0.0
        };
        self.fit = Some((mt, md, slope));
    }

    /// Host time of a sensor time.
    pub fn host_s(&self, sensor_s: f64) -> f64 {
        match self.fit {
            Some((t0, d0, slope)) => sensor_s + d0 + slope * (sensor_s - t0),
            None => sensor_s,
        }
    }
}

/// A fused position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Position {
    /// Distance along the run from its start.
    pub chainage_m: f64,
    /// Latitude (NaN when no fix has been seen yet).
    pub lat: f64,
    /// Longitude.
    pub lon: f64,
    /// 1σ uncertainty of the chainage.
    pub sigma_m: f64,
    /// Speed.
    pub speed_mps: f64,
    /// Whether the position rests on a track map or a GNSS fix seen so far.
    pub valid: bool,
}

/// Where the vehicle is along the track at a moment, without the geographic position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Along {
    /// Distance along the run from its start.
    pub chainage_m: f64,
    /// Speed.
    pub speed_mps: f64,
    /// Seconds to the nearest odometry reading.
    pub odometry_gap_s: f64,
    /// The odometer's distance (slip-corrected, not scaled): what the axle-lag scale
    /// estimate ([`crate::axle_lag`]) measures in.
    pub odometer_m: f64,
}

/// Odometry and GNSS fusion.
#[derive(Debug, Clone)]
pub struct PositionFusion {
    /// (host time, raw odometer distance, corrected distance before scaling, speed)
    odo: VecDeque<(f64, f64, f64, f64)>,
    last_raw_m: Option<f64>,
    corrected_m: f64,
    good_speed: f64,
    /// GNSS: (host time, lat, lon) of valid fixes, and the decimated polyline with its path length.
    fixes: VecDeque<(f64, f64, f64)>,
    poly: Vec<(f64, f64, f64, f64)>,
    sum_dg: f64,
    sum_dd: f64,
    scale: f64,
    /// Relative standard error of the scale once it comes from the axle spacing (then it,
    /// not GNSS, sets `scale`).
    axle_scale_sigma: Option<f64>,
    /// (odometer-corrected distance, lat, lon) of recent fixes, to interpolate positions by distance.
    track: VecDeque<(f64, f64, f64)>,
    /// Implausible readings in a row (and the last of them): a run of mutually consistent ones
    /// is a real reset, accepted.
    odo_suspects: u32,
    gnss_suspect: Option<(f64, f64, f64)>,
    /// Odometry readings refused as implausible (corrupted distance or speed).
    pub rejected_odometry: u64,
    /// GNSS fixes refused as implausible (a jump no train makes).
    pub rejected_gnss: u64,
    /// The track map, when there is one: positions are on it.
    route: Option<RunOnRoute>,
    /// The run's start on the map from the fixes, when the map does not give it.
    placement: PlacementFilter,
    /// How far the GNSS antenna is behind the leading axle (the chainage reference), m.
    antenna_behind_m: f64,
    /// Passes since the start: the train turned round this many times.
    turns: u32,
}

/// No train runs faster; readings implying more are corrupt.
pub const MAX_SPEED_MPS: f64 = 100.0;

impl Default for PositionFusion {
    fn default() -> Self {
        PositionFusion {
            odo: VecDeque::new(),
            last_raw_m: None,
            corrected_m: 0.0,
            good_speed: 0.0,
            fixes: VecDeque::new(),
            poly: Vec::new(),
            sum_dg: 0.0,
            sum_dd: 0.0,
            scale: 1.0,
            axle_scale_sigma: None,
            track: VecDeque::new(),
            odo_suspects: 0,
            gnss_suspect: None,
            rejected_odometry: 0,
            rejected_gnss: 0,
            route: None,
            placement: PlacementFilter::new(GnssErrorModel::default()),
            antenna_behind_m: 0.0,
            turns: 0,
        }
    }
}

/// Distance between two nearby positions on the WGS-84 ellipsoid (a sphere's 111.32 km per
/// degree would bias the GNSS path length, hence the odometer scale, by ~0.1%).
fn dist_m(lat0: f64, lon0: f64, lat1: f64, lon1: f64) -> f64 {
    let (mlat, mlon) = crate::route::metres_per_degree(0.5 * (lat0 + lat1));
    ((lat1 - lat0) * mlat).hypot((lon1 - lon0) * mlon)
}

impl PositionFusion {
    /// Places every position on this track map from now on.
    pub fn set_route(&mut self, route: RunOnRoute) {
        self.route = Some(route);
    }

    /// The GNSS receiver's error, as the placement on the map assumes it (before the first fix).
    pub fn set_gnss_model(&mut self, model: GnssErrorModel) {
        self.placement = PlacementFilter::new(model);
    }

    /// Where the GNSS antenna is: this far behind the leading axle, m. It changes when the
    /// car's other end leads; fixes after the call are placed with it.
    pub fn set_antenna_behind_m(&mut self, behind_m: f64) {
        self.antenna_behind_m = behind_m;
    }

    /// The train turned round at standstill (its other end leads now, `behind_m` being its
    /// outer axles' distance): a new pass along the map starts here, back the way it came.
    /// A start the map settings gave carries over, mirrored about the turn; one found from
    /// the fixes is found again from the fixes that follow. The fixes' track without a map
    /// starts again too: the chainage reference, the leading axle, moved to the other end.
    pub fn turn_round(&mut self, t_s: f64, behind_m: f64) {
        self.turns += 1;
        let c_t = self.along(t_s).chainage_m;
        if let Some(r) = self.route.as_mut() {
            r.start = r.start.map(|old| {
                // The new leading axle stood where the old one's chainage minus the car was.
                let at = old.route_m(c_t - behind_m);
                let reverse = !old.reverse;
                RunStart {
                    start_m: if reverse { at + c_t } else { at - c_t },
                    reverse,
                }
            });
        }
        self.placement = PlacementFilter::new(self.placement.model());
        self.track.clear();
        self.poly.clear();
    }

    /// Times the train turned round ([`PositionFusion::turn_round`]).
    pub fn turns(&self) -> u32 {
        self.turns
    }

    /// Where the run lies on the map: the start the map settings give (σ 0), or the one
    /// found from the fixes so far; `None` without a map or before the direction is known.
    pub fn placement(&self) -> Option<Placement> {
        let r = self.route.as_ref()?;
        match r.start {
            Some(start) => Some(Placement {
                start,
                sigma_m: 0.0,
            }),
            None => self.placement.placement(),
        }
    }

    /// An odometry reading at host time `t_s`: distance counter (wrapping at 2^32 mm), speed,
    /// and whether the tachometer reports slip or slide.
    pub fn odometry(&mut self, t_s: f64, distance_mm: u32, speed_mps: f64, slipping: bool) {
        let raw = distance_mm as f64 * 1e-3;
        let step = match self.last_raw_m {
            None => 0.0,
            Some(prev) => {
                let mut d = raw - prev;
                if d < -2_147_483.648 {
                    d += 4_294_967.296; // counter wrapped
                }
                d
            }
        };
        let dt = self.odo.back().map_or(0.0, |b| t_s - b.0);
        let plausible = step.abs() <= MAX_SPEED_MPS * dt.max(0.0) + 1.0
            && (0.0..=MAX_SPEED_MPS).contains(&speed_mps.abs());
        if !plausible && self.odo.back().is_some() {
            self.rejected_odometry += 1;
            self.odo_suspects += 1;
            if self.odo_suspects < 3 {
                return;
            }
            // Three in a row: the counter was reset; carry on from here.
            self.last_raw_m = Some(raw);
            self.odo_suspects = 0;
            return;
        }
        self.odo_suspects = 0;
        self.last_raw_m = Some(raw);
        if slipping {
            // The wheel speed is wrong now: dead-reckon with the last good speed.
            self.corrected_m += self.good_speed * self.scale * dt.max(0.0);
        } else {
            self.corrected_m += step;
            self.good_speed = speed_mps / self.scale;
        }
        self.odo
            .push_back((t_s, raw, self.corrected_m, speed_mps / self.scale));
        while self.odo.len() > 2 && t_s - self.odo[1].0 > 5.0 {
            self.odo.pop_front();
        }
    }

    /// A GNSS fix at host time `t_s` (`valid` false during an outage).
    pub fn gnss(&mut self, t_s: f64, lat: f64, lon: f64, valid: bool) {
        if !valid || !lat.is_finite() || !lon.is_finite() || lat.abs() > 90.0 || lon.abs() > 180.0 {
            return;
        }
        if let Some(&(t0, la, lo)) = self.fixes.back() {
            let moved = dist_m(la, lo, lat, lon);
            if moved > MAX_SPEED_MPS * (t_s - t0).max(0.0) + 50.0 {
                // Accept a jump only when the next fix confirms it (a reset after an outage).
                let confirmed = self.gnss_suspect.is_some_and(|(ts, sla, slo)| {
                    dist_m(sla, slo, lat, lon) <= MAX_SPEED_MPS * (t_s - ts).max(0.0) + 50.0
                });
                if !confirmed {
                    self.rejected_gnss += 1;
                    self.gnss_suspect = Some((t_s, lat, lon));
                    return;
                }
            }
        }
        self.gnss_suspect = None;
        // The fix is where the antenna was: behind the leading axle.
        let d = self.distance_after(t_s, self.readings_until(t_s)).0
            - self.antenna_behind_m * self.scale;
        if let Some(r) = self.route.as_ref().filter(|r| r.start.is_none()) {
            let (route_m, off_m) = r.route.project(GeoPoint { lat, lon });
            // A fix past either end of the map projects onto the end: no along-track
            // information, only a bound, and a bias if taken for a position.
            let inside = route_m > 0.0 && route_m < r.route.length_m();
            if off_m <= MAX_OFF_ROUTE_M && inside {
                self.placement.add(t_s, d / self.scale, route_m);
            }
        }
        self.fixes.push_back((t_s, lat, lon));
        if self.fixes.len() > 600 {
            self.fixes.pop_front();
        }
        // Path length along fixes at least 50 m apart (less noise than summing every fix).
        let add = match self.poly.last() {
            None => true,
            Some(&(_, la, lo, _)) => dist_m(la, lo, lat, lon) >= 50.0,
        };
        if add {
            let g = match self.poly.last() {
                None => 0.0,
                Some(&(_, la, lo, g)) => g + dist_m(la, lo, lat, lon),
            };
            let d0 = self.poly.first().map_or(d, |p| p.0);
            self.poly.push((d, lat, lon, g));
            let dd = d - d0;
            if dd > 200.0 {
                self.sum_dg += dd * g;
                self.sum_dd += dd * dd;
                if self.axle_scale_sigma.is_none() {
                    self.scale = (self.sum_dg / self.sum_dd).recip().clamp(0.95, 1.05);
                }
                // Keep the polyline short: only its last point is needed for the next length.
                if self.poly.len() > 2 {
                    let last = *self.poly.last().expect("non-empty");
                    self.poly.truncate(1);
                    self.poly.push(last);
                }
            }
        }
        self.track.push_back((d, lat, lon));
        if self.track.len() > 600 {
            self.track.pop_front();
        }
    }

    /// Seconds from `t_s` to the nearest odometry reading (infinite before the first): a
    /// position far from any reading is dead-reckoned and not to be trusted.
    pub fn odometry_gap_s(&self, t_s: f64) -> f64 {
        self.gap_after(t_s, self.readings_until(t_s))
    }

    /// Chainage, speed and odometry gap at a host time with one search of the odometry: what
    /// placing each sample on the track needs (the same as [`PositionFusion::at`] and
    /// [`PositionFusion::odometry_gap_s`] give).
    pub fn along(&self, t_s: f64) -> Along {
        let k = self.readings_until(t_s);
        let (d, v) = self.distance_after(t_s, k);
        Along {
            chainage_m: d / self.scale,
            speed_mps: v,
            odometry_gap_s: self.gap_after(t_s, k),
            odometer_m: d,
        }
    }

    /// Odometry readings at or before `t_s`.
    fn readings_until(&self, t_s: f64) -> usize {
        self.odo.partition_point(|o| o.0 <= t_s)
    }

    /// The odometry gap at `t_s`, `k` the number of readings at or before it.
    fn gap_after(&self, t_s: f64, k: usize) -> f64 {
        let after = self.odo.get(k).map_or(f64::INFINITY, |o| o.0 - t_s);
        let before = k
            .checked_sub(1)
            .and_then(|i| self.odo.get(i))
            .map_or(f64::INFINITY, |o| t_s - o.0);
        after.min(before)
    }

    /// Corrected odometer distance and speed at a host time (interpolated; extrapolated past the
    /// last reading by its speed), `k` the number of readings at or before it.
    fn distance_after(&self, t_s: f64, k: usize) -> (f64, f64) {
        let n = self.odo.len();
        if n == 0 {
            return (0.0, 0.0);
        }
        if k == 0 {
            return (self.odo[0].2, self.odo[0].3);
        }
        if k == n {
            let (t, _, d, v) = self.odo[n - 1];
            return (d + v * self.scale * (t_s - t).clamp(0.0, 1.0), v);
        }
        let (a, b) = (self.odo[k - 1], self.odo[k]);
        let w = (t_s - a.0) / (b.0 - a.0).max(1e-9);
        (a.2 + w * (b.2 - a.2), a.3 + w * (b.3 - a.3))
    }

    /// Position at a host time.
    pub fn at(&self, t_s: f64) -> Position {
        let (d, v) = self.distance_after(t_s, self.readings_until(t_s));
        let chainage_m = d / self.scale;
        let (lat, lon, valid) = self.latlon_at(d);
        // Uncertainty: residual scale error over the distance run, plus the slip dead-reckoning.
        let scale_sigma = if let Some(rel) = self.axle_scale_sigma {
            rel
        } else if self.sum_dd > 0.0 {
            3.0 / self.sum_dd.sqrt()
        } else {
            0.01
        };
        Position {
            chainage_m,
            lat,
            lon,
            sigma_m: (chainage_m * scale_sigma).hypot(0.1),
            speed_mps: v,
            valid,
        }
    }

    /// Latitude and longitude of a chainage (NaN before the first fix): where each axle's
    /// window lies, not where the reference axle was at the time.
    pub fn latlon_of(&self, chainage_m: f64) -> (f64, f64) {
        let (lat, lon, _) = self.latlon_at(chainage_m * self.scale);
        (lat, lon)
    }

    fn latlon_at(&self, d: f64) -> (f64, f64, bool) {
        if let Some(r) = &self.route {
            if let Some(start) = r
                .start
                .or_else(|| self.placement.placement().map(|p| p.start))
            {
                let p = r.route.position(start.route_m(d / self.scale));
                return (p.lat, p.lon, true);
            }
        }
        let n = self.track.len();
        if n == 0 {
            return (f64::NAN, f64::NAN, false);
        }
        if n == 1 {
            let (_, la, lo) = self.track[0];
            return (la, lo, true);
        }
        let k = self.track.partition_point(|p| p.0 <= d).clamp(1, n - 1);
        // Between fixes: the two around d. Past the last fix (an outage): along a heading taken
        // over ≥ 200 m of fixes, as a heading from fixes a few metres apart is mostly noise.
        let past_end = d > self.track[n - 1].0;
        let baseline = if past_end { 200.0 } else { 0.0 };
        let mut j = k - 1;
        while j > 0 && self.track[k].0 - self.track[j].0 < baseline {
            j -= 1;
        }
        let (a, b) = (self.track[j], self.track[k]);
        let w = (d - a.0) / (b.0 - a.0).max(1e-6);
        (a.1 + w * (b.1 - a.1), a.2 + w * (b.2 - a.2), true)
    }

    /// Current odometer scale estimate (odometer distance per true distance).
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// Sets the scale measured from the axle spacing (with its relative standard error); from
    /// now on it, not GNSS, scales the odometer. Values outside the GNSS estimate's clamp are
    /// refused.
    pub fn set_axle_scale(&mut self, scale: f64, sigma_rel: f64) {
        if (0.95..=1.05).contains(&scale) && sigma_rel.is_finite() {
            self.scale = scale;
            self.axle_scale_sigma = Some(sigma_rel);
        }
    }
}

#[cfg(test)]
mod tests;
