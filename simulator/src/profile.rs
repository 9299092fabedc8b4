//! Rail top profiles: random irregularity, defect shapes, and the wheel-curvature filter.
//!
//! A profile is generated lazily on a 0.5 mm grid, ahead of the leading wheel, into a ring
//! buffer long enough for the trailing wheel: memory is independent of run length.
//! Heights are positive UP (a dip is negative).

use crate::scenario::{DefectSpec, IrregularityClass, JointShape};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::f64::consts::PI;

/// Grid step of generated profiles.
pub const PROFILE_STEP_M: f64 = 0.0005;

/// Parameters of the German vertical track irregularity spectrum
/// S(Ω) = A·Ωc² / ((Ω² + Ωr²)(Ω² + Ωc²)), one-sided in Ω (rad/m), m²/(rad/m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GermanSpectrum {
    /// Roughness constant A (m·rad).
    pub a_m_rad: f64,
    /// Cut-off wavenumber Ωc (rad/m).
    pub omega_c: f64,
    /// Cut-off wavenumber Ωr (rad/m).
    pub omega_r: f64,
}

impl GermanSpectrum {
    /// The spectrum's one-sided density at wavenumber `omega` (rad/m).
    pub fn density(&self, omega: f64) -> f64 {
        let (c2, r2, o2) = (self.omega_c.powi(2), self.omega_r.powi(2), omega * omega);
        self.a_m_rad * c2 / ((o2 + r2) * (o2 + c2))
    }
}

/// Low-interference German spectrum (A = 4.032e-7 m·rad).
pub const GERMAN_LOW: GermanSpectrum = GermanSpectrum {
    a_m_rad: 4.032e-7,
    omega_c: 0.8246,
    omega_r: 0.0206,
};
/// High-interference German spectrum (A = 1.080e-6 m·rad).
pub const GERMAN_HIGH: GermanSpectrum = GermanSpectrum {
    a_m_rad: 1.080e-6,
    omega_c: 0.8246,
    omega_r: 0.0206,
};

/// Short-wave rail roughness: one-sided S(Ω) = A_r / (Ω² + Ωb²), set by its RMS.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Roughness {
    /// RMS height.
    pub rms_m: f64,
    /// Corner wavenumber Ωb (rad/m); a 1 m wavelength.
    pub omega_b: f64,
}

impl Roughness {
    /// One-sided density.
    pub fn density(&self, omega: f64) -> f64 {
        let a = 2.0 * self.omega_b * self.rms_m.powi(2) / PI;
        a / (omega * omega + self.omega_b.powi(2))
    }
}

/// The random parts of an irregularity class.
pub fn class_spectra(class: IrregularityClass) -> Option<(GermanSpectrum, Roughness)> {
    let rough = |um: f64| Roughness {
        rms_m: um * 1e-6,
        omega_b: 2.0 * PI,
    };
    match class {
        IrregularityClass::None => None,
        IrregularityClass::Good => Some((GERMAN_LOW, rough(5.0))),
        IrregularityClass::Fair => Some((GERMAN_HIGH, rough(10.0))),
        IrregularityClass::Poor => Some((
            GermanSpectrum {
                a_m_rad: 2.0 * GERMAN_HIGH.a_m_rad,
                ..GERMAN_HIGH
            },
            rough(20.0),
        )),
    }
}

/// Streaming generator of a random profile with a German spectrum plus roughness.
///
/// Both are white noise through rational shaping filters, integrated in space by
/// Euler–Maruyama with the 0.5 mm step (error O(Ω·Δx) < 1e-3 for every wavelength kept).
#[derive(Debug, Clone)]
pub struct RandomIrregularity {
    g: GermanSpectrum,
    r: Roughness,
    x1: f64,
    x2: f64,
    y: f64,
    gain_g: f64,
    gain_r: f64,
    rng: ChaCha8Rng,
}

