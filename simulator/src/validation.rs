//! Physics checks, each against a reference this code did not produce: hand calculations,
//! analytic solutions, a published empirical formula, and the study's reported signatures.
//!
//! Every check returns its figure, the reference and the tolerance; `axlewatch-sim validate`
//! prints them and the test suite asserts them.

use crate::rail::{Fastener, RailParams, RailSegment};
use crate::scenario::Scenario;
use crate::sensor::{filtfilt, Biquad};
use crate::sim::{SimOptions, Simulation};
use crate::spectral::dft_at;
use crate::vehicle::VehicleParams;
use serde::Serialize;
use std::f64::consts::PI;

/// The outcome of one check.
#[derive(Debug, Clone, Serialize)]
pub struct Check {
    /// Short identifier.
    pub name: String,
    /// What was measured, in words.
    pub what: String,
    /// The simulated figure.
    pub value: f64,
    /// The reference figure (or bound).
    pub reference: f64,
    /// Unit of both.
    pub unit: String,
    /// The tolerance, in words.
    pub tolerance: String,
    /// Where the reference comes from.
    pub source: String,
    /// Whether the figure is within tolerance.
    pub pass: bool,
    /// Whether `pass` counts for the verdict. Figures reported beside the graded checks for
    /// comparison with the study (the dominant frequencies) are not graded.
    pub graded: bool,
}

impl Check {
    /// The same figure, reported for comparison but not counted in the verdict.
    fn ungraded(self) -> Check {
        Check {
            graded: false,
            ..self
        }
    }
}

fn rel_check(
    name: &str,
    what: &str,
    value: f64,
    reference: f64,
    unit: &str,
    tol: f64,
    source: &str,
) -> Check {
    Check {
        name: name.into(),
        what: what.into(),
        value,
        reference,
        unit: unit.into(),
        tolerance: format!("±{:.0}%", tol * 100.0),
        source: source.into(),
        pass: ((value - reference) / reference).abs() <= tol,
        graded: true,
    }
}

fn range_check(
    name: &str,
    what: &str,
    value: f64,
    lo: f64,
    hi: f64,
    unit: &str,
    source: &str,
) -> Check {
    Check {
        name: name.into(),
        what: what.into(),
        value,
        reference: 0.5 * (lo + hi),
        unit: unit.into(),
        tolerance: format!("within [{lo}, {hi}]"),
        source: source.into(),
        pass: (lo..=hi).contains(&value),
        graded: true,
    }
}

/// A defect "excites" a band when it at least doubles the band's energy over healthy track,
/// i.e. adds at least as much as the healthy track's own: fixed for every band-ratio check
/// before any was measured, none tuned per defect.
pub const EXCITES_RATIO: f64 = 2.0;

/// Band-energy ratio check: energy of the defect run in [lo, hi] Hz over that of the healthy
/// run (same stretch, same random profile) must be at least [`EXCITES_RATIO`].
pub fn band_ratio_check(
    name: &str,
    what: &str,
    defect: &[f64],
    healthy: &[f64],
    fs_hz: f64,
    (lo_hz, hi_hz): (f64, f64),
    source: &str,
) -> Check {
    let n = defect.len().min(healthy.len());
    let value =
        band_sum(&defect[..n], fs_hz, lo_hz, hi_hz) / band_sum(&healthy[..n], fs_hz, lo_hz, hi_hz);
    excites_check(
        name,
        &format!("{what}: energy {lo_hz:.0}–{hi_hz:.0} Hz / healthy track's"),
        value,
        source,
    )
}

/// A band-energy ratio graded against [`EXCITES_RATIO`].
fn excites_check(name: &str, what: &str, ratio: f64, source: &str) -> Check {
    Check {
        name: name.into(),
        what: what.into(),
        value: ratio,
        reference: EXCITES_RATIO,
        unit: "×".into(),
        tolerance: format!("≥ {EXCITES_RATIO}"),
        source: source.into(),
        pass: ratio >= EXCITES_RATIO,
        graded: true,
    }
}

/// Internal step used by the stand-alone rail checks (the simulator's default rate).
const DT_S: f64 = 1.0 / 61_440.0;

/// The random profile's seed in [`check_scenario`].
pub const CHECK_SEED: u64 = 11;

/// A scenario for the checks: straight smooth track, constant speed, no noise.
pub fn check_scenario(
    length_m: f64,
    speed_mps: f64,
    irregularity: &str,
    defects: &str,
) -> Scenario {
    let text = format!(
        "seed = {CHECK_SEED}\nspeed_jitter = 0.0\n[vehicle]\npreset = \"metro-b\"\npayload = \"aw2\"\n\
         [track]\nlength_m = {length_m}\nirregularity = \"{irregularity}\"\n\
         [sensor]\nnoise_rms_mps2 = 0.0\n[[speed]]\nat_m = 0.0\nmps = {speed_mps}\n{defects}"
    );
    Scenario::from_toml_str(&text, "<validation>").expect("validation scenario is valid")
}

