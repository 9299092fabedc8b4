use super::*;

fn stream(x: &[f64], cfg: &FeatureConfig) -> Vec<Vec<f32>> {
    stream_with_phase(x, cfg, 0)
}

fn stream_with_phase(x: &[f64], cfg: &FeatureConfig, phase: usize) -> Vec<Vec<f32>> {
    let mut w = StreamingWps::new(cfg).with_phase(phase);
    let mut rows = Vec::new();
    let mut expect = 0u64;
    let mut sink = |i: u64, p: &[f32]| {
        assert_eq!(i, expect, "outputs in order without gaps");
        expect += 1;
        rows.push(p.to_vec());
    };
    // Odd-sized chunks: block boundaries must not matter.
    for chunk in x.chunks(997) {
        w.push(chunk, &mut sink);
    }
    w.flush(&mut sink);
    assert_eq!(rows.len(), x.len());
    rows
}

fn test_signal(n: usize, fs: f64) -> Vec<f64> {
    // A chirp, two tones and a burst: energy across the whole band.
    (0..n)
        .map(|i| {
            let t = i as f64 / fs;
            (2.0 * PI * (30.0 * t + 150.0 * t * t)).sin()
                + 0.5 * (2.0 * PI * 777.0 * t).sin()
                + 0.3 * (2.0 * PI * 1900.0 * t).cos()
                + if (1.2..1.21).contains(&t) { 5.0 } else { 0.0 }
        })
        .collect()
}

#[test]
fn streaming_equals_batch_within_1e_4_away_from_edges() {
    streaming_equals_batch(&FeatureConfig::default());
}

/// Bands whose scales all fall in the shorter frames, or none of them do.
#[test]
fn streaming_equals_batch_for_high_and_low_bands() {
    // 2830 Hz: the highest `validate` accepts at 10240 Hz (its band reaches 5118 Hz).
    for (f_min_hz, f_max_hz) in [(700.0, 2000.0), (1000.0, 2830.0), (20.0, 150.0)] {
        streaming_equals_batch(&FeatureConfig {
            f_min_hz,
            f_max_hz,
            scales: 16,
            ..FeatureConfig::default()
        });
    }
}

fn streaming_equals_batch(cfg: &FeatureConfig) {
    let cfg = cfg.clone();
    let fs = cfg.sample_rate_hz;
    let x = test_signal(40_000, fs);
    let b = batch_power(&x, &cfg);
    // Phase 0 and a phase that moves every block boundary (as the feature extractor
    // gives its channels).
    for phase in [0, 4321] {
        let s = stream_with_phase(&x, &cfg, phase);
        let w = StreamingWps::new(&cfg).with_phase(phase);
        let edge = w.delay_samples();
        for (k, row) in b.iter().enumerate() {
            let peak = row[edge..x.len() - edge]
                .iter()
                .cloned()
                .fold(0.0, f64::max);
            // Compare where the stream computes the transform exactly (its reduced-rate
            // points).
            let mut worst = 0.0f64;
            let mut compared = 0;
            for i in (edge..x.len() - edge).filter(|&i| w.exact_at(k, i as u64)) {
                worst = worst.max((s[i][k] as f64 - row[i]).abs() / peak);
                compared += 1;
            }
            assert!(compared > 0, "scale {k}: no exact point");
            assert!(worst < 1e-4, "phase {phase}, scale {k}: {worst:e}");
        }
    }
}

/// Cuts the stream into runs of the lengths `len(k)` for run k, recording each run's
/// first sample and sums.
struct Cut<L> {
    len: L,
    k: usize,
    starts: std::collections::VecDeque<u64>,
    got: Vec<(u64, Vec<f32>)>,
    /// What is left of a run cut by the end of a stretch.
    carry: usize,
}

impl<L: Fn(usize) -> usize> PowerSink for Cut<L> {
    fn runs(&mut self, first: u64, count: usize, runs: &mut Vec<usize>) {
        let mut at = 0;
        while at < count {
            if self.carry == 0 {
                self.carry = (self.len)(self.k);
                self.k += 1;
            }
            let l = self.carry.min(count - at);
            runs.push(l);
            self.starts.push_back(first + at as u64);
            self.carry -= l;
            at += l;
        }
    }
    fn power(&mut self, sums: &[f32]) {
        let start = self.starts.pop_front().unwrap();
        self.got.push((start, sums.to_vec()));
    }
}

