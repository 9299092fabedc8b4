//! The wavelet power spectrum (WPS): Torrence & Compo (1998) continuous wavelet transform
//! with the Morlet wavelet, computed as a stream.
//!
//! Batch form (the reference, [`batch_power`]): W_n(s) = Σ_k x̂_k ψ̂*(s·ω_k) e^{iω_k n δt},
//! x̂ the DFT of the record divided by N, ψ̂(sω) = √(2πs/δt)·π^-¼·H(ω)·e^{−(sω−ω0)²/2};
//! power |W|². Scale s and Fourier frequency f: s = 1/(f·λ), λ = 4π/(ω0 + √(2 + ω0²)).
//!
//! Streaming form ([`StreamingWps`]): overlap-save. Each block of B new samples is
//! transformed together with the N − B before it (N = [`FFT_LEN`]); the wavelet's support
//! (±5 s, beyond which its envelope is below 4e-6) keeps the middle B outputs free of
//! wrap-around, so they equal the whole-signal transform. That margin is set by the lowest
//! scale; the higher scales, whose wavelets are far shorter, are transformed in shorter
//! frames (tiers, `TIER_LENS`) that tile the same B outputs with margins of their own, so
//! their inverse transforms are not spent on the lowest scale's margin. Per scale only the
//! DFT bins where ψ̂ is non-negligible (|sω − ω0| ≤ 5) are inverse-transformed, in a short
//! IFFT that yields the scale's output at a reduced rate (≥ 3 points per bin of its band);
//! power at the other samples is a cubic (Catmull–Rom) through the four points around it.
//! The windows need only each distance column's sum of power, so a [`PowerSink`] receives the
//! power summed over runs of samples it chooses, computed in closed form from the points (the
//! sums of the cubic's weights over a run) rather than sample by sample;
//! [`StreamingWps::push`] gives every sample's power. Cost per sample and memory are constant.
//! On x86-64 CPUs with AVX2 the block processing runs in an AVX2 build of the same code
//! (chosen at run time), which gives the baseline build's output to the bit.

use rustfft::{num_complex::Complex, Fft, FftPlanner};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::sync::Arc;

/// Length of the streaming transform's longest frame (its first tier's FFT).
pub const FFT_LEN: usize = 16384;
/// Wavelet envelope support kept, in scales (e^{−12.5} ≈ 4e-6 beyond).
const SUPPORT_SCALES: f64 = 5.0;
/// Spectral support kept, in units of |sω − ω0|.
const SPECTRAL_HALF_WIDTH: f64 = 5.0;
/// Oversampling of each scale's reduced-rate output relative to its bin span (the power,
/// the square of a band of that span, needs ≥ 2; 3 keeps the cubic within 0.1%).
const OVERSAMPLE: usize = 3;

/// Everything that determines the model's input features. Its [`FeatureConfig::hash`] goes
/// into the model's metadata: a model trained on other features is refused.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FeatureConfig {
    /// Morlet non-dimensional frequency ω0.
    pub omega0: f64,
    /// Lowest Fourier frequency (row 0).
    pub f_min_hz: f64,
    /// Highest Fourier frequency (last row).
    pub f_max_hz: f64,
    /// Number of scales (rows), log-spaced.
    pub scales: usize,
    /// Accelerometer sample rate.
    pub sample_rate_hz: f64,
    /// Window length along the track.
    pub window_m: f64,
    /// Distance between window starts.
    pub hop_m: f64,
    /// Distance columns per window.
    pub columns: usize,
    /// Power floor added before the logarithm, m²/s⁴.
    pub log_floor_m2ps4: f64,
    /// Feature = (log10(power + floor) − offset) / scale.
    pub log_offset: f64,
    /// See `log_offset`.
    pub log_scale: f64,
}

impl Default for FeatureConfig {
    fn default() -> Self {
        FeatureConfig {
            omega0: 6.0,
            f_min_hz: 20.0,
            f_max_hz: 2000.0,
            scales: 128,
            sample_rate_hz: 10240.0,
            window_m: 6.4,
            hop_m: 3.2,
            columns: 256,
            log_floor_m2ps4: 1e-3,
            log_offset: 1.0,
            log_scale: 2.0,
        }
    }
}

/// Why a feature configuration is unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("feature configuration: {field} = {value}: {reason}")]
pub struct ConfigError {
    /// The field.
    pub field: &'static str,
    /// Its value.
    pub value: String,
    /// What is wrong.
    pub reason: &'static str,
}