impl RandomIrregularity {
    /// A generator seeded by `seed`. The state starts from its stationary distribution
    /// approximately by discarding a run-in of 400 m (done lazily by the caller's offset).
    pub fn new(g: GermanSpectrum, r: Roughness, seed: u64) -> Self {
        // One-sided S1 = |H|²/π for unit-intensity white noise, so |H|² = π·S1.
        let gain_g = (PI * g.a_m_rad).sqrt() * g.omega_c;
        let gain_r = (PI * 2.0 * r.omega_b * r.rms_m.powi(2) / PI).sqrt();
        let mut s = RandomIrregularity {
            g,
            r,
            x1: 0.0,
            x2: 0.0,
            y: 0.0,
            gain_g,
            gain_r,
            rng: ChaCha8Rng::seed_from_u64(seed),
        };
        // Reach the stationary state: the slowest pole is Ωr (48 m), so run 300 m at 5 cm.
        for _ in 0..6000 {
            s.advance(0.05);
        }
        s
    }

    fn advance(&mut self, dx: f64) -> f64 {
        let sq = dx.sqrt();
        let n1: f64 = StandardNormal.sample(&mut self.rng);
        let n2: f64 = StandardNormal.sample(&mut self.rng);
        // H_g(p) = gain/((p+Ωc)(p+Ωr)): x1' = −Ωc·x1 + gain·n, x2' = −Ωr·x2 + x1.
        let x1 = self.x1 + dx * (-self.g.omega_c * self.x1) + self.gain_g * sq * n1;
        self.x2 += dx * (-self.g.omega_r * self.x2 + self.x1);
        self.x1 = x1;
        self.y += dx * (-self.r.omega_b * self.y) + self.gain_r * sq * n2;
        self.x2 + self.y
    }

    /// The next profile height, one grid step further.
    pub fn next_height(&mut self) -> f64 {
        self.advance(PROFILE_STEP_M)
    }
}

/// The random part of a rail's profile as a run meets it: generated in the track's direction
/// as it goes, or — for a run the other way — all of it generated first (4 bytes a grid point:
/// 8 MB a kilometre) and read from the far end back, so both directions cross the same rail.
#[derive(Debug)]
pub enum Irregularity {
    /// In the track's direction.
    Forward(Box<RandomIrregularity>),
    /// Against it: the heights of grid points 0..=n in the track's direction, read from n down.
    Backward {
        /// The heights in the track's direction.
        heights: Vec<f32>,
        /// The next one to give.
        next: usize,
    },
}

impl Irregularity {
    /// `gen`'s first `n + 1` heights, to be given last to first (past the first, the first
    /// is held: a run the other way ends beyond where the track's run began).
    pub fn backward(mut gen: RandomIrregularity, n: usize) -> Irregularity {
        let heights = (0..=n).map(|_| gen.next_height() as f32).collect();
        Irregularity::Backward { heights, next: n }
    }

    /// The next height the run meets, one grid step further.
    pub fn next_height(&mut self) -> f64 {
        match self {
            Irregularity::Forward(g) => g.next_height(),
            Irregularity::Backward { heights, next } => {
                let h = heights[*next];
                *next = next.saturating_sub(1);
                f64::from(h)
            }
        }
    }
}