// ---------------------------------------------------------------- static

/// Rail deflection under a static point load vs the continuously supported (Winkler) beam
/// hand calculation w = Pβ/(2s), β = (s/4EI)^¼, s = k_pad/spacing.
pub fn static_deflection() -> Vec<Check> {
    let rail = RailParams::rail_60kg();
    let p = VehicleParams::metro_b(crate::scenario::Payload::Aw2).static_wheel_load_n();
    let s = Fastener::HEALTHY.stiffness_n_per_m / STATIC_BAY_M;
    let beta = (s / (4.0 * rail.ei())).powf(0.25);
    let hand = p * beta / (2.0 * s);
    // Fasteners sit at multiples of 0.6 m: 20.4 m is one, 20.1 m the middle of a bay.
    [("midspan", 20.1), ("above a fastener", 20.4)]
        .into_iter()
        .map(|(label, x)| {
            rel_check(
                &format!("static_deflection_{}", label.replace(' ', "_")),
                &format!("rail deflection under the static wheel load ({label})"),
                simulated_static_deflection_m(&[], x, p) * 1e3,
                hand * 1e3,
                "mm",
                0.10,
                "hand calculation, beam on continuous elastic foundation (Zimmermann/Winkler)",
            )
        })
        .collect()
}

/// Rail the static checks load: 68 bays of 0.6 m, fastener i at i·0.6 m, i = 0..=68.
const STATIC_RAIL_M: f64 = 40.8;
const STATIC_BAY_M: f64 = 0.6;

/// The simulator's static rail deflection at `x_m` under `load_n` there, on the static
/// checks' rail with the fasteners in `missing` removed.
fn simulated_static_deflection_m(missing: &[i64], x_m: f64, load_n: f64) -> f64 {
    let rail = RailParams::rail_60kg();
    let fasteners = |i: i64| {
        if missing.contains(&i) {
            Fastener {
                stiffness_n_per_m: 0.0,
                damping_ns_per_m: 0.0,
            }
        } else {
            Fastener::HEALTHY
        }
    };
    let mut seg = RailSegment::new(&rail, &fasteners, STATIC_BAY_M, 0.0, STATIC_RAIL_M, DT_S);
    seg.relax_static(&[(x_m, load_n)], 20_000);
    seg.deflection_at(x_m)
}

/// Exact static deflection under a point load of a free-ended Timoshenko beam on discrete
/// springs (`supports`: position and stiffness), by the direct stiffness method: the
/// two-node Timoshenko element (Przemieniecki, *Theory of Matrix Structural Analysis*, 1968)
/// is exact for loads at its nodes, so nodes at the supports and the load make the solution
/// exact. Independent of the simulator's finite differences and dynamic relaxation.
pub fn discrete_support_deflection_m(
    rail: &RailParams,
    supports: &[(f64, f64)],
    (load_x_m, load_n): (f64, f64),
) -> f64 {
    let mut xs: Vec<f64> = supports.iter().map(|s| s.0).collect();
    xs.push(load_x_m);
    xs.sort_by(f64::total_cmp);
    xs.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    let node = |x: f64| {
        xs.iter()
            .position(|v| (v - x).abs() < 1e-9)
            .expect("every support and the load is a node")
    };
    let dof = 2 * xs.len();
    let mut k = vec![vec![0.0; dof]; dof];
    let (ei, kga) = (rail.ei(), rail.kga());
    for e in 0..xs.len() - 1 {
        let l = xs[e + 1] - xs[e];
        let phi = 12.0 * ei / (kga * l * l);
        let c = ei / (l * l * l * (1.0 + phi));
        let ke = [
            [12.0, 6.0 * l, -12.0, 6.0 * l],
            [6.0 * l, (4.0 + phi) * l * l, -6.0 * l, (2.0 - phi) * l * l],
            [-12.0, -6.0 * l, 12.0, -6.0 * l],
            [6.0 * l, (2.0 - phi) * l * l, -6.0 * l, (4.0 + phi) * l * l],
        ];
        for (a, row) in ke.iter().enumerate() {
            for (b, v) in row.iter().enumerate() {
                k[2 * e + a][2 * e + b] += c * v;
            }
        }
    }
    for &(x, stiffness) in supports {
        let i = node(x);
        k[2 * i][2 * i] += stiffness;
    }
    let mut f = vec![0.0; dof];
    let loaded = 2 * node(load_x_m);
    f[loaded] = load_n;
    // Gaussian elimination with partial pivoting: a few hundred unknowns at most.
    for c in 0..dof {
        let p = (c..dof)
            .max_by(|a, b| k[*a][c].abs().total_cmp(&k[*b][c].abs()))
            .expect("non-empty");
        k.swap(c, p);
        f.swap(c, p);
        for r in c + 1..dof {
            let m = k[r][c] / k[c][c];
            if m != 0.0 {
                for j in c..dof {
                    k[r][j] -= m * k[c][j];
                }
                f[r] -= m * f[c];
            }
        }
    }
    let mut u = vec![0.0; dof];
    for r in (0..dof).rev() {
        let s: f64 = (r + 1..dof).map(|j| k[r][j] * u[j]).sum();
        u[r] = (f[r] - s) / k[r][r];
    }
    u[loaded]
}

