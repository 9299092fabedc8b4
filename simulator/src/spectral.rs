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
    }
}
