//! Placement: where the run lies on the track map, from every GNSS fix of the run.
//!
//! The route chainage of the run's chainage `c` is `s + c` (or `s − c` running towards
//! decreasing route chainage): one unknown, the start `s`. Each fix projected onto the map
//! measures `s` plus the receiver's along-track error. That error is not white — a receiver's
//! error wanders with multipath and the atmosphere — and is modelled as first-order
//! Gauss–Markov (σ, correlation time τ: [`GnssErrorModel`]) plus a small white part. A
//! two-state Kalman filter (`s`, the receiver's error `b`) estimates `s`: correlated fixes
//! are not counted as independent, so its σ is the error it really has. As `s` is constant,
//! the estimate after the latest fix is also the smoothed estimate for every earlier moment:
//! an alarm placed early is placed again, better, later (the detector's geo-tagging, which
//! also places the run on the welds and joints of the map's asset register that it sees).

use crate::route::RunStart;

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

    /// The error model it assumes.
    pub fn model(&self) -> GnssErrorModel {
        self.model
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
}