/// The fastener defect's mechanics: static rail deflection on healthy track and over one, two
/// and three missing fasteners vs the exact solution of a Timoshenko beam on discrete
/// springs ([`discrete_support_deflection_m`]). ±5%, as for the analytic pinned-pinned
/// frequency: the simulator's rail is finite differences with a node every 0.1 m.
pub fn missing_fastener_deflection() -> Vec<Check> {
    let rail = RailParams::rail_60kg();
    let p = VehicleParams::metro_b(crate::scenario::Payload::Aw2).static_wheel_load_n();
    let k = Fastener::HEALTHY.stiffness_n_per_m;
    let cases: [(&str, &str, &[i64], f64); 5] = [
        (
            "healthy_above",
            "healthy track, above a fastener",
            &[],
            20.4,
        ),
        ("healthy_midspan", "healthy track, midspan", &[], 20.7),
        ("one_missing", "one missing fastener, above it", &[34], 20.4),
        (
            "two_missing",
            "two missing fasteners, mid-gap",
            &[34, 35],
            20.7,
        ),
        (
            "three_missing",
            "three missing, above the middle one",
            &[33, 34, 35],
            20.4,
        ),
    ];
    cases
        .into_iter()
        .map(|(name, what, missing, x)| {
            let bays = (STATIC_RAIL_M / STATIC_BAY_M).round() as i64;
            let supports: Vec<(f64, f64)> = (0..=bays)
                .filter(|j| !missing.contains(j))
                .map(|j| (j as f64 * STATIC_BAY_M, k))
                .collect();
            rel_check(
                &format!("deflection_{name}"),
                &format!("static rail deflection under the wheel load, {what}"),
                simulated_static_deflection_m(missing, x, p) * 1e3,
                discrete_support_deflection_m(&rail, &supports, (x, p)) * 1e3,
                "mm",
                0.05,
                "exact Timoshenko beam on discrete springs (direct stiffness method)",
            )
        })
        .collect()
}

/// Mean wheel–rail force on smooth track vs the static wheel load from the masses.
pub fn static_wheel_load() -> Check {
    let sc = check_scenario(30.0, 5.0, "none", "");
    let mut sim = Simulation::new(&sc, &SimOptions::default());
    let (mut sum, mut n) = (0.0, 0);
    while !sim.finished() {
        sim.step();
        if sim.chainage_m() > 10.0 {
            sum += sim.contact_force_n(0, 0);
            n += 1;
        }
    }
    let veh = sim.vehicle();
    let hand = (veh.car_body_mass_kg / 8.0 + veh.bogie_mass_kg / 4.0 + veh.wheelset_mass_kg / 2.0)
        * 9.80665;
    rel_check(
        "static_wheel_load",
        "mean contact force, axle 1 left, smooth track at 5 m/s",
        sum / n as f64 / 1e3,
        hand / 1e3,
        "kN",
        0.01,
        "hand calculation (car body/8 + bogie/4 + wheelset/2)·g",
    )
}

// ---------------------------------------------------------------- receptance