/// Runs of 1..=40 samples, as distance columns at any speed make them.
fn varied_runs() -> Cut<impl Fn(usize) -> usize> {
    Cut {
        len: |k: usize| 1 + (k * 7919) % 40,
        k: 0,
        starts: Default::default(),
        got: Vec::new(),
        carry: 0,
    }
}

#[test]
fn a_runs_power_is_the_sum_of_its_samples_power() {
    let cfg = FeatureConfig::default();
    let x = test_signal(40_000, cfg.sample_rate_hz);
    let per_sample = stream_with_phase(&x, &cfg, 1234);
    let mut cut = varied_runs();
    let mut w = StreamingWps::new(&cfg).with_phase(1234);
    for chunk in x.chunks(3001) {
        w.push_runs(chunk, &mut cut);
    }
    w.flush_runs(&mut cut);
    assert!(cut.got.len() > 1500, "{} runs", cut.got.len());
    let ends: Vec<u64> = cut
        .got
        .iter()
        .skip(1)
        .map(|g| g.0)
        .chain([x.len() as u64])
        .collect();
    let peaks: Vec<f64> = (0..cfg.scales)
        .map(|k| per_sample.iter().map(|r| r[k]).fold(0.0, f32::max) as f64)
        .collect();
    let batch = batch_power(&x, &cfg);
    let edge = w.delay_samples() as u64;
    let (mut dev, mut total) = (vec![0.0f64; cfg.scales], vec![0.0f64; cfg.scales]);
    for ((start, sums), end) in cut.got.iter().zip(ends) {
        let inner = *start >= edge && end <= x.len() as u64 - edge;
        for ((k, &sum), peak) in sums.iter().enumerate().zip(&peaks) {
            let want: f64 = (*start..end)
                .map(|i| per_sample[i as usize][k] as f64)
                .sum();
            // The samples' power is clamped at 0 one by one, a run's only as a whole:
            // they part where the cubic undershoots, which this bound allows.
            assert!(
                (sum as f64 - want).abs() <= 1e-5 * peak * (end - start) as f64,
                "run {start}..{end}, scale {k}: {sum} vs {want}"
            );
            if inner {
                let exact: f64 = (*start..end).map(|i| batch[k][i as usize]).sum();
                dev[k] += (sum as f64 - exact).abs();
                total[k] += exact;
            }
        }
    }
    // As close to the batch transform as the samples' bound (worst scale 3.7e-4 here;
    // 4.4e-4 sample by sample).
    let worst = dev
        .iter()
        .zip(&total)
        .map(|(d, t)| d / t)
        .fold(0.0, f64::max);
    assert!(
        worst < 1e-3,
        "worst mean relative deviation from batch {worst:e}"
    );
}

/// The AVX2 build of the block processing and the baseline one: the same power, to the
/// bit, sample by sample and summed per run.
#[cfg(target_arch = "x86_64")]
#[test]
fn the_avx2_path_gives_the_baseline_paths_power_to_the_bit() {
    if !std::arch::is_x86_feature_detected!("avx2") {
        eprintln!("no AVX2 on this CPU: nothing to compare");
        return;
    }
    let cfg = FeatureConfig::default();
    let x = test_signal(30_000, cfg.sample_rate_hz);
    let run = |avx2: bool| {
        let mut w = StreamingWps::new(&cfg).with_phase(777);
        w.avx2 = avx2;
        let mut rows: Vec<Vec<u32>> = Vec::new();
        let mut sink = |_: u64, p: &[f32]| rows.push(p.iter().map(|v| v.to_bits()).collect());
        w.push(&x, &mut sink);
        w.flush(&mut sink);
        let mut w = StreamingWps::new(&cfg).with_phase(777);
        w.avx2 = avx2;
        let mut cut = varied_runs();
        w.push_runs(&x, &mut cut);
        w.flush_runs(&mut cut);
        let runs: Vec<Vec<u32>> = cut
            .got
            .iter()
            .map(|(_, p)| p.iter().map(|v| v.to_bits()).collect())
            .collect();
        (rows, runs)
    };
    let (fast, base) = (run(true), run(false));
    assert_eq!(fast.0.len(), x.len());
    assert!(fast.1.len() > 1000, "{} runs", fast.1.len());
    assert!(fast.0 == base.0, "every sample's power differs");
    assert!(fast.1 == base.1, "the runs' power differs");
}

