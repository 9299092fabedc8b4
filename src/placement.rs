//! Placement: where the run lies on the track map, from every GNSS fix of the run, and the
//! alarms' positions corrected as it improves.
//!
//! The route chainage of the run's chainage `c` is `s + c` (or `s − c` running towards
//! decreasing route chainage): one unknown, the start `s`. Each fix projected onto the map
//! measures `s` plus the receiver's along-track error. That error is not white — a receiver's
//! error wanders with multipath and the atmosphere — and is modelled as first-order
//! Gauss–Markov (σ, correlation time τ: [`GnssErrorModel`]) plus a small white part. A
//! two-state Kalman filter (`s`, the receiver's error `b`) estimates `s`: correlated fixes
//! are not counted as independent, so its σ is the error it really has. As `s` is constant,
//! the estimate after the latest fix is also the smoothed estimate for every earlier moment:
//! an alarm placed early is placed again, better, later — published as a revision of the
//! same alarm ([`AlarmPlacer`]). Where the map lists welds and joints, the ones the detector
//! sees place the run to decimetres; two sightings must agree before they count, since an
//! asset register has entries missing or misplaced.

use crate::alarm::Alarm;
use crate::route::{LandmarkKind, Route, RunStart};

/// The GNSS receiver's along-track error as the placement filter assumes it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GnssErrorModel {
    /// 1σ of the slowly wandering (Gauss–Markov) part, per axis, m.
    pub sigma_m: f64,
    /// Its correlation time, s.
    pub correlation_s: f64,
    /// 1σ of the white part (fix to fix), m.
    pub white_m: f64,
}

impl Default for GnssErrorModel {
    /// A single-frequency receiver in open sky (the simulator's: 2.5 m, 20 s).
    fn default() -> Self {
        GnssErrorModel {
            sigma_m: 2.5,
            correlation_s: 20.0,
            white_m: 0.2,
        }
    }
}

/// Distance run before the direction is taken from the fixes (their error is metres).
const DIRECTION_AFTER_M: f64 = 50.0;
/// Fixes whose innovation exceeds this many σ are refused (a projection onto the wrong
/// stretch of a route that passes near itself, multipath).
const GATE_SIGMA: f64 = 5.0;
/// Refused fixes in a row after which the filter starts again from the next fix.
const RESTART_AFTER: u32 = 50;

/// Where the run lies on the map, with the 1σ error of that placement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Placement {
    /// The run's start on the map and its direction.
    pub start: RunStart,
    /// 1σ error of `start.start_m`, m (0 for a start given in the settings).
    pub sigma_m: f64,
}

/// The Kalman filter of the run's start on the map.
#[derive(Debug, Clone)]
pub struct PlacementFilter {
    model: GnssErrorModel,
    /// (run chainage, route chainage) of the first fix, until the direction is known.
    first: Option<(f64, f64)>,
    /// Fixes seen before the direction was known: (time, run chainage, route chainage).
    pending: Vec<(f64, f64, f64)>,
    reverse: Option<bool>,
    /// State: start `s` and the receiver's error `b`; covariance.
    x: [f64; 2],
    p: [[f64; 2]; 2],
    last_t: Option<f64>,
    refused_in_a_row: u32,
    /// Fixes refused by the innovation gate.
    pub refused: u64,
}

impl PlacementFilter {
    /// A filter assuming `model`.
    pub fn new(model: GnssErrorModel) -> PlacementFilter {
        PlacementFilter {
            model,
            first: None,
            pending: Vec::new(),
            reverse: None,
            x: [0.0; 2],
            p: [[0.0; 2]; 2],
            last_t: None,
            refused_in_a_row: 0,
            refused: 0,
        }
    }