/// Point receptance of a stationary 40.8 m rail at chainage `x_m`, from an impulse, at the
/// given frequencies. `damping_scale` scales the pad damping.
pub fn receptance(x_m: f64, damping_scale: f64, freqs_hz: &[f64]) -> Vec<(f64, f64)> {
    let rail = RailParams::rail_60kg();
    let fast = move |_: i64| Fastener {
        stiffness_n_per_m: Fastener::HEALTHY.stiffness_n_per_m,
        damping_ns_per_m: Fastener::HEALTHY.damping_ns_per_m * damping_scale,
    };
    let mut seg = RailSegment::new(&rail, &fast, 0.6, 0.0, 40.8, DT_S);
    let pulse_steps = 8; // 0.13 ms Hann pulse: flat spectrum to well beyond 2.5 kHz
    let n = (0.4 / DT_S) as usize;
    let mut force = vec![0.0; n];
    let mut defl = vec![0.0; n];
    for i in 0..n {
        let f = if i < pulse_steps {
            1e3 * (0.5 - 0.5 * (2.0 * PI * (i as f64 + 0.5) / pulse_steps as f64).cos())
        } else {
            0.0
        };
        force[i] = f;
        seg.add_force(x_m, f);
        seg.step();
        defl[i] = seg.deflection_at(x_m);
    }
    let fs = 1.0 / DT_S;
    freqs_hz
        .iter()
        .map(|&f| {
            let (wr, wi) = dft_at(&defl, fs, f);
            let (fr, fi) = dft_at(&force, fs, f);
            // The displacement after step i belongs to time i+1: undo that half-step phase.
            let ph = 2.0 * PI * f * DT_S;
            let (wr, wi) = (wr * ph.cos() - wi * ph.sin(), wr * ph.sin() + wi * ph.cos());
            let d = fr * fr + fi * fi;
            ((wr * fr + wi * fi) / d, (wi * fr - wr * fi) / d)
        })
        .collect()
}

fn peak_of(x_m: f64, damping_scale: f64, lo: f64, hi: f64, step: f64) -> f64 {
    let freqs: Vec<f64> = (0..=((hi - lo) / step) as usize)
        .map(|i| lo + i as f64 * step)
        .collect();
    let r = receptance(x_m, damping_scale, &freqs);
    let (mut best, mut fbest) = (0.0, lo);
    for (f, (re, im)) in freqs.iter().zip(r) {
        let m = re.hypot(im);
        if m > best {
            best = m;
            fbest = *f;
        }
    }
    fbest
}

/// Pinned-pinned and rail-on-pad resonances of the track model.
pub fn track_resonances() -> Vec<Check> {
    let rail = RailParams::rail_60kg();
    // Light pad damping (10%) so the resonance peaks are sharp enough to locate.
    let pp = peak_of(20.1, 0.1, 700.0, 1500.0, 2.0);
    let pp_analytic = rail.pinned_pinned_hz(0.6);
    let rp = peak_of(20.4, 0.1, 100.0, 500.0, 1.0);
    let rp_analytic =
        (Fastener::HEALTHY.stiffness_n_per_m / (rail.mass_per_m_kg * 0.6)).sqrt() / (2.0 * PI);
    vec![
        rel_check(
            "pinned_pinned_analytic",
            "midspan receptance peak (pinned-pinned resonance)",
            pp,
            pp_analytic,
            "Hz",
            0.05,
            "analytic first mode of a simply supported Timoshenko span of 0.6 m",
        ),
        rel_check(
            "pinned_pinned_published",
            "midspan receptance peak (pinned-pinned resonance)",
            pp,
            1050.0,
            "Hz",
            0.10,
            "1050 Hz vertical pinned-pinned in a metro track FE model (extrica 21354)",
        ),
        rel_check(
            "rail_on_pad",
            "receptance peak above a fastener (rail bouncing on the pads)",
            rp,
            rp_analytic,
            "Hz",
            0.10,
            "analytic sqrt(k_pad/(m·spacing))/2π of the rail on a continuous foundation",
        ),
    ]
}

/// Effective track stiffness, mass and damping at a wheel (Kt, Mt, Ct), identified from the
/// model's own receptance between 10 and 150 Hz as 1/α = Kt − Mt·ω² + iω·Ct.
pub fn effective_track() -> (f64, f64, f64) {
    let freqs: Vec<f64> = (1..=15).map(|i| 10.0 * i as f64).collect();
    let r = receptance(20.1, 1.0, &freqs);
    let mut pts = Vec::new();
    let mut ct = 0.0;
    for (f, (re, im)) in freqs.iter().zip(&r) {
        let d = re * re + im * im;
        let (dr, di) = (re / d, -im / d);
        let w = 2.0 * PI * f;
        pts.push((w * w, dr));
        ct += di / w;
    }
    let n = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let slope = sxy / sxx;
    (my - slope * mx, -slope, ct / n)
}

// ---------------------------------------------------------------- Jenkins

/// Jenkins' P2 force of a dipped joint with total angle `two_alpha` at `speed_mps`.
pub fn jenkins_p2(
    p0: f64,
    two_alpha: f64,
    speed_mps: f64,
    mu: f64,
    kt: f64,
    mt: f64,
    ct: f64,
) -> f64 {
    p0 + two_alpha
        * speed_mps
        * (mu / (mu + mt)).sqrt()
        * (1.0 - PI * ct / (4.0 * (kt * (mu + mt)).sqrt()))
        * (kt * mu).sqrt()
}