/// Height of a geometric defect at distance `u_m` from its centre (0 outside it).
pub fn defect_height_m(d: &DefectSpec, u_m: f64) -> f64 {
    match *d {
        DefectSpec::Squat {
            length_mm,
            depth_mm,
            ..
        } => squat(u_m, length_mm * 1e-3, depth_mm * 1e-3),
        DefectSpec::Corrugation {
            extent_m,
            wavelength_mm,
            depth_mm,
            ..
        } => {
            let (lam, half) = (wavelength_mm * 1e-3, extent_m / 2.0);
            if u_m.abs() > half {
                return 0.0;
            }
            let edge = half - u_m.abs();
            let taper = if edge < lam {
                0.5 * (1.0 - (PI * edge / lam).cos())
            } else {
                1.0
            };
            taper * depth_mm * 1e-3 / 2.0 * (2.0 * PI * (u_m + half) / lam).sin()
        }
        DefectSpec::Joint {
            length_mm,
            depth_mm,
            gap_mm,
            step_mm,
            shape,
            ..
        } => joint(
            u_m,
            length_mm * 1e-3,
            depth_mm * 1e-3,
            gap_mm * 1e-3,
            step_mm * 1e-3,
            shape,
        ),
        DefectSpec::JointSquat {
            length_mm,
            depth_mm,
            gap_mm,
            step_mm,
            squat_length_mm,
            squat_depth_mm,
            ..
        } => {
            // The squat forms on the running-on rail end, just past the gap.
            let sq_centre = 0.5 * (gap_mm + squat_length_mm) * 1e-3;
            joint(
                u_m,
                length_mm * 1e-3,
                depth_mm * 1e-3,
                gap_mm * 1e-3,
                step_mm * 1e-3,
                JointShape::Cosine,
            ) + squat(
                u_m - sq_centre,
                squat_length_mm * 1e-3,
                squat_depth_mm * 1e-3,
            )
        }
        DefectSpec::Weld {
            length_mm,
            height_mm,
            ..
        } => {
            let half = length_mm * 1e-3 / 2.0;
            if u_m.abs() > half {
                0.0
            } else {
                height_mm * 1e-3 / 2.0 * (1.0 + (PI * u_m / half).cos())
            }
        }
        DefectSpec::Fastener { .. } => 0.0,
    }
}

/// Extent of the profile change of a defect around its centre (for the generator's index).
pub fn defect_profile_half_extent_m(d: &DefectSpec) -> f64 {
    match *d {
        DefectSpec::Fastener { .. } => 0.0,
        DefectSpec::JointSquat {
            length_mm,
            gap_mm,
            squat_length_mm,
            ..
        } => (length_mm / 2.0).max(gap_mm + squat_length_mm) * 1e-3,
        _ => d.half_extent_m(0.6),
    }
}

/// S(x) = d/2·cos(2πx/L) − d/2 with x from the squat's start (0..L): deepest at the centre.
fn squat(u: f64, len: f64, depth: f64) -> f64 {
    if u.abs() > len / 2.0 {
        0.0
    } else {
        let x = u + len / 2.0;
        depth / 2.0 * (2.0 * PI * x / len).cos() - depth / 2.0
    }
}

/// Depth of the open gap: deep enough that only the wheel's curvature decides the drop.
const GAP_DEPTH_M: f64 = 0.01;

/// A dipped joint; `step` lifts the running-on rail end (u > 0) by `step` at the gap, fading
/// out over the dip's half length, so the profile stays continuous away from the gap.
fn joint(u: f64, len: f64, depth: f64, gap: f64, step: f64, shape: JointShape) -> f64 {
    let half = len / 2.0;
    let mut z = 0.0;
    if u.abs() <= half {
        z = match shape {
            JointShape::Cosine => -depth / 2.0 * (1.0 + (PI * u / half).cos()),
            JointShape::Vee => -depth * (1.0 - u.abs() / half),
        };
        if u > 0.0 {
            z += step * 0.5 * (1.0 + (PI * u / half).cos());
        }
    }
    if u.abs() < gap / 2.0 {
        z -= GAP_DEPTH_M;
    }
    z
}

/// The profile one wheel centre follows: the upper envelope of the rail profile seen by a
/// rigid circle of the wheel's radius, z_eff(x) = max_s [z(x+s) − s²/2R] (a wheel bridges
/// indentations shorter than its contact geometry allows it to fall into).
#[derive(Debug)]
pub struct RailProfile {
    defects: Vec<(f64, f64, f64, DefectSpec)>,
    next_defect: usize,
    active: Vec<usize>,
    random: Option<Irregularity>,
    /// Random part ramps in from 0 over [ramp_start, ramp_end] so the run starts at rest.
    ramp: (f64, f64),
    /// Raw heights from grid index `base` on.
    raw: Vec<f64>,
    /// Effective heights from grid index `base` on.
    eff: Vec<f64>,
    drop: Vec<f64>,
    /// Chainage of grid index 0.
    origin_m: f64,
    /// Grid index of `raw[0]` and `eff[0]`.
    base: i64,
    /// How many grid points behind the newest are kept.
    keep: usize,
    half: i64,
}