    /// A fix at host time `t_s`, run chainage `run_m`, projected to route chainage `route_m`.
    pub fn add(&mut self, t_s: f64, run_m: f64, route_m: f64) {
        let Some(reverse) = self.reverse else {
            match self.first {
                None => self.first = Some((run_m, route_m)),
                Some((c0, r0)) if (run_m - c0).abs() >= DIRECTION_AFTER_M => {
                    self.reverse = Some((route_m - r0) * (run_m - c0) < 0.0);
                }
                Some(_) => {}
            }
            self.pending.push((t_s, run_m, route_m));
            if self.reverse.is_some() {
                for (t, c, r) in std::mem::take(&mut self.pending) {
                    self.add(t, c, r);
                }
            }
            return;
        };
        let z = if reverse {
            route_m + run_m
        } else {
            route_m - run_m
        };
        let (sigma, white2) = (self.model.sigma_m, self.model.white_m.powi(2));
        let Some(last_t) = self.last_t else {
            // Exact posterior of the first fix under a flat prior on s.
            self.x = [z, 0.0];
            self.p = [
                [sigma * sigma + white2, -sigma * sigma],
                [-sigma * sigma, sigma * sigma],
            ];
            self.last_t = Some(t_s);
            return;
        };
        let dt = (t_s - last_t).max(0.0);
        let phi = (-dt / self.model.correlation_s.max(1e-3)).exp();
        let (x, mut p) = ([self.x[0], phi * self.x[1]], self.p);
        p[0][1] *= phi;
        p[1][0] *= phi;
        p[1][1] = phi * phi * p[1][1] + sigma * sigma * (1.0 - phi * phi);
        // z = s + b + white.
        let hp = [p[0][0] + p[1][0], p[0][1] + p[1][1]];
        let s = hp[0] + hp[1] + white2;
        let nu = z - (x[0] + x[1]);
        self.last_t = Some(t_s);
        if nu * nu > GATE_SIGMA * GATE_SIGMA * s {
            self.refused += 1;
            self.refused_in_a_row += 1;
            self.x = x;
            self.p = p;
            if self.refused_in_a_row >= RESTART_AFTER {
                // The placement itself was wrong: start again.
                *self = PlacementFilter {
                    refused: self.refused,
                    ..PlacementFilter::new(self.model)
                };
            }
            return;
        }
        self.refused_in_a_row = 0;
        let k = [hp[0] / s, hp[1] / s];
        self.x = [x[0] + k[0] * nu, x[1] + k[1] * nu];
        for (i, ki) in k.iter().enumerate() {
            for (j, hpj) in hp.iter().enumerate() {
                p[i][j] -= ki * hpj;
            }
        }
        self.p = p;
    }

    /// The placement so far, once the direction is known.
    pub fn placement(&self) -> Option<Placement> {
        let reverse = self.reverse?;
        self.last_t?;
        Some(Placement {
            start: RunStart {
                start_m: self.x[0],
                reverse,
            },
            sigma_m: self.p[0][0].max(0.0).sqrt(),
        })
    }
}

/// A revision is published when an alarm's position moved by more than this share of its
/// new σ …
const REVISE_MOVED_SIGMA: f64 = 0.5;
/// … (and at least this far, m) …
const REVISE_MOVED_MIN_M: f64 = 0.1;
/// … or its σ fell below this share of the published one.
const REVISE_SIGMA_RATIO: f64 = 0.7;
/// Alarms kept for correction (the oldest are final once this many came after them).
const KEEP_ALARMS: usize = 10_000;

/// Alarm classes that are sightings of a weld or a joint: TSS4 joints, TSS5 joint squats,
/// TSS6 welds, TSS10 joint squats with fastener defects. Either kind of asset is matched, as
/// the two are sometimes taken for each other.
const LANDMARK_CLASSES: [u8; 4] = [4, 5, 6, 10];
/// 1σ of the start one sighting gives: the detector's location of a weld or joint
/// (~0.1–0.2 m) and the register's own error, assumed.
const LANDMARK_SIGMA_M: f64 = 0.25;
/// Sightings whose starts agree within this are the same placement. A register entry off by
/// more (misplaced, or an asset taken for another) does not join them, and a placement needs
/// two that agree: one entry alone is never trusted.
const LANDMARK_AGREE_M: f64 = 0.5;
/// A sighting is matched to the nearest weld or joint within this many σ of the fixes'
/// placement, plus 1 m.
const LANDMARK_GATE_SIGMA: f64 = 3.0;

