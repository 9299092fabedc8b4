//! The accelerometer: bandwidth, AC coupling, anti-alias decimation and noise.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::f64::consts::PI;

/// A second-order section (direct form II transposed).
#[derive(Debug, Clone, Copy)]
pub struct Biquad {
    b: [f64; 3],
    a: [f64; 2],
    z: [f64; 2],
}

impl Biquad {
    /// Butterworth low-pass (bilinear transform with pre-warping).
    pub fn lowpass(cutoff_hz: f64, fs_hz: f64) -> Biquad {
        let k = (PI * cutoff_hz / fs_hz).tan();
        let q = std::f64::consts::FRAC_1_SQRT_2;
        let norm = 1.0 / (1.0 + k / q + k * k);
        let b0 = k * k * norm;
        Biquad {
            b: [b0, 2.0 * b0, b0],
            a: [2.0 * (k * k - 1.0) * norm, (1.0 - k / q + k * k) * norm],
            z: [0.0; 2],
        }
    }

    /// First-order high-pass (as a degenerate biquad).
    pub fn highpass1(cutoff_hz: f64, fs_hz: f64) -> Biquad {
        let k = (PI * cutoff_hz / fs_hz).tan();
        let norm = 1.0 / (1.0 + k);
        Biquad {
            b: [norm, -norm, 0.0],
            a: [(k - 1.0) * norm, 0.0],
            z: [0.0; 2],
        }
    }

    /// Filters one sample.
    #[inline]
    pub fn process(&mut self, x: f64) -> f64 {
        let y = self.b[0] * x + self.z[0];
        self.z[0] = self.b[1] * x - self.a[0] * y + self.z[1];
        self.z[1] = self.b[2] * x - self.a[1] * y;
        y
    }
}

/// Zero-phase filtering (forward, then backward) of a whole record.
pub fn filtfilt(section: Biquad, x: &[f64]) -> Vec<f64> {
    let mut f = section;
    let mut y: Vec<f64> = x.iter().map(|&v| f.process(v)).collect();
    let mut b = section;
    y.reverse();
    let mut z: Vec<f64> = y.iter().map(|&v| b.process(v)).collect();
    z.reverse();
    z
}

fn bessel_i0(x: f64) -> f64 {
    let mut sum = 1.0;
    let mut term = 1.0;
    for k in 1..50 {
        term *= (x / (2.0 * k as f64)).powi(2);
        sum += term;
        if term < 1e-17 * sum {
            break;
        }
    }
    sum
}

/// Kaiser-windowed sinc low-pass taps, unit DC gain.
pub fn lowpass_taps(cutoff_hz: f64, fs_hz: f64, taps: usize, beta: f64) -> Vec<f64> {
    let m = (taps - 1) as f64;
    let fc = cutoff_hz / fs_hz;
    let mut h: Vec<f64> = (0..taps)
        .map(|i| {
            let t = i as f64 - m / 2.0;
            let sinc = if t == 0.0 {
                2.0 * fc
            } else {
                (2.0 * PI * fc * t).sin() / (PI * t)
            };
            let r = 2.0 * i as f64 / m - 1.0;
            sinc * bessel_i0(beta * (1.0 - r * r).max(0.0).sqrt()) / bessel_i0(beta)
        })
        .collect();
    let s: f64 = h.iter().sum();
    h.iter_mut().for_each(|v| *v /= s);
    h
}

/// Cut-off of the decimation filter as a fraction of the output rate.
pub const ANTI_ALIAS_CUTOFF: f64 = 0.43;

/// Per-channel sensor chain: internal-rate analogue model, then decimation to the output rate.
#[derive(Debug)]
pub struct SensorChain {
    channels: usize,
    decimation: usize,
    taps: Vec<f64>,
    /// Ring of the most recent `taps.len()` internal samples per channel (channel-major).
    history: Vec<f64>,
    pos: usize,
    phase: usize,
    lowpass: Vec<Biquad>,
    highpass: Vec<Biquad>,
    noise_rms: f64,
    rng: ChaCha8Rng,
}