#[test]
fn a_phase_moves_the_block_boundaries() {
    let cfg = FeatureConfig::default();
    let x = test_signal(30_000, cfg.sample_rate_hz);
    // The sample index at which each block's outputs arrive.
    let bursts = |phase: usize| {
        let mut w = StreamingWps::new(&cfg).with_phase(phase);
        let mut at = Vec::new();
        for (i, v) in x.iter().enumerate() {
            let mut got = false;
            w.push(std::slice::from_ref(v), &mut |_, _| got = true);
            if got {
                at.push(i);
            }
        }
        at
    };
    let (a, b) = (bursts(0), bursts(1000));
    assert!(!a.is_empty() && a.len() == b.len(), "{a:?} {b:?}");
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x - y, 1000, "bursts at {a:?} and {b:?}");
    }
}

#[test]
fn interpolated_power_tracks_batch_closely_everywhere() {
    let cfg = FeatureConfig::default();
    let x = test_signal(30_000, cfg.sample_rate_hz);
    let s = stream(&x, &cfg);
    let b = batch_power(&x, &cfg);
    let edge = StreamingWps::new(&cfg).delay_samples();
    for (k, row) in b.iter().enumerate() {
        let sum_b: f64 = row[edge..x.len() - edge].iter().sum();
        let sum_d: f64 = (edge..x.len() - edge)
            .map(|i| (s[i][k] as f64 - row[i]).abs())
            .sum();
        // Cubic from 3× the bin span: worst 4.4e-4 (linear from 8× was 9.2e-4).
        assert!(
            sum_d / sum_b < 1e-3,
            "scale {k}: mean relative deviation {}",
            sum_d / sum_b
        );
    }
}

#[test]
fn a_tone_peaks_at_its_scale_and_a_chirp_ridge_follows_it() {
    let cfg = FeatureConfig::default();
    let fs = cfg.sample_rate_hz;
    let freqs = cfg.frequencies_hz();
    let tone: Vec<f64> = (0..20_000)
        .map(|i| (2.0 * PI * 440.0 * i as f64 / fs).sin())
        .collect();
    let s = stream(&tone, &cfg);
    let best = |row: &[f32]| {
        row.iter()
            .enumerate()
            .fold((0, f32::MIN), |a, (i, &v)| if v > a.1 { (i, v) } else { a })
            .0
    };
    let k = best(&s[10_000]);
    assert!(
        (freqs[k] / 440.0 - 1.0).abs() < 0.04,
        "tone at {} Hz",
        freqs[k]
    );
    // Chirp f(t) = 50 + 400·t Hz over 3 s: ridge within one scale step of the true frequency.
    let chirp: Vec<f64> = (0..30_720)
        .map(|i| {
            let t = i as f64 / fs;
            (2.0 * PI * (50.0 * t + 200.0 * t * t)).sin()
        })
        .collect();
    let s = stream(&chirp, &cfg);
    let step = (cfg.f_max_hz / cfg.f_min_hz).powf(1.0 / (cfg.scales - 1) as f64);
    for t in [0.5, 1.0, 1.5, 2.0, 2.5] {
        let i = (t * fs) as usize;
        let f_true = 50.0 + 400.0 * t;
        let f_ridge = freqs[best(&s[i])];
        assert!(
            (f_ridge / f_true).ln().abs() < 2.0 * step.ln(),
            "t={t}: ridge {f_ridge} vs {f_true}"
        );
    }
}

