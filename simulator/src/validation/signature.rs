//! Checks of the signatures the detector learns: each defect's excess wavelet power against
//! the study's section 5, the fastener ensemble over random profiles, and the continuity of
//! a run across the simulator's window moves.

use super::*;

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