/// Simulated P2 (low-passed peak contact force) at a V-shaped dipped joint vs Jenkins.
pub fn jenkins_checks() -> Vec<Check> {
    let (kt, mt, ct) = effective_track();
    let veh = VehicleParams::metro_b(crate::scenario::Payload::Aw2);
    let mu = veh.wheelset_mass_kg / 2.0;
    let f2 = (kt / (mu + mt)).sqrt() / (2.0 * PI);
    // V dip 1.0 m long, 2.5 mm deep: flank slope 0.005, total angle 2α = 0.01 rad.
    let (len_mm, depth_mm) = (1000.0, 2.5);
    let two_alpha = 2.0 * depth_mm / (len_mm / 2.0);
    let mut out = Vec::new();
    for v in [10.0, 15.0, 20.0, 25.0] {
        let sc = check_scenario(
            60.0,
            v,
            "none",
            &format!(
                "[[defect]]\nkind = \"joint\"\nat_m = 30.0\nrail = \"both\"\nlength_mm = {len_mm}\n\
                 depth_mm = {depth_mm}\ngap_mm = 0.0\nshape = \"vee\"\n"
            ),
        );
        let mut sim = Simulation::new(&sc, &SimOptions::default());
        let mut force = Vec::new();
        while !sim.finished() && sim.chainage_m() < 33.0 {
            sim.step();
            if sim.chainage_m() > 27.0 {
                force.push(sim.contact_force_n(0, 0));
            }
        }
        let fs = 1.0 / sim.dt_s();
        // P2 is the force at the wheel-on-track resonance f2; remove P1 (≥ 300 Hz) with a
        // zero-phase low-pass at 2·f2.
        let lp = filtfilt(Biquad::lowpass(2.0 * f2, fs), &force);
        let p2 = lp.iter().cloned().fold(f64::MIN, f64::max);
        let formula = jenkins_p2(sim.static_wheel_load_n(), two_alpha, v, mu, kt, mt, ct);
        out.push(rel_check(
            &format!("jenkins_p2_{v:.0}mps"),
            &format!("peak P2 force at a 2α = {two_alpha} rad dipped joint, {v} m/s"),
            p2 / 1e3,
            formula / 1e3,
            "kN",
            0.25,
            &format!(
                "Jenkins et al. 1974 formula with Kt = {:.3e} N/m, Mt = {:.0} kg, Ct = {:.3e} N·s/m identified from this track model",
                kt, mt, ct
            ),
        ));
    }
    out
}

// ---------------------------------------------------------------- signatures

/// Axle-1 left acceleration between chainages `from_m` and `to_m`.
pub fn axle1_window(sc: &Scenario, from_m: f64, to_m: f64) -> Vec<f64> {
    let mut sim = Simulation::new(sc, &SimOptions::default());
    let mut out = Vec::new();
    while let Some(s) = sim.next_sample() {
        if s.chainage_m >= to_m {
            break;
        }
        if s.chainage_m >= from_m {
            out.push(s.accel_mps2[0] as f64);
        }
    }
    out
}

/// Wavelet power (Morlet, as the study) of a defect run against the healthy run.
///
/// Returns (a) the Fourier frequency where the defect adds the most *rectified* power
/// |W|²/s — Torrence & Compo power of a sine grows with its period, so its raw maximum
/// favours low frequencies for the same amplitude (Liu, Liang & Weisberg 2007, J. Atmos.
/// Oceanic Technol. 24:2093); dividing by the scale makes equal amplitudes equal — and (b)
/// the ratio of the largest raw T&C power of the defect run to that of the healthy run, over
/// the whole image, as the study compares the colour-scale maxima of its WPS figures.
pub fn wps_signature(def: &[f64], healthy: &[f64], fs: f64) -> (f64, f64) {
    let x = ExcessPower::new(def, healthy, fs);
    (x.peak_frequency_hz(), x.max_defect / x.max_healthy)
}

/// The rectified wavelet power a defect adds, (|W_d|² − |W_h|²)·f per scale and sample, over
/// the record less the cone of influence at each end; summable over an ensemble of runs.
struct ExcessPower {
    freqs_hz: Vec<f64>,
    excess: Vec<Vec<f64>>,
    max_defect: f64,
    max_healthy: f64,
}

impl ExcessPower {
    fn new(def: &[f64], healthy: &[f64], fs: f64) -> Self {
        let n = def.len().min(healthy.len());
        // The daemon's own reference transform (axlewatch_signal::wps), over 20–2500 Hz.
        let cfg = axlewatch_signal::wps::FeatureConfig {
            f_min_hz: 20.0,
            f_max_hz: 2500.0,
            scales: 96,
            sample_rate_hz: fs,
            ..Default::default()
        };
        let freqs_hz = cfg.frequencies_hz();
        let pd = axlewatch_signal::wps::batch_power(&def[..n], &cfg);
        let ph = axlewatch_signal::wps::batch_power(&healthy[..n], &cfg);
        let (a, b) = (n / 6, n - n / 6);
        let (mut max_defect, mut max_healthy) = (0.0_f64, 0.0_f64);
        let excess = freqs_hz
            .iter()
            .enumerate()
            .map(|(k, f)| {
                (a..b)
                    .map(|t| {
                        max_defect = max_defect.max(pd[k][t]);
                        max_healthy = max_healthy.max(ph[k][t]);
                        // 1/s ∝ f: rectification by the scale.
                        (pd[k][t] - ph[k][t]) * f
                    })
                    .collect()
            })
            .collect();
        ExcessPower {
            freqs_hz,
            excess,
            max_defect,
            max_healthy,
        }
    }