/// Against pycwt (an independent Torrence & Compo implementation): reference power
/// committed in tests/reference/pycwt_power.json with the script that made it.
#[test]
fn agrees_with_pycwt_within_1e_3_of_each_scales_peak() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/reference/pycwt_power.json"
    ))
    .unwrap();
    let r: serde_json::Value = serde_json::from_str(&text).unwrap();
    let fs = r["fs_hz"].as_f64().unwrap();
    let n = r["n"].as_u64().unwrap() as usize;
    let stride = r["stride"].as_u64().unwrap() as usize;
    let cfg = FeatureConfig {
        scales: 16,
        ..FeatureConfig::default()
    };
    let freqs = cfg.frequencies_hz();
    for (a, b) in freqs.iter().zip(r["freqs_hz"].as_array().unwrap()) {
        assert!((a - b.as_f64().unwrap()).abs() < 1e-9 * a);
    }
    let x: Vec<f64> = (0..n)
        .map(|i| {
            let t = i as f64 / fs;
            let mut v = (2.0 * PI * (40.0 * t + 120.0 * t * t)).sin()
                + 0.4 * (2.0 * PI * 900.0 * t).sin()
                + 0.2 * (2.0 * PI * 1700.0 * t).cos();
            if (8000..8010).contains(&i) {
                v += 3.0;
            }
            v
        })
        .collect();
    let s = stream(&x, &cfg);
    let edge = StreamingWps::new(&cfg).delay_samples();
    for (k, row) in r["power"].as_array().unwrap().iter().enumerate() {
        let row: Vec<f64> = row
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let idx: Vec<usize> = (0..row.len())
            .map(|j| j * stride)
            .filter(|&i| i >= edge && i < n - edge)
            .collect();
        let peak = idx.iter().map(|&i| row[i / stride]).fold(0.0, f64::max);
        let worst = idx
            .iter()
            .map(|&i| (s[i][k] as f64 - row[i / stride]).abs() / peak)
            .fold(0.0, f64::max);
        assert!(worst < 1e-3, "scale {k} ({:.0} Hz): {worst:e}", freqs[k]);
    }
}

#[test]
fn batch_power_of_white_noise_equals_its_variance_at_every_scale() {
    // Torrence & Compo's normalisation: E|W|² = σ² for white noise.
    let mut lcg = 7u64;
    let mut uniform = || {
        lcg = lcg
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (lcg >> 11) as f64 / (1u64 << 53) as f64
    };
    // Box–Muller, σ = 2.
    let x: Vec<f64> = (0..32768)
        .map(|_| 2.0 * (-2.0 * uniform().max(1e-300).ln()).sqrt() * (2.0 * PI * uniform()).cos())
        .collect();
    let cfg = FeatureConfig {
        scales: 8,
        f_min_hz: 100.0,
        ..FeatureConfig::default()
    };
    for (f, row) in cfg.frequencies_hz().iter().zip(batch_power(&x, &cfg)) {
        let m = row[4000..28000].iter().sum::<f64>() / 24000.0;
        assert!((m / 4.0 - 1.0).abs() < 0.15, "{f} Hz: {m}");
    }
}

#[test]
fn hash_is_stable_and_changes_with_any_field() {
    let c = FeatureConfig::default();
    c.validate().unwrap();
    assert_eq!(c.hash(), FeatureConfig::default().hash());
    assert_eq!(c.hash().len(), 16);
    let mut d = c.clone();
    d.scales = 64;
    assert_ne!(c.hash(), d.hash());
    let mut e = c.clone();
    e.log_offset += 1e-9;
    assert_ne!(c.hash(), e.hash());
}

#[test]
fn bad_configs_name_the_field() {
    for f_max_hz in [2840.0, 9000.0] {
        let c = FeatureConfig {
            f_max_hz,
            ..FeatureConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().field, "f_max_hz", "{f_max_hz}");
    }
    let c = FeatureConfig {
        f_max_hz: 2830.0,
        ..FeatureConfig::default()
    };
    assert_eq!(c.validate(), Ok(()));
    let c = FeatureConfig {
        hop_m: 1.01,
        ..FeatureConfig::default()
    };
    assert_eq!(c.validate().unwrap_err().field, "hop_m");
    let c = FeatureConfig {
        f_min_hz: 2.0,
        ..FeatureConfig::default()
    };
    assert_eq!(c.validate().unwrap_err().field, "f_min_hz");
}