/// Places alarms on the map (latitude/longitude, route chainage, σ) and corrects the ones
/// already published as the placement improves: from the fixes ([`PlacementFilter`]) and
/// from welds and joints of the map's asset register that the detector sees.
#[derive(Debug, Clone)]
pub struct AlarmPlacer {
    route: Option<Route>,
    gnss_sigma_m: f64,
    /// From the fixes alone.
    gnss: Option<Placement>,
    /// From the fixes and the landmarks: what alarms are placed with.
    placement: Option<Placement>,
    /// The start each landmark sighting gives.
    sightings: Vec<f64>,
    /// Published alarms (their latest revision) and the run-chainage σ each came with.
    placed: std::collections::VecDeque<(Alarm, f64)>,
}

impl AlarmPlacer {
    /// Places on `route` when there is one; without, positions stay the GNSS fixes' and σ
    /// is the receiver's `gnss_sigma_m`.
    pub fn new(route: Option<Route>, gnss_sigma_m: f64) -> AlarmPlacer {
        AlarmPlacer {
            route,
            gnss_sigma_m,
            gnss: None,
            placement: None,
            sightings: Vec::new(),
            placed: Default::default(),
        }
    }

    /// Landmark sightings matched so far.
    pub fn landmark_sightings(&self) -> usize {
        self.sightings.len()
    }

    /// Sets a new alarm's position from the placement so far (its `position_sigma_m` in is
    /// the run chainage's σ) and keeps it for correction. A weld or joint seen at a listed
    /// one may improve the placement: the revisions of earlier alarms that follow are
    /// returned.
    pub fn place(&mut self, a: &mut Alarm) -> Vec<Alarm> {
        let run_sigma_m = a.position_sigma_m;
        let revised = if self.sight_landmark(a) {
            self.replace()
        } else {
            Vec::new()
        };
        self.apply(a, run_sigma_m);
        if self.route.is_some() {
            if self.placed.len() >= KEEP_ALARMS {
                self.placed.pop_front();
            }
            self.placed.push_back((a.clone(), run_sigma_m));
        }
        revised
    }

    /// A better placement from the fixes: the revisions of the alarms it moves (or makes
    /// surer) enough to matter, each with its revision number raised.
    pub fn update(&mut self, gnss: Placement) -> Vec<Alarm> {
        if self
            .gnss
            .is_some_and(|g| g.start.reverse != gnss.start.reverse)
        {
            self.sightings.clear();
        }
        self.gnss = Some(gnss);
        self.replace()
    }

    /// Whether `a` is a weld or joint at one the map lists (then its start is kept).
    fn sight_landmark(&mut self, a: &Alarm) -> bool {
        let (Some(route), Some(g)) = (&self.route, &self.gnss) else {
            return false;
        };
        if g.sigma_m == 0.0 || !LANDMARK_CLASSES.contains(&a.tss) {
            return false;
        }
        let route_m = g.start.route_m(a.chainage_m);
        let gate_m = LANDMARK_GATE_SIGMA * g.sigma_m + 1.0;
        let nearest = route
            .landmarks()
            .iter()
            .filter(|l| matches!(l.kind, LandmarkKind::Weld | LandmarkKind::Joint))
            .map(|l| l.route_chainage_m)
            .min_by(|x, y| (x - route_m).abs().total_cmp(&(y - route_m).abs()));
        match nearest {
            Some(l) if (l - route_m).abs() <= gate_m => {
                self.sightings.push(if g.start.reverse {
                    l + a.chainage_m
                } else {
                    l - a.chainage_m
                });
                true
            }
            _ => false,
        }
    }