impl RailProfile {
    /// A profile starting at `origin_m`, keeping at least `history_m` behind the newest point.
    pub fn new(
        defects: Vec<DefectSpec>,
        random: Option<Irregularity>,
        wheel_radius_m: f64,
        origin_m: f64,
        history_m: f64,
        ramp: (f64, f64),
    ) -> RailProfile {
        let mut defects: Vec<(f64, f64, f64, DefectSpec)> = defects
            .into_iter()
            .filter(|d| !matches!(d, DefectSpec::Fastener { .. }))
            .map(|d| {
                let h = defect_profile_half_extent_m(&d);
                (d.at_m() - h, d.at_m() + h, d.at_m(), d)
            })
            .collect();
        defects.sort_by(|a, b| a.0.total_cmp(&b.0));
        // Bridging half-width: the circle drops 2.4 mm at ±45 mm, deeper than any short defect.
        let half = (0.045 / PROFILE_STEP_M).round() as i64;
        let drop = (-half..=half)
            .map(|j| (j as f64 * PROFILE_STEP_M).powi(2) / (2.0 * wheel_radius_m))
            .collect();
        let keep = ((history_m + 1.0) / PROFILE_STEP_M) as usize;
        RailProfile {
            defects,
            next_defect: 0,
            active: Vec::new(),
            random,
            ramp,
            raw: Vec::with_capacity(2 * keep),
            eff: Vec::with_capacity(2 * keep),
            drop,
            origin_m,
            base: 0,
            keep,
            half,
        }
    }

    fn gen_raw(&mut self) {
        let i = self.base + self.raw.len() as i64;
        let x = self.origin_m + i as f64 * PROFILE_STEP_M;
        let mut z = 0.0;
        if let Some(r) = self.random.as_mut() {
            let (a, b) = self.ramp;
            let w = ((x - a) / (b - a)).clamp(0.0, 1.0);
            z += r.next_height() * (0.5 - 0.5 * (PI * w).cos());
        }
        while self.next_defect < self.defects.len() && self.defects[self.next_defect].0 <= x {
            self.active.push(self.next_defect);
            self.next_defect += 1;
        }
        self.active.retain(|&k| self.defects[k].1 >= x);
        for &k in &self.active {
            let (_, _, c, ref d) = self.defects[k];
            z += defect_height_m(d, x - c);
        }
        self.raw.push(z);
    }

    fn ensure(&mut self, idx: i64) {
        while self.base + (self.eff.len() as i64) <= idx {
            let k = self.base + self.eff.len() as i64;
            while self.base + (self.raw.len() as i64) <= k + self.half {
                self.gen_raw();
            }
            let lo = (k - self.half).max(self.base);
            let r = &self.raw[(lo - self.base) as usize..=(k + self.half - self.base) as usize];
            let d = &self.drop[(lo - k + self.half) as usize..];
            // Four independent maxima so the loop pipelines.
            let mut m = [f64::NEG_INFINITY; 4];
            let mut rc = r.chunks_exact(4);
            let mut dc = d.chunks_exact(4);
            for (a, b) in (&mut rc).zip(&mut dc) {
                for l in 0..4 {
                    m[l] = m[l].max(a[l] - b[l]);
                }
            }
            for (a, b) in rc.remainder().iter().zip(dc.remainder()) {
                m[0] = m[0].max(a - b);
            }
            self.eff.push(m[0].max(m[1]).max(m[2].max(m[3])));
            // Drop old history now and then (amortised O(1)).
            if self.eff.len() > 2 * self.keep {
                let cut = self.eff.len() - self.keep;
                self.eff.drain(..cut);
                self.raw.drain(..cut);
                self.base += cut as i64;
            }
        }
    }