impl FeatureConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |field, value: f64, reason| {
            Err(ConfigError {
                field,
                value: value.to_string(),
                reason,
            })
        };
        if !(self.omega0 >= 5.0 && self.omega0 <= 20.0) {
            return bad(
                "omega0",
                self.omega0,
                "must be within 5..=20 (admissibility)",
            );
        }
        if !(self.sample_rate_hz > 0.0 && self.sample_rate_hz.is_finite()) {
            return bad("sample_rate_hz", self.sample_rate_hz, "must be > 0");
        }
        if !(self.f_min_hz > 0.0 && self.f_min_hz < self.f_max_hz) {
            return bad("f_min_hz", self.f_min_hz, "must be > 0 and below f_max_hz");
        }
        // The top scale's kept band, up to |sω − ω0| = SPECTRAL_HALF_WIDTH, must lie below the
        // Nyquist frequency: a wavelet cut there rings past the support the stream keeps.
        let band_top_hz =
            self.f_max_hz * (self.omega0 + SPECTRAL_HALF_WIDTH) * fourier_factor(self.omega0)
                / (2.0 * PI);
        if band_top_hz > 0.5 * self.sample_rate_hz {
            return bad(
                "f_max_hz",
                self.f_max_hz,
                "its Morlet band (to f_max_hz·(ω0 + 5)·λ/2π, 1.81 × f_max_hz at ω0 = 6) must \
                 stay below the Nyquist frequency, sample_rate_hz / 2",
            );
        }
        let s_max = 1.0 / (self.f_min_hz * fourier_factor(self.omega0));
        if 2.0 * (SUPPORT_SCALES * s_max * self.sample_rate_hz).ceil() >= FFT_LEN as f64 * 0.75 {
            return bad(
                "f_min_hz",
                self.f_min_hz,
                "too low for the streaming transform's block length",
            );
        }
        if self.scales < 2 || self.scales > 1024 {
            return bad("scales", self.scales as f64, "must be within 2..=1024");
        }
        if self.columns < 2 || self.columns > 4096 {
            return bad("columns", self.columns as f64, "must be within 2..=4096");
        }
        if !(self.window_m > 0.0 && self.hop_m > 0.0 && self.hop_m <= self.window_m) {
            return bad(
                "hop_m",
                self.hop_m,
                "window_m and hop_m must be > 0 with hop_m <= window_m",
            );
        }
        let per_hop = self.hop_m / self.column_m();
        if (per_hop - per_hop.round()).abs() > 1e-9 {
            return bad(
                "hop_m",
                self.hop_m,
                "must be a whole number of columns (window_m / columns)",
            );
        }
        if !(self.log_floor_m2ps4 > 0.0 && self.log_scale > 0.0) {
            return bad(
                "log_scale",
                self.log_scale,
                "log_floor_m2ps4 and log_scale must be > 0",
            );
        }
        Ok(())
    }

    /// Width of one distance column.
    pub fn column_m(&self) -> f64 {
        self.window_m / self.columns as f64
    }

    /// Fourier frequency of each row.
    pub fn frequencies_hz(&self) -> Vec<f64> {
        let n = self.scales;
        (0..n)
            .map(|i| {
                self.f_min_hz * (self.f_max_hz / self.f_min_hz).powf(i as f64 / (n - 1) as f64)
            })
            .collect()
    }

    /// The canonical text the hash is taken of (fixed field order and number format).
    pub fn canonical(&self) -> String {
        format!(
            "axlewatch-features/1 morlet omega0={:e} f_min_hz={:e} f_max_hz={:e} scales={} sample_rate_hz={:e} \
             window_m={:e} hop_m={:e} columns={} log_floor={:e} log_offset={:e} log_scale={:e} column=mean-power",
            self.omega0,
            self.f_min_hz,
            self.f_max_hz,
            self.scales,
            self.sample_rate_hz,
            self.window_m,
            self.hop_m,
            self.columns,
            self.log_floor_m2ps4,
            self.log_offset,
            self.log_scale
        )
    }

    /// Stable hash of the configuration: first 16 hex digits of SHA-256 of [`Self::canonical`].
    pub fn hash(&self) -> String {
        use sha2::{Digest, Sha256};
        let d = Sha256::digest(self.canonical().as_bytes());
        d.iter().take(8).map(|b| format!("{b:02x}")).collect()
    }

    /// The feature value of a mean power.
    pub fn feature(&self, mean_power_m2ps4: f64) -> f32 {
        (((mean_power_m2ps4 + self.log_floor_m2ps4).log10() - self.log_offset) / self.log_scale)
            as f32
    }
}

/// λ: Fourier period per scale of the Morlet wavelet.
pub fn fourier_factor(omega0: f64) -> f64 {
    4.0 * PI / (omega0 + (2.0 + omega0 * omega0).sqrt())
}

fn psi_hat(s: f64, w: f64, omega0: f64, dt: f64) -> f64 {
    if w <= 0.0 {
        return 0.0;
    }
    (2.0 * PI * s / dt).sqrt() * PI.powf(-0.25) * (-0.5 * (s * w - omega0).powi(2)).exp()
}

/// Whole-record wavelet power `[scale][sample]` (the reference the stream must equal).
pub fn batch_power(x: &[f64], cfg: &FeatureConfig) -> Vec<Vec<f64>> {
    let n = x.len();
    let nfft = n.next_power_of_two() * 2;
    let dt = 1.0 / cfg.sample_rate_hz;
    let mut planner = FftPlanner::<f64>::new();
    let fwd = planner.plan_fft_forward(nfft);
    let inv = planner.plan_fft_inverse(nfft);
    let mut xf: Vec<Complex<f64>> = (0..nfft)
        .map(|i| Complex::new(if i < n { x[i] } else { 0.0 }, 0.0))
        .collect();
    fwd.process(&mut xf);
    let lambda = fourier_factor(cfg.omega0);
    cfg.frequencies_hz()
        .iter()
        .map(|&f| {
            let s = 1.0 / (f * lambda);
            let mut buf: Vec<Complex<f64>> = (0..nfft)
                .map(|k| {
                    let w = if k <= nfft / 2 {
                        2.0 * PI * k as f64 / (nfft as f64 * dt)
                    } else {
                        0.0
                    };
                    xf[k] * psi_hat(s, w, cfg.omega0, dt)
                })
                .collect();
            inv.process(&mut buf);
            let norm = 1.0 / (nfft as f64).powi(2);
            buf[..n].iter().map(|c| c.norm_sqr() * norm).collect()
        })
        .collect()
}

mod rate_group;
mod stream;
pub use stream::{PowerSink, StreamingWps};

#[cfg(test)]
mod tests;
