//! Spectral helpers for the validation checks: windowed DFT at chosen frequencies.

use std::f64::consts::PI;

/// Complex DFT of `x` (sample rate `fs_hz`) at frequency `f_hz`, no window.
pub fn dft_at(x: &[f64], fs_hz: f64, f_hz: f64) -> (f64, f64) {
    let w = 2.0 * PI * f_hz / fs_hz;
    // Rotating phasor, renormalised now and then.
    let (c, s) = (w.cos(), -w.sin());
    let (mut pr, mut pi) = (1.0, 0.0);
    let (mut re, mut im) = (0.0, 0.0);
    for (i, v) in x.iter().enumerate() {
        re += v * pr;
        im += v * pi;
        let npr = pr * c - pi * s;
        pi = pr * s + pi * c;
        pr = npr;
        if i % 1024 == 1023 {
            let n = (pr * pr + pi * pi).sqrt();
            pr /= n;
            pi /= n;
        }
    }
    (re, im)
}

/// Energy of `x` in the band [lo, hi] Hz: sum of |X(f)|² over the DFT bins of the
/// Hann-windowed record that fall in the band.
pub fn band_energy(x: &[f64], fs_hz: f64, lo_hz: f64, hi_hz: f64) -> f64 {
    let n = x.len();
    let mean = x.iter().sum::<f64>() / n as f64;
    let xw: Vec<f64> = x
        .iter()
        .enumerate()
        .map(|(i, v)| (v - mean) * (0.5 - 0.5 * (2.0 * PI * i as f64 / n as f64).cos()))
        .collect();
    let df = fs_hz / n as f64;
    let k0 = (lo_hz / df).ceil() as usize;
    let k1 = (hi_hz / df).floor() as usize;
    (k0..=k1)
        .map(|k| {
            let (re, im) = dft_at(&xw, fs_hz, k as f64 * df);
            re * re + im * im
        })
        .sum()
}

/// Frequency of the largest DFT magnitude of `x` within [lo, hi] Hz, on a grid of `step_hz`.
pub fn peak_frequency(x: &[f64], fs_hz: f64, lo_hz: f64, hi_hz: f64, step_hz: f64) -> f64 {
    let mut best = (lo_hz, 0.0);
    let mut f = lo_hz;
    while f <= hi_hz {
        let (re, im) = dft_at(x, fs_hz, f);
        let m = re * re + im * im;
        if m > best.1 {
            best = (f, m);
        }
        f += step_hz;
    }
    best.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tone_energy_lands_in_its_band() {
        let fs = 10240.0;
        let x: Vec<f64> = (0..4096)
            .map(|i| (2.0 * PI * 700.0 * i as f64 / fs).sin())
            .collect();
        let inside = band_energy(&x, fs, 600.0, 800.0);
        let outside = band_energy(&x, fs, 1000.0, 2000.0);
        assert!(inside > 1e4 * outside);
        assert!((peak_frequency(&x, fs, 100.0, 2000.0, 1.0) - 700.0).abs() < 1.5);
    }
}

/// Fourier frequency of each scale of a Morlet (ω0 = 6) transform, log-spaced.
pub fn morlet_frequencies(lo_hz: f64, hi_hz: f64, count: usize) -> Vec<f64> {
    (0..count)
        .map(|i| lo_hz * (hi_hz / lo_hz).powf(i as f64 / (count - 1) as f64))
        .collect()
}

/// Torrence & Compo (1998) wavelet power |W(s, t)|² of `x` with the Morlet wavelet (ω0 = 6),
/// computed by FFT, at the scales whose Fourier frequencies are `freqs_hz`.
/// Returns `power[scale][sample]`. Used here only to state the study's signatures the way the
/// study measured them; the daemon has its own streaming transform.
pub fn morlet_power(x: &[f64], fs_hz: f64, freqs_hz: &[f64]) -> Vec<Vec<f64>> {
    use rustfft::{num_complex::Complex, FftPlanner};
    let n = x.len();
    let nfft = (2 * n).next_power_of_two();
    let mean = x.iter().sum::<f64>() / n as f64;
    let mut planner = FftPlanner::<f64>::new();
    let fwd = planner.plan_fft_forward(nfft);
    let inv = planner.plan_fft_inverse(nfft);
    let mut xf: Vec<Complex<f64>> = (0..nfft)
        .map(|i| Complex::new(if i < n { x[i] - mean } else { 0.0 }, 0.0))
        .collect();
    fwd.process(&mut xf);
    let w0: f64 = 6.0;
    let dt = 1.0 / fs_hz;
    let fourier_factor = 4.0 * PI / (w0 + (2.0 + w0 * w0).sqrt());
    freqs_hz
        .iter()
        .map(|&f| {
            let s = 1.0 / (f * fourier_factor);
            let norm = (2.0 * PI * s / dt).sqrt() * PI.powf(-0.25);
            let mut buf: Vec<Complex<f64>> = (0..nfft)
                .map(|k| {
                    // Angular frequency of bin k; only positive frequencies (analytic wavelet).
                    let wk = if k <= nfft / 2 {
                        2.0 * PI * k as f64 / (nfft as f64 * dt)
                    } else {
                        0.0
                    };
                    let psi = if wk > 0.0 {
                        norm * (-0.5 * (s * wk - w0).powi(2)).exp()
                    } else {
                        0.0
                    };
                    xf[k] * psi
                })
                .collect();
            inv.process(&mut buf);
            buf[..n]
                .iter()
                .map(|c| (c / nfft as f64).norm_sqr())
                .collect()
        })
        .collect()
}

#[cfg(test)]
mod wps_tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    #[test]
    fn a_tone_peaks_at_its_scale_with_the_torrence_compo_power() {
        let fs = 10240.0;
        let x: Vec<f64> = (0..8192)
            .map(|i| (2.0 * PI * 400.0 * i as f64 / fs).sin())
            .collect();
        let freqs = morlet_frequencies(100.0, 2000.0, 60);
        let p = morlet_power(&x, fs, &freqs);
        let mid = |row: &Vec<f64>| row[2000..6000].iter().sum::<f64>() / 4000.0;
        let (k, _) = p
            .iter()
            .map(mid)
            .enumerate()
            .fold((0, 0.0), |a, (i, v)| if v > a.1 { (i, v) } else { a });
        assert!((freqs[k] / 400.0 - 1.0).abs() < 0.06, "{}", freqs[k]);
        // A unit sine: |W|² = ¼·|ψ̂(ω0)|² = ¼·(2πs/δt)·π^-½ at s = ω0/ω.
        let s = 6.0 / (2.0 * PI * 400.0);
        let want = 0.25 * (2.0 * PI * s * fs) / PI.sqrt();
        let (lo, hi) = (mid(&p[k.saturating_sub(1)]), mid(&p[(k + 1).min(59)]));
        let best = mid(&p[k]).max(lo).max(hi);
        assert!((best / want - 1.0).abs() < 0.1, "{best} vs {want}");
    }

    #[test]
    fn white_noise_power_equals_its_variance_at_every_scale() {
        // Torrence & Compo's normalisation: E|W|² = σ² for white noise.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let x: Vec<f64> = (0..16384)
            .map(|_| {
                let n: f64 = StandardNormal.sample(&mut rng);
                2.0 * n
            })
            .collect();
        let freqs = morlet_frequencies(100.0, 3000.0, 8);
        for (f, row) in freqs.iter().zip(morlet_power(&x, 10240.0, &freqs)) {
            let m = row[3000..13000].iter().sum::<f64>() / 10000.0;
            assert!((m / 4.0 - 1.0).abs() < 0.2, "{f} Hz: {m}");
        }
    }
}