    /// Height the wheel centre follows at chainage `x_m` (linear between grid points).
    /// `x_m` must not move back by more than the history length.
    pub fn wheel_height_m(&mut self, x_m: f64) -> f64 {
        let s = ((x_m - self.origin_m) / PROFILE_STEP_M).max(0.0);
        let i = s.floor() as i64;
        self.ensure(i + 1);
        assert!(i >= self.base, "profile history exceeded at {x_m} m");
        let t = s - i as f64;
        let a = self.eff[(i - self.base) as usize];
        let b = self.eff[(i + 1 - self.base) as usize];
        a + t * (b - a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::RailSide;

    #[test]
    fn squat_has_the_study_shape() {
        // Deepest (−d) at the centre, zero and flat at both ends.
        let d = DefectSpec::Squat {
            at_m: 0.0,
            rail: RailSide::Left,
            length_mm: 30.0,
            depth_mm: 0.3,
        };
        assert!((defect_height_m(&d, 0.0) + 0.3e-3).abs() < 1e-12);
        assert!(defect_height_m(&d, 0.015).abs() < 1e-12);
        assert!(defect_height_m(&d, -0.015).abs() < 1e-12);
        assert!((defect_height_m(&d, 0.0075) + 0.15e-3).abs() < 1e-12);
        assert_eq!(defect_height_m(&d, 0.02), 0.0);
    }

    #[test]
    fn weld_crest_and_joint_dip() {
        let w = DefectSpec::Weld {
            at_m: 0.0,
            rail: RailSide::Left,
            length_mm: 500.0,
            height_mm: 1.5,
        };
        assert!((defect_height_m(&w, 0.0) - 1.5e-3).abs() < 1e-12);
        assert!(defect_height_m(&w, 0.25).abs() < 1e-12);
        let j = DefectSpec::Joint {
            at_m: 0.0,
            rail: RailSide::Left,
            length_mm: 400.0,
            depth_mm: 2.0,
            gap_mm: 0.0,
            step_mm: 0.0,
            shape: JointShape::Cosine,
        };
        assert!((defect_height_m(&j, 0.0) + 2e-3).abs() < 1e-12);
        assert!(defect_height_m(&j, 0.2).abs() < 1e-12);
        // A 0.5 mm step: the running-on end starts 0.5 mm higher and meets the rail at L.
        let stepped = DefectSpec::Joint {
            at_m: 0.0,
            rail: RailSide::Left,
            length_mm: 400.0,
            depth_mm: 2.0,
            gap_mm: 0.0,
            step_mm: 0.5,
            shape: JointShape::Cosine,
        };
        assert!((defect_height_m(&stepped, -1e-6) + 2e-3).abs() < 1e-9);
        assert!((defect_height_m(&stepped, 1e-6) + 1.5e-3).abs() < 1e-9);
        assert!(defect_height_m(&stepped, 0.2).abs() < 1e-12);
    }

    #[test]
    fn wheel_bridges_a_short_squat() {
        // A 15 mm squat 0.3 mm deep: a 0.42 m wheel can drop only ~ (7.5 mm)²/(2R) = 0.067 mm.
        let d = DefectSpec::Squat {
            at_m: 1.0,
            rail: RailSide::Left,
            length_mm: 15.0,
            depth_mm: 0.3,
        };
        let mut p = RailProfile::new(vec![d], None, 0.42, 0.0, 2.0, (0.0, 1.0));
        let mut lowest = 0.0_f64;
        let mut x = 0.9;
        while x < 1.1 {
            lowest = lowest.min(p.wheel_height_m(x));
            x += 1e-4;
        }
        assert!(lowest < -0.03e-3 && lowest > -0.1e-3, "{lowest}");
        // A long dip is followed fully.
        let j = DefectSpec::Weld {
            at_m: 3.0,
            rail: RailSide::Left,
            length_mm: 600.0,
            height_mm: -1.0,
        };
        let mut p = RailProfile::new(vec![j], None, 0.42, 0.0, 2.0, (0.0, 1.0));
        assert!((p.wheel_height_m(3.0) + 1.0e-3).abs() < 2e-5);
    }

    #[test]
    fn a_run_the_other_way_meets_the_same_rail_from_its_far_end() {
        let (g, r) = class_spectra(IrregularityClass::Poor).expect("poor track is irregular");
        let (length_m, origin_m) = (20.0, -5.0);
        let n = ((length_m - 2.0 * origin_m) / PROFILE_STEP_M).round() as usize;
        let heights = |random: Irregularity| {
            let mut p = RailProfile::new(vec![], Some(random), 0.42, origin_m, 2.0, (-9.0, -8.0));
            (0..=2000)
                .map(|k| p.wheel_height_m(k as f64 * 0.01))
                .collect::<Vec<f64>>()
        };
        let fwd = heights(Irregularity::Forward(Box::new(RandomIrregularity::new(
            g, r, 11,
        ))));
        let back = heights(Irregularity::backward(RandomIrregularity::new(g, r, 11), n));
        // At run chainage x the run the other way is at track chainage 20 m − x.
        for k in 0..=2000 {
            let (f, b) = (fwd[k], back[2000 - k]);
            assert!((f - b).abs() < 1e-9 + 1e-6 * f.abs(), "{k}: {f} {b}");
        }
        assert!(fwd.iter().any(|h| h.abs() > 1e-4), "an irregular rail");
    }

    #[test]
    fn random_profile_has_the_german_spectrum() {
        // Welch estimate: 40 Hann segments of 80 m, each figure averaged over 7 neighbouring bins,
        // compared with the formula at wavelengths 1..20 m.
        let (g, _) = class_spectra(IrregularityClass::Fair).unwrap();
        let r = Roughness {
            rms_m: 0.0,
            omega_b: 2.0 * PI,
        };
        let mut gen = RandomIrregularity::new(g, r, 3);
        let step = 0.01; // sample every 20 grid points
        let seg = 8000;
        let n_seg = 40;
        let centres = [20.0, 10.0, 5.0, 2.0, 1.0].map(|l: f64| 2.0 * PI / l);
        let bin = 2.0 * PI / (seg as f64 * step);
        let offsets = [-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0].map(|j: f64| j * bin);
        let mut acc = [0.0; 5];
        for _ in 0..n_seg {
            let xs: Vec<f64> = (0..seg)
                .map(|_| {
                    let mut v = 0.0;
                    for _ in 0..20 {
                        v = gen.next_height();
                    }
                    v
                })
                .collect();
            let mean = xs.iter().sum::<f64>() / seg as f64;
            let wsum: f64 = (0..seg)
                .map(|i| (0.5 - 0.5 * (2.0 * PI * i as f64 / seg as f64).cos()).powi(2))
                .sum();
            let xw: Vec<f64> = xs
                .iter()
                .enumerate()
                .map(|(i, v)| (v - mean) * (0.5 - 0.5 * (2.0 * PI * i as f64 / seg as f64).cos()))
                .collect();
            for (k, &om) in centres.iter().enumerate() {
                for o in offsets {
                    let (re, im) = crate::spectral::dft_at(&xw, 1.0 / step, (om + o) / (2.0 * PI));
                    // One-sided PSD estimate in m²/(rad/m).
                    acc[k] += (re * re + im * im) * step / (PI * wsum) / offsets.len() as f64;
                }
            }
        }
        for (k, &om) in centres.iter().enumerate() {
            let est = acc[k] / n_seg as f64;
            let want =
                offsets.iter().map(|o| g.density(om + o)).sum::<f64>() / offsets.len() as f64;
            assert!((est / want - 1.0).abs() < 0.25, "Ω={om}: {est} vs {want}");
        }
    }
}