    /// Adds another run's excess, sample by sample (records may differ by a sample or two).
    fn add(&mut self, other: &ExcessPower) {
        for (mine, theirs) in self.excess.iter_mut().zip(&other.excess) {
            mine.truncate(theirs.len());
            for (m, t) in mine.iter_mut().zip(theirs) {
                *m += t;
            }
        }
    }

    /// The frequency of the largest excess.
    fn peak_frequency_hz(&self) -> f64 {
        let (mut best, mut f_best) = (f64::MIN, 0.0);
        for (row, f) in self.excess.iter().zip(&self.freqs_hz) {
            for &e in row {
                if e > best {
                    best = e;
                    f_best = *f;
                }
            }
        }
        f_best
    }
}

/// Ratio of the summed `numerator` to the summed `denominator` over an ensemble of runs, and
/// its delete-one jackknife standard error.
pub fn ensemble_ratio(numerator: &[f64], denominator: &[f64]) -> (f64, f64) {
    let k = numerator.len();
    assert!(
        k >= 2 && denominator.len() == k,
        "an ensemble needs ≥ 2 paired runs"
    );
    let (sn, sd) = (
        numerator.iter().sum::<f64>(),
        denominator.iter().sum::<f64>(),
    );
    let leave_out: Vec<f64> = (0..k)
        .map(|i| (sn - numerator[i]) / (sd - denominator[i]))
        .collect();
    let mean = leave_out.iter().sum::<f64>() / k as f64;
    let var = leave_out.iter().map(|r| (r - mean).powi(2)).sum::<f64>() * (k - 1) as f64 / k as f64;
    (sn / sd, var.sqrt())
}

/// Energy of `x` between `lo` and `hi` Hz.
pub fn band_sum(x: &[f64], fs: f64, lo: f64, hi: f64) -> f64 {
    crate::spectral::band_energy(x, fs, lo, hi)
}

/// Where the signature checks look: 20 m/s on good track, axle 1 left, a defect at 50 m,
/// its energy taken over 48–54 m.
const SIGNATURE_SPEED_MPS: f64 = 20.0;
const SIGNATURE_AT_M: f64 = 50.0;
const SIGNATURE_WINDOW_M: (f64, f64) = (SIGNATURE_AT_M - 2.0, SIGNATURE_AT_M + 4.0);
const SIGNATURE_FS_HZ: f64 = 10240.0;
const STUDY_SECTION_5: &str = "Yin et al. 2024, section 5";
const DOMINANT: &str = "frequency of the largest excess rectified wavelet power";

/// Axle 1's signal over the signature checks' window (48–54 m at 20 m/s on good track), with
/// `defect` (TOML, may be empty) on track whose random profile is drawn from `seed`.
pub fn signature_run(seed: u64, defect: &str) -> Vec<f64> {
    let mut sc = check_scenario(80.0, SIGNATURE_SPEED_MPS, "good", defect);
    sc.seed = seed;
    let (from, to) = SIGNATURE_WINDOW_M;
    axle1_window(&sc, from, to)
}

fn joint_toml() -> String {
    format!(
        "[[defect]]\nkind = \"joint\"\nat_m = {SIGNATURE_AT_M}\nrail = \"left\"\nlength_mm = 400.0\ndepth_mm = 2.0\ngap_mm = 8.0\n"
    )
}
const JOINT_WHAT: &str = "dipped joint (cosine, 0.4 m, 2 mm, 8 mm gap)";