    /// The placement from the fixes and the largest group of agreeing landmark sightings
    /// (two at least, consistent with the fixes), weighted by their variances.
    fn combined(&self) -> Option<Placement> {
        let g = self.gnss?;
        if g.sigma_m == 0.0 {
            return Some(g);
        }
        let best = self
            .sightings
            .iter()
            .map(|&s| {
                let group: Vec<f64> = self
                    .sightings
                    .iter()
                    .copied()
                    .filter(|t| (t - s).abs() <= LANDMARK_AGREE_M)
                    .collect();
                let mean = group.iter().sum::<f64>() / group.len() as f64;
                (group.len(), -(mean - g.start.start_m).abs(), mean)
            })
            .max_by(|a, b| (a.0, a.1).partial_cmp(&(b.0, b.1)).expect("finite"));
        let Some((n, _, mean)) = best else {
            return Some(g);
        };
        let consistent = (mean - g.start.start_m).abs() <= LANDMARK_GATE_SIGMA * g.sigma_m + 1.0;
        if n < 2 || !consistent {
            return Some(g);
        }
        let (wg, wl) = (g.sigma_m.powi(-2), n as f64 / LANDMARK_SIGMA_M.powi(2));
        Some(Placement {
            start: RunStart {
                start_m: (wg * g.start.start_m + wl * mean) / (wg + wl),
                reverse: g.start.reverse,
            },
            sigma_m: (wg + wl).sqrt().recip(),
        })
    }

    fn apply(&self, a: &mut Alarm, run_sigma_m: f64) {
        match (&self.route, &self.placement) {
            (Some(route), Some(p)) => {
                let route_m = p.start.route_m(a.chainage_m);
                let at = route.position(route_m);
                a.lat = at.lat;
                a.lon = at.lon;
                a.route_chainage_m = Some(route_m);
                a.route_rail = Some(if p.start.reverse {
                    a.rail.other()
                } else {
                    a.rail
                });
                a.position_sigma_m = p.sigma_m.hypot(run_sigma_m);
            }
            // Not placed on the map (yet): the fixes' position, their error.
            _ => a.position_sigma_m = self.gnss_sigma_m.hypot(run_sigma_m),
        }
    }