impl SensorChain {
    /// A chain for `channels` channels at internal rate `fs_hz · decimation`.
    pub fn new(
        channels: usize,
        fs_out_hz: f64,
        decimation: usize,
        bandwidth_hz: f64,
        highpass_hz: f64,
        noise_rms: f64,
        seed: u64,
    ) -> SensorChain {
        let fs_in = fs_out_hz * decimation as f64;
        // Pass band flat to ~0.39·fs, ≥ 55 dB down from 0.5·fs (Kaiser β = 6).
        let taps = lowpass_taps(
            ANTI_ALIAS_CUTOFF * fs_out_hz,
            fs_in,
            48 * decimation + 1,
            6.0,
        );
        let lp_cut = bandwidth_hz.min(0.45 * fs_in);
        SensorChain {
            channels,
            decimation,
            history: vec![0.0; channels * taps.len()],
            taps,
            pos: 0,
            phase: 0,
            lowpass: vec![Biquad::lowpass(lp_cut, fs_in); channels],
            highpass: vec![Biquad::highpass1(highpass_hz.max(1e-3), fs_in); channels],
            noise_rms,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5e45_0a11),
        }
    }

    /// Delay of the decimation filter, in internal samples.
    pub fn group_delay_samples(&self) -> usize {
        (self.taps.len() - 1) / 2
    }

    /// Feeds one internal-rate sample per channel; returns true and fills `out` when an
    /// output sample is due.
    pub fn push(&mut self, x: &[f64], out: &mut [f32]) -> bool {
        let n = self.taps.len();
        for c in 0..self.channels {
            let v = self.highpass[c].process(self.lowpass[c].process(x[c]));
            self.history[c * n + self.pos] = v;
        }
        self.pos = (self.pos + 1) % n;
        self.phase += 1;
        if self.phase < self.decimation {
            return false;
        }
        self.phase = 0;
        for (c, o) in out.iter_mut().enumerate().take(self.channels) {
            let h = &self.history[c * n..(c + 1) * n];
            // Oldest sample is at `pos`.
            let mut acc = 0.0;
            let (tail, head) = h.split_at(self.pos);
            for (t, v) in self.taps.iter().zip(head.iter().chain(tail.iter())) {
                acc += t * v;
            }
            let noise: f64 = StandardNormal.sample(&mut self.rng);
            *o = (acc + self.noise_rms * noise) as f32;
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gain_db(taps: &[f64], f: f64, fs: f64) -> f64 {
        let (mut re, mut im) = (0.0, 0.0);
        for (i, t) in taps.iter().enumerate() {
            re += t * (2.0 * PI * f / fs * i as f64).cos();
            im += t * (2.0 * PI * f / fs * i as f64).sin();
        }
        20.0 * (re * re + im * im).sqrt().log10()
    }

    #[test]
    fn anti_alias_filter_is_flat_to_2_5_khz_and_rejects_above_nyquist() {
        let fs = 61440.0;
        let h = lowpass_taps(ANTI_ALIAS_CUTOFF * 10240.0, fs, 48 * 6 + 1, 6.0);
        for f in [100.0, 1000.0, 2500.0, 3500.0] {
            assert!(
                gain_db(&h, f, fs).abs() < 0.1,
                "{f}: {}",
                gain_db(&h, f, fs)
            );
        }
        for f in [5120.0, 6000.0, 10000.0, 30000.0] {
            assert!(gain_db(&h, f, fs) < -55.0, "{f}: {}", gain_db(&h, f, fs));
        }
    }

    #[test]
    fn butterworth_is_3db_down_at_cutoff() {
        let fs = 81920.0;
        let mut bq = Biquad::lowpass(4500.0, fs);
        let n = 40000;
        let mut peak: f64 = 0.0;
        for i in 0..n {
            let y = bq.process((2.0 * PI * 4500.0 / fs * i as f64).sin());
            if i > n / 2 {
                peak = peak.max(y.abs());
            }
        }
        assert!(
            (20.0 * peak.log10() + 3.01).abs() < 0.1,
            "{}",
            20.0 * peak.log10()
        );
    }

    #[test]
    fn decimator_passes_a_tone_with_unit_gain() {
        let mut s = SensorChain::new(1, 10240.0, 6, 4500.0, 0.5, 0.0, 1);
        let fs_in = 61440.0;
        let mut out = [0f32; 1];
        let mut peak = 0f32;
        for i in 0..200_000 {
            let x = (2.0 * PI * 1000.0 / fs_in * i as f64).sin();
            if s.push(&[x], &mut out) && i > 100_000 {
                peak = peak.max(out[0].abs());
            }
        }
        // 1 kHz sits below the sensor's 4.5 kHz corner: −0.01 dB, sampled at ~10 points per period.
        assert!((peak - 1.0).abs() < 0.06, "{peak}");
    }
}