/// The study's section-5 signatures of the rail-profile defects (squat, joint, welds), axle
/// 1 left at 20 m/s on good track: graded as band-energy ratios against healthy track (as
/// issue 2 words them), with each defect's dominant frequency reported beside them ungraded.
/// One random profile (the check scenario's seed) suffices: over sixteen profiles the
/// smallest ratios are 11 (squat), 12 (joint), 107 and 39 (welds), far from the threshold,
/// and the dominant frequencies stay within one scale step (`examples/signature_seeds.rs`);
/// the fastener defect's figures do not, see [`fastener_signature_checks`].
pub fn signature_checks() -> Vec<Check> {
    let fs = SIGNATURE_FS_HZ;
    let seed = CHECK_SEED;
    let at = SIGNATURE_AT_M;
    let healthy = signature_run(seed, "");
    let run = |defect: &str| signature_run(seed, defect);
    let squat70 = run(&format!(
        "[[defect]]\nkind = \"squat\"\nat_m = {at}\nrail = \"left\"\nlength_mm = 70.0\ndepth_mm = 0.3\n"
    ));
    let joint = run(&joint_toml());
    let high_weld = run(&format!(
        "[[defect]]\nkind = \"weld\"\nat_m = {at}\nrail = \"left\"\nlength_mm = 500.0\nheight_mm = 1.5\n"
    ));
    let low_weld = run(&format!(
        "[[defect]]\nkind = \"weld\"\nat_m = {at}\nrail = \"left\"\nlength_mm = 600.0\nheight_mm = -1.5\n"
    ));
    let src = STUDY_SECTION_5;
    let (squat_peak, squat_ratio) = wps_signature(&squat70, &healthy, fs);
    let peak = |x: &[f64]| wps_signature(x, &healthy, fs).0;
    let ratio =
        |name, what, x: &[f64], band| band_ratio_check(name, what, x, &healthy, fs, band, src);
    let squat = "70 mm squat";
    let high = "high weld (+1.5 mm, 0.5 m)";
    let low = "low weld (−1.5 mm, 0.6 m)";
    vec![
        // Graded: the study's statements as band-energy ratios against healthy track.
        ratio("squat70_band_ratio", squat, &squat70, (300.0, 1200.0)),
        range_check(
            "squat70_wps_ratio",
            "70 mm squat: largest wavelet power / healthy, whole image (study: ≈ 10×)",
            squat_ratio,
            10.0 / 3.0,
            30.0,
            "×",
            src,
        ),
        ratio("joint_band_ratio", JOINT_WHAT, &joint, (500.0, 1200.0)),
        ratio("high_weld_band_ratio", high, &high_weld, (40.0, 60.0)),
        ratio("low_weld_band_ratio", low, &low_weld, (30.0, 50.0)),
        // Reported beside them: where each defect's response is largest. The study's figures
        // show these bands as the dominant ones; ours match except the joint's (README).
        range_check(
            "squat70_peak",
            &format!("{squat}: {DOMINANT}"),
            squat_peak,
            300.0,
            1200.0,
            "Hz",
            src,
        )
        .ungraded(),
        range_check(
            "joint_peak",
            &format!("{JOINT_WHAT}: {DOMINANT}"),
            peak(&joint),
            500.0,
            1200.0,
            "Hz",
            src,
        )
        .ungraded(),
        range_check(
            "high_weld_peak",
            &format!("{high}: {DOMINANT}"),
            peak(&high_weld),
            40.0,
            60.0,
            "Hz",
            src,
        )
        .ungraded(),
        range_check(
            "low_weld_peak",
            &format!("{low}: {DOMINANT}"),
            peak(&low_weld),
            30.0,
            50.0,
            "Hz",
            src,
        )
        .ungraded(),
    ]
}

/// Random profiles the fastener figures are averaged over.
pub const FASTENER_ENSEMBLE_SEEDS: u64 = 32;