    /// Places every kept alarm again with the current placement; the ones that changed
    /// enough to matter, as revisions.
    fn replace(&mut self) -> Vec<Alarm> {
        self.placement = self.combined();
        let mut out = Vec::new();
        for i in 0..self.placed.len() {
            let (old, run_sigma_m) = &self.placed[i];
            let mut a = old.clone();
            self.apply(&mut a, *run_sigma_m);
            let moved = match (old.route_chainage_m, a.route_chainage_m) {
                (Some(o), Some(n)) => (n - o).abs(),
                _ => f64::INFINITY,
            };
            let revise = moved > (REVISE_MOVED_SIGMA * a.position_sigma_m).max(REVISE_MOVED_MIN_M)
                || a.position_sigma_m < REVISE_SIGMA_RATIO * old.position_sigma_m;
            if revise {
                a.revision = old.revision + 1;
                self.placed[i].0 = a.clone();
                out.push(a);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A Gauss–Markov error sequence (σ, τ) sampled every `dt_s`, from a seed.
    fn gauss_markov(n: usize, dt_s: f64, sigma: f64, tau_s: f64, seed: u64) -> Vec<f64> {
        let mut lcg = seed;
        let mut normal = move || {
            // Sum of 12 uniforms − 6: unit variance, near enough to normal for a test.
            (0..12)
                .map(|_| {
                    lcg = lcg
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    (lcg >> 11) as f64 / (1u64 << 53) as f64
                })
                .sum::<f64>()
                - 6.0
        };
        let a = (-dt_s / tau_s).exp();
        let mut b = sigma * normal();
        (0..n)
            .map(|_| {
                b = a * b + sigma * (1.0 - a * a).sqrt() * normal();
                b
            })
            .collect()
    }

    #[test]
    fn the_start_and_direction_come_from_the_fixes_and_the_error_shrinks() {
        for (start_m, reverse) in [(300.0, false), (8000.0, true)] {
            let truth = RunStart { start_m, reverse };
            let mut f = PlacementFilter::new(GnssErrorModel::default());
            // 15 m/s, a fix every 0.1 s, 10 minutes.
            let err = gauss_markov(6000, 0.1, 2.5, 20.0, 7 + start_m as u64);
            let mut sigma_at = Vec::new();
            for (i, e) in err.iter().enumerate() {
                let t = i as f64 * 0.1;
                let run_m = 15.0 * t;
                f.add(t, run_m, truth.route_m(run_m) + e);
                if run_m < DIRECTION_AFTER_M {
                    assert_eq!(f.placement(), None, "no direction before 50 m");
                }
                if i % 1000 == 999 {
                    sigma_at.push(f.placement().unwrap().sigma_m);
                }
            }
            let p = f.placement().unwrap();
            assert_eq!(p.start.reverse, reverse);
            // 600 s of a 20 s-correlated error: ~15 independent looks, σ ≈ 2.5/√15.
            assert!((0.45..0.85).contains(&p.sigma_m), "{p:?}");
            assert!((p.start.start_m - start_m).abs() < 3.0 * p.sigma_m, "{p:?}");
            assert!(
                sigma_at.windows(2).all(|w| w[1] < w[0]),
                "σ shrinks as the run goes on: {sigma_at:?}"
            );
        }
    }

    #[test]
    fn its_sigma_is_the_error_it_has() {
        // Over many runs, the start error lies within 2σ about 95% of the time (a filter
        // that took the fixes as independent would claim ~0.03 m and miss nearly always).
        let (mut within, runs) = (0, 200);
        for seed in 0..runs {
            let mut f = PlacementFilter::new(GnssErrorModel::default());
            let err = gauss_markov(1200, 0.1, 2.5, 20.0, 1000 + seed);
            for (i, e) in err.iter().enumerate() {
                let run_m = 12.0 * i as f64 * 0.1;
                f.add(i as f64 * 0.1, run_m, 500.0 + run_m + e);
            }
            let p = f.placement().unwrap();
            within += u32::from((p.start.start_m - 500.0).abs() <= 2.0 * p.sigma_m);
        }
        let share = within as f64 / runs as f64;
        assert!((0.88..=0.99).contains(&share), "{share}");
    }

    #[test]
    fn a_fix_projected_onto_another_stretch_is_refused() {
        let mut f = PlacementFilter::new(GnssErrorModel::default());
        for i in 0..600 {
            let run_m = i as f64;
            // Every 100th fix lands 400 m along the route (a loop passing near itself).
            let jump = if i % 100 == 50 { 400.0 } else { 0.0 };
            f.add(i as f64 * 0.1, run_m, 1000.0 + run_m + jump);
        }
        let p = f.placement().unwrap();
        assert_eq!(f.refused, 6);
        assert!((p.start.start_m - 1000.0).abs() < 0.05, "{p:?}");
    }

    fn alarm(chainage_m: f64) -> Alarm {
        Alarm {
            id: format!("run:L:{chainage_m}"),
            time_utc: String::new(),
            time_s: 0.0,
            chainage_m,
            lat: f64::NAN,
            lon: f64::NAN,
            position_sigma_m: 0.1,
            route_chainage_m: None,
            route_rail: None,
            revision: 0,
            speed_mps: 10.0,
            rail: crate::alarm::Rail::Left,
            axles: vec![1, 2],
            tss: 2,
            class: String::new(),
            confidence: 0.9,
            probabilities: [0.0; 10],
            confirmations: 2,
            model: String::new(),
        }
    }

    #[test]
    fn alarms_are_placed_and_revised_only_when_it_matters() {
        let origin = crate::route::GeoPoint {
            lat: 31.2,
            lon: 121.4,
        };
        let route = Route::straight(origin, 90.0, 5000.0);
        let mut placer = AlarmPlacer::new(Some(route.clone()), 2.5);
        // Before any placement: the fixes' position and their σ.
        let mut early = alarm(20.0);
        assert!(placer.place(&mut early).is_empty());
        assert_eq!(early.route_chainage_m, None);
        assert!((early.position_sigma_m - 2.5f64.hypot(0.1)).abs() < 1e-9);
        let at = |start_m: f64, sigma_m: f64| Placement {
            start: RunStart {
                start_m,
                reverse: false,
            },
            sigma_m,
        };
        // The first placement revises it: it now lies on the map.
        let r = placer.update(at(1003.0, 2.0));
        assert_eq!(r.len(), 1);
        assert_eq!((r[0].id.as_str(), r[0].revision), (early.id.as_str(), 1));
        assert_eq!(r[0].route_chainage_m, Some(1023.0));
        let p = route.position(1023.0);
        assert!((r[0].lat - p.lat).abs() < 1e-12 && (r[0].lon - p.lon).abs() < 1e-12);
        let mut later = alarm(400.0);
        assert!(placer.place(&mut later).is_empty());
        assert_eq!(later.route_chainage_m, Some(1403.0));
        assert_eq!(later.revision, 0);
        // A small move at a similar σ changes nothing worth a revision.
        assert!(placer.update(at(1003.3, 1.9)).is_empty());
        // A σ that fell to under 0.7×, or a move of over half the σ, does.
        let r = placer.update(at(1003.3, 1.2));
        assert_eq!(r.len(), 2);
        assert_eq!(r.iter().map(|a| a.revision).collect::<Vec<_>>(), [2, 1]);
        let r = placer.update(at(1002.0, 1.2));
        assert_eq!(r.len(), 2);
        assert!((r[1].route_chainage_m.unwrap() - 1402.0).abs() < 1e-9);
        assert!((r[1].position_sigma_m - 1.2f64.hypot(0.1)).abs() < 1e-9);
    }

    #[test]
    fn without_a_map_the_sigma_is_the_receivers() {
        let mut placer = AlarmPlacer::new(None, 3.0);
        let mut a = alarm(100.0);
        assert!(placer.place(&mut a).is_empty());
        assert_eq!(a.route_chainage_m, None);
        assert!((a.position_sigma_m - 3.0f64.hypot(0.1)).abs() < 1e-9);
        assert!(placer
            .update(Placement {
                start: RunStart {
                    start_m: 0.0,
                    reverse: false
                },
                sigma_m: 0.5,
            })
            .is_empty());
    }

    #[test]
    fn welds_and_joints_at_listed_ones_place_the_run_once_two_agree() {
        use crate::route::Landmark;
        let origin = crate::route::GeoPoint {
            lat: 31.2,
            lon: 121.4,
        };
        let l = |kind, route_chainage_m| Landmark {
            kind,
            route_chainage_m,
        };
        // The run truly starts at 1000 m; the register lists the weld at 3100 m 4 m off.
        let route = Route::straight(origin, 90.0, 6000.0).with_landmarks(vec![
            l(LandmarkKind::Weld, 1500.0),
            l(LandmarkKind::Joint, 2300.0),
            l(LandmarkKind::Weld, 3104.0),
        ]);
        let mut placer = AlarmPlacer::new(Some(route), 2.5);
        let fixes = Placement {
            start: RunStart {
                start_m: 1001.5,
                reverse: false,
            },
            sigma_m: 1.0,
        };
        assert!(placer.update(fixes).is_empty());
        let classed = |at: f64, tss: u8| Alarm { tss, ..alarm(at) };
        // A squat beside the weld is no sighting of it.
        let mut squat = classed(499.0, 2);
        assert!(placer.place(&mut squat).is_empty());
        assert_eq!(placer.landmark_sightings(), 0);
        // One weld seen: not trusted alone.
        let mut weld = classed(500.0, 6);
        assert!(placer.place(&mut weld).is_empty());
        assert_eq!(weld.route_chainage_m, Some(1501.5));
        // A joint agreeing with it: the run is placed to decimetres, earlier alarms revised.
        let mut joint = classed(1300.0, 4);
        let revised = placer.place(&mut joint);
        assert_eq!(revised.len(), 2, "{revised:?}");
        let expect = (1001.5 + 32.0 * 1000.0) / 33.0;
        assert!((joint.route_chainage_m.unwrap() - (expect + 1300.0)).abs() < 1e-9);
        assert!((joint.position_sigma_m - (33f64.sqrt().recip()).hypot(0.1)).abs() < 1e-9);
        assert!(revised
            .iter()
            .all(|a| (a.route_chainage_m.unwrap() - a.chainage_m - expect).abs() < 1e-9));
        // The misplaced weld agrees with neither: nothing moves.
        let mut off = classed(2100.0, 6);
        assert!(placer.place(&mut off).is_empty());
        assert_eq!(placer.landmark_sightings(), 3);
        assert!((off.route_chainage_m.unwrap() - (expect + 2100.0)).abs() < 1e-9);
    }
}