/// The study's fastener signature (40–60 Hz, much weaker than joints), two missing fasteners
/// on the left rail, as ensemble figures over `seeds` random profiles (seeds 1..=seeds, each
/// healthy and defective run on the same profile). A single profile does not measure it: the
/// defect's excess is small beside the response to the profile and interacts with it, so one
/// profile's 40–60 Hz ratio ranges 0.53–4.6 over sixteen seeds and its dominant frequency
/// 39–1166 Hz (`examples/signature_seeds.rs`). Ratios are of summed energies (converging to the ratio of
/// expected energies, not growing with the ensemble as a coherent average would), with a
/// jackknife standard error; the dominant frequency is that of the summed excess power.
pub fn fastener_signature_checks(seeds: u64) -> Vec<Check> {
    let fs = SIGNATURE_FS_HZ;
    let (lo, hi) = (40.0, 60.0);
    let fastener = format!(
        "[[defect]]\nkind = \"fastener\"\nat_m = {SIGNATURE_AT_M}\nrail = \"left\"\ncount = 2\nstiffness_factor = 0.0\ndamping_factor = 0.0\n"
    );
    let joint = joint_toml();
    let (mut band_f, mut band_h) = (Vec::new(), Vec::new());
    let (mut excess_f, mut excess_j) = (Vec::new(), Vec::new());
    let mut power: Option<ExcessPower> = None;
    for seed in 1..=seeds {
        let h = signature_run(seed, "");
        let f = signature_run(seed, &fastener);
        let j = signature_run(seed, &joint);
        let n = h.len().min(f.len()).min(j.len());
        let (h, f, j) = (&h[..n], &f[..n], &j[..n]);
        band_h.push(band_sum(h, fs, lo, hi));
        band_f.push(band_sum(f, fs, lo, hi));
        let total = |x: &[f64]| band_sum(x, fs, 20.0, 2500.0);
        excess_f.push(total(f) - total(h));
        excess_j.push(total(j) - total(h));
        let p = ExcessPower::new(f, h, fs);
        match power.as_mut() {
            None => power = Some(p),
            Some(acc) => acc.add(&p),
        }
    }
    let (ratio, ratio_se) = ensemble_ratio(&band_f, &band_h);
    let (vs_joint, vs_joint_se) = ensemble_ratio(&excess_f, &excess_j);
    let peak_hz = power.map_or(f64::NAN, |p| p.peak_frequency_hz());
    let fast = format!("two missing fasteners, {seeds} random profiles");
    let src = STUDY_SECTION_5;
    vec![
        excites_check(
            "fastener_band_ratio",
            &format!(
                "{fast}: energy {lo:.0}–{hi:.0} Hz / healthy track's (±{ratio_se:.2} standard error)"
            ),
            ratio,
            src,
        ),
        range_check(
            "fastener_vs_joint",
            &format!(
                "{fast}: excess energy 20–2500 Hz / the {JOINT_WHAT}'s (±{vs_joint_se:.4}; study: much weaker)"
            ),
            vs_joint,
            0.0,
            0.1,
            "×",
            src,
        ),
        range_check(
            "fastener_peak",
            &format!("{fast}: {DOMINANT}, summed over the profiles"),
            peak_hz,
            lo,
            hi,
            "Hz",
            src,
        )
        .ungraded(),
    ]
}

// ---------------------------------------------------------------- continuity

/// A quiet stretch simulated with the moving rail windows vs the same stretch with windows
/// so long that they never move: the recycling must leave no step, spike or transient.
pub fn continuity_check() -> Vec<Check> {
    let sc = check_scenario(30.0, 20.0, "none", "");
    let collect = |opts: SimOptions, follow: bool| {
        let mut sim = Simulation::new(&sc, &opts);
        sim.set_windows_follow(follow);
        let mut out = Vec::new();
        let mut shifts_in_stretch = 0;
        while let Some(s) = sim.next_sample() {
            if s.chainage_m > 2.0 {
                out.push(s.accel_mps2[0] as f64);
            } else {
                shifts_in_stretch = sim.window_shifts();
            }
        }
        (out, sim.window_shifts() - shifts_in_stretch)
    };
    let (moving, shifts) = collect(
        SimOptions {
            run_in_m: 10.0,
            ..SimOptions::default()
        },
        true,
    );
    let (fixed, fixed_shifts) = collect(
        SimOptions {
            run_in_m: 10.0,
            rail_margin_m: 50.0,
        },
        false,
    );
    assert_eq!(fixed_shifts, 0);
    assert!(
        shifts > 100,
        "the stretch must cross many window boundaries"
    );
    let n = moving.len().min(fixed.len());
    let rms = |x: &[f64]| (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt();
    let diff: Vec<f64> = (0..n).map(|i| moving[i] - fixed[i]).collect();
    let peak_fixed = fixed[..n].iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    let peak_diff = diff.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    vec![
        range_check(
            "continuity_rms",
            &format!("RMS difference / RMS signal over 28 m crossing {shifts} window moves"),
            rms(&diff) / rms(&fixed[..n]),
            0.0,
            0.05,
            "×",
            "same stretch simulated without window moves",
        ),
        range_check(
            "continuity_peak",
            "largest difference / largest signal (a spike at a boundary would show here)",
            peak_diff / peak_fixed,
            0.0,
            0.10,
            "×",
            "same stretch simulated without window moves",
        ),
    ]
}

/// A group of checks run together.
pub type CheckGroup = fn() -> Vec<Check>;

/// The checks in groups, in the order `validate` prints them: a name for each group and
/// the function that runs it (the fastener ensemble takes most of the minute they need).
pub fn check_groups() -> Vec<(&'static str, CheckGroup)> {
    vec![
        ("static wheel load", || vec![static_wheel_load()]),
        ("static deflection", static_deflection),
        ("missing-fastener deflection", missing_fastener_deflection),
        ("track resonances", track_resonances),
        ("Jenkins P2 force", jenkins_checks),
        ("rail-profile defect signatures", signature_checks),
        ("fastener signatures over random profiles", || {
            fastener_signature_checks(FASTENER_ENSEMBLE_SEEDS)
        }),
        ("continuity", continuity_check),
    ]
}
