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

struct Scale {
    lo: usize,
    weights: Vec<f32>,
    m: usize,
    ifft: Arc<dyn Fft<f32>>,
}

/// Runs summed per pass over the groups (their rows: 139 KB at 128 scales, in L2).
const RUN_CHUNK: usize = 256;

/// Scales interleaved per point in a group: eight f32, one AVX register (two SSE2 ones).
const LANES: usize = 8;

/// A frame length and the scales transformed in frames of it. The lowest scales need the
/// longest frames (their wavelet spans thousands of samples), which set the block; the high
/// scales' short wavelets are transformed in shorter frames inside the same block, so that
/// their inverse transforms are not spent on a wide wrap-around margin they do not need.
struct Tier {
    len: usize,
    fwd: Arc<dyn Fft<f32>>,
    /// Start of each frame in the block's history (the first tier: one frame, at 0).
    offsets: Vec<usize>,
    /// Positions in the history assigned to each frame: frame i gives bounds[i]..bounds[i+1].
    bounds: Vec<usize>,
}

/// Frame lengths of the tiers after the first. A scale goes to the shortest of them that
/// leaves at least [`TIER_MIN_SHARE`] of its frame to outputs once the scale's support is
/// kept out on both sides (measured, `benches/wps.rs`: 6144 and 2048 beat one tier of 3072,
/// 4096, 6144 or 12288 and the pairs 6144+1536, 6144+3072, 12288+3072).
const TIER_LENS: [usize; 2] = [6144, 2048];
/// See [`TIER_LENS`].
const TIER_MIN_SHARE: f64 = 0.93;
/// The most of the block given up to fit a tier's frames to it.
const BLOCK_GIVE: f64 = 0.05;

/// Up to [`LANES`] consecutive scales of one tier with the same reduced rate. Their power is
/// interleaved, `[point][lane]`, so that summing a run adds whole points of them at once (no
/// transpose of a `[scale][sample]` block), and a group's points stay small enough for the
/// cache.
struct RateGroup {
    first: usize,
    count: usize,
    tier: usize,
    /// Samples per reduced-rate point (the frame length over the scales' IFFT length).
    step: usize,
    /// Per frame of the tier: power at the frame's reduced-rate points −1..=m+1, point p at
    /// index p + 1 (the transform is circular: point −1 is point m − 1, m is 0, m + 1 is 1).
    /// Lanes past `count` stay zero.
    power: Vec<Vec<[f32; LANES]>>,
    /// Sums of the cubic (Catmull–Rom) interpolation weights of points j−1, j, j+1, j+2
    /// over the samples 0..q after point j, q = 0..=step: a run's power is a sum of weighted
    /// points, never sample by sample. In f64: a run's weights are differences of them.
    cum_weights: Vec<[f64; 4]>,
}

/// `rows` (`[lane][point]`, [`LANES`] rows of `out.len()` points) into `out` (`[point][lane]`),
/// from point `from` on.
#[inline(always)]
fn interleave(rows: &[f32], out: &mut [[f32; LANES]], from: usize) {
    let count = out.len();
    for (p, point) in out.iter_mut().enumerate().skip(from) {
        *point = std::array::from_fn(|k| rows[k * count + p]);
    }
}

/// [`interleave`] (from point 0) eight points at a time, an 8 × 8 transpose in AVX registers (the compiler
/// makes the plain loop a store per value, which was an eighth of the whole transform's time).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn interleave_avx2(rows: &[f32], out: &mut [[f32; LANES]]) {
    use std::arch::x86_64::*;
    let count = out.len();
    let whole = count / LANES * LANES;
    for p0 in (0..whole).step_by(LANES) {
        let r: [__m256; LANES] = std::array::from_fn(|k| {
            let lane = &rows[k * count + p0..k * count + p0 + LANES];
            // SAFETY: `lane` holds eight f32; the load needs no alignment.
            unsafe { _mm256_loadu_ps(lane.as_ptr()) }
        });
        let t = [
            _mm256_unpacklo_ps(r[0], r[1]),
            _mm256_unpackhi_ps(r[0], r[1]),
            _mm256_unpacklo_ps(r[2], r[3]),
            _mm256_unpackhi_ps(r[2], r[3]),
            _mm256_unpacklo_ps(r[4], r[5]),
            _mm256_unpackhi_ps(r[4], r[5]),
            _mm256_unpacklo_ps(r[6], r[7]),
            _mm256_unpackhi_ps(r[6], r[7]),
        ];
        // u[i]: lanes 0..4 of points i (low half) and i + 4 (high half); v[i]: lanes 4..8.
        let u = [
            _mm256_shuffle_ps::<0x44>(t[0], t[2]),
            _mm256_shuffle_ps::<0xEE>(t[0], t[2]),
            _mm256_shuffle_ps::<0x44>(t[1], t[3]),
            _mm256_shuffle_ps::<0xEE>(t[1], t[3]),
        ];
        let v = [
            _mm256_shuffle_ps::<0x44>(t[4], t[6]),
            _mm256_shuffle_ps::<0xEE>(t[4], t[6]),
            _mm256_shuffle_ps::<0x44>(t[5], t[7]),
            _mm256_shuffle_ps::<0xEE>(t[5], t[7]),
        ];
        for i in 0..4 {
            let (lo, hi) = (
                _mm256_permute2f128_ps::<0x20>(u[i], v[i]),
                _mm256_permute2f128_ps::<0x31>(u[i], v[i]),
            );
            // SAFETY: points p0 + i and p0 + i + 4 are within `out` (p0 + 8 <= whole); a point
            // is eight f32; the store needs no alignment.
            unsafe {
                _mm256_storeu_ps(out[p0 + i].as_mut_ptr(), lo);
                _mm256_storeu_ps(out[p0 + i + 4].as_mut_ptr(), hi);
            }
        }
    }
    interleave(rows, out, whole);
}

/// `acc += w · point`, lane by lane.
#[inline(always)]
fn add_point(acc: &mut [f32; LANES], point: &[f32; LANES], w: f32) {
    for (o, &v) in acc.iter_mut().zip(point) {
        *o += w * v;
    }
}

impl RateGroup {
    /// Adds the power of the frame positions `a..b` of `points`, summed, to `acc`.
    #[inline(always)]
    fn add_run(&self, points: &[[f32; LANES]], a: usize, b: usize, acc: &mut [f32; LANES]) {
        if self.step == 1 {
            for pt in &points[a + 1..b + 1] {
                for (o, &v) in acc.iter_mut().zip(pt) {
                    *o += v;
                }
            }
            return;
        }
        // Segment j (samples j·step.. of the frame) weighs points j−1..=j+2 (indices j..j+4):
        // the weights of a run's segments are added per point, and each point is multiplied
        // once, when the segments have moved past it (a run of k segments: k + 3 points
        // instead of 4k).
        let mut j = a / self.step;
        let mut pos = a;
        let mut w = [0.0f64; 4];
        while pos < b {
            let base = j * self.step;
            let end = (base + self.step).min(b);
            let (lo, hi) = (&self.cum_weights[pos - base], &self.cum_weights[end - base]);
            for ((w, hi), lo) in w.iter_mut().zip(hi).zip(lo) {
                *w += hi - lo;
            }
            pos = end;
            if pos < b {
                add_point(acc, &points[j], w[0] as f32);
                w = [w[1], w[2], w[3], 0.0];
                j += 1;
            }
        }
        for (pt, w) in points[j..j + 4].iter().zip(w) {
            add_point(acc, pt, w as f32);
        }
    }

    /// The power of the history positions `a..b` (within the tier's frame `frame`'s share or
    /// beyond it), summed, per lane.
    #[inline(always)]
    fn run_sum(&self, tier: &Tier, mut frame: usize, mut a: usize, b: usize) -> [f32; LANES] {
        let mut acc = [0.0f32; LANES];
        while a < b {
            let end = b.min(tier.bounds[frame + 1]);
            let off = tier.offsets[frame];
            self.add_run(&self.power[frame], a - off, end - off, &mut acc);
            a = end;
            frame += 1;
        }
        acc
    }
}

/// Where a transform's outputs go. Each time a stretch of samples has its power, the sink
/// cuts it into runs (consecutive samples it wants summed: those of one distance column) and
/// then receives each run's power summed per scale. Summing runs from the reduced-rate points
/// costs a few operations per run and scale instead of an interpolation per sample.
pub trait PowerSink {
    /// Samples `first..first + count` have their power: append the lengths of the runs they
    /// make, in order (each ≥ 1, summing to `count`).
    fn runs(&mut self, first: u64, count: usize, runs: &mut Vec<usize>);
    /// The next run's power, summed over its samples, per scale.
    fn power(&mut self, sums: &[f32]);
}

/// Every sample a run of its own: `out(sample, power)`.
struct PerSample<F> {
    out: F,
    next: u64,
}

impl<F: FnMut(u64, &[f32])> PowerSink for PerSample<F> {
    fn runs(&mut self, first: u64, count: usize, runs: &mut Vec<usize>) {
        self.next = first;
        runs.extend(std::iter::repeat_n(1, count));
    }

    fn power(&mut self, sums: &[f32]) {
        (self.out)(self.next, sums);
        self.next += 1;
    }
}

/// Passes on only the samples before `end` (the zero padding of a flush is not output).
struct Until<'a, S> {
    inner: &'a mut S,
    end: u64,
    /// Runs of the inner sink still to come in the current stretch.
    inner_runs: usize,
}

impl<S: PowerSink> PowerSink for Until<'_, S> {
    fn runs(&mut self, first: u64, count: usize, runs: &mut Vec<usize>) {
        let keep = (self.end.saturating_sub(first) as usize).min(count);
        let before = runs.len();
        if keep > 0 {
            self.inner.runs(first, keep, runs);
        }
        self.inner_runs = runs.len() - before;
        if keep < count {
            runs.push(count - keep);
        }
    }

    fn power(&mut self, sums: &[f32]) {
        if self.inner_runs > 0 {
            self.inner_runs -= 1;
            self.inner.power(sums);
        }
    }
}

/// Streaming wavelet power of one channel.
pub struct StreamingWps {
    scales: Vec<Scale>,
    tiers: Vec<Tier>,
    groups: Vec<RateGroup>,
    half: usize,
    block: usize,
    history: Vec<f64>,
    filled: usize,
    spectrum: Vec<Complex<f32>>,
    /// One scale's bins and then its inverse transform (the longest scale's length).
    buf: Vec<Complex<f32>>,
    scratch: Vec<Complex<f32>>,
    /// One group's power points of one frame, scale by scale (`[lane][point]`), before they
    /// are interleaved into the group's `[point][lane]` array.
    lane_rows: Vec<f32>,
    /// Global index of the next output sample to emit.
    next_out: i64,
    /// Global index of the next input sample.
    next_in: u64,
    /// Power of up to [`RUN_CHUNK`] runs, `[run][scale]`, each row padded by [`LANES`].
    rows: Vec<f32>,
    /// Run lengths of the current block, from the sink.
    runs: Vec<usize>,
    /// Whether the CPU has AVX2 ([`StreamingWps::process_avx2`]).
    #[cfg(target_arch = "x86_64")]
    avx2: bool,
    /// Samples the first block is short of a whole one.
    #[cfg(test)]
    phase: usize,
}

/// The wavelet support of a scale of Fourier frequency `f_hz` on each side of an output
/// sample, in samples.
fn support_samples(cfg: &FeatureConfig, f_hz: f64) -> usize {
    (SUPPORT_SCALES / (f_hz * fourier_factor(cfg.omega0)) * cfg.sample_rate_hz).ceil() as usize
}

/// The wavelet support kept on each side of an output sample, in samples (largest scale).
fn half_support(cfg: &FeatureConfig) -> usize {
    support_samples(cfg, cfg.frequencies_hz()[0])
}

/// The smallest length ≥ `need` of the form 2^a·3^b that divides `n` (`n` if none).
fn ifft_len(need: usize, n: usize) -> usize {
    let mut best = n;
    let mut p3 = 1;
    while p3 <= n {
        let mut m = p3;
        while m <= n {
            if m >= need && n.is_multiple_of(m) && m < best {
                best = m;
            }
            m *= 2;
        }
        p3 *= 3;
    }
    best
}

impl StreamingWps {
    /// Transform `index` of `count` (e.g. the channels of one car): their blocks end evenly
    /// spread over a block's time, so their windows reach the classifier in `count` small
    /// bursts instead of one large one. See `StreamingWps::with_phase`.
    pub fn staggered(cfg: &FeatureConfig, index: usize, count: usize) -> StreamingWps {
        let w = StreamingWps::new(cfg);
        let count = count.max(1);
        let phase = index % count * w.block / count;
        w.with_phase(phase)
    }

    /// This transform with its first block `phase` samples shorter (modulo the block length):
    /// its blocks end `phase` samples earlier than those of [`StreamingWps::new`]. The output is
    /// the same transform; only the grid of the interpolated scales moves. Channels given
    /// different phases finish their blocks at different moments, so their windows do not
    /// all reach the classifier in one burst (which would make the last wait for all others).
    /// The history is zeros: `phase` zero samples before the start, as the batch transform's
    /// padding has.
    fn with_phase(mut self, phase: usize) -> StreamingWps {
        self.filled = phase % self.block;
        #[cfg(test)]
        {
            self.phase = self.filled;
        }
        self
    }

    /// A transform for a validated configuration.
    pub fn new(cfg: &FeatureConfig) -> StreamingWps {
        let n = FFT_LEN;
        let dt = 1.0 / cfg.sample_rate_hz;
        let lambda = fourier_factor(cfg.omega0);
        let freqs = cfg.frequencies_hz();
        let mut planner = FftPlanner::<f32>::new();
        // Each scale's tier: the shortest frame that leaves TIER_MIN_SHARE of its length to the
        // outputs once the scale's support is kept out on both sides.
        let frame_lens: Vec<usize> = freqs
            .iter()
            .map(|&f| {
                let need = support_samples(cfg, f) as f64;
                TIER_LENS
                    .into_iter()
                    .filter(|&l| l < n && 2.0 * need <= (1.0 - TIER_MIN_SHARE) * l as f64)
                    .min()
                    .unwrap_or(n)
            })
            .collect();
        // The tiers: the whole frame, then the shorter lengths some scale uses (one no scale
        // uses would have its frames transformed for nothing).
        let lens: Vec<usize> = std::iter::once(n)
            .chain(TIER_LENS.into_iter().filter(|l| frame_lens.contains(l)))
            .collect();
        let scale_tiers: Vec<usize> = frame_lens
            .iter()
            .map(|l| lens.iter().position(|x| x == l).unwrap_or(0))
            .collect();
        let scales: Vec<Scale> = freqs
            .iter()
            .zip(&scale_tiers)
            .map(|(&f, &t)| {
                let len = lens[t];
                let dw = 2.0 * PI / (len as f64 * dt);
                let s = 1.0 / (f * lambda);
                let lo = (((cfg.omega0 - SPECTRAL_HALF_WIDTH) / s / dw)
                    .floor()
                    .max(1.0)) as usize;
                let hi =
                    (((cfg.omega0 + SPECTRAL_HALF_WIDTH) / s / dw).ceil() as usize).min(len / 2);
                let weights: Vec<f32> = (lo..=hi)
                    .map(|k| psi_hat(s, k as f64 * dw, cfg.omega0, dt) as f32)
                    .collect();
                let m = ifft_len(OVERSAMPLE * weights.len(), len);
                Scale {
                    lo,
                    weights,
                    m,
                    ifft: planner.plan_fft_inverse(m),
                }
            })
            .collect();
        // Kept out of a tier's share on each side: the support of its scales and two of their
        // reduced-rate points (the cubic reaches that far).
        let mut margins: Vec<usize> = (0..lens.len())
            .map(|t| {
                (0..freqs.len())
                    .filter(|&k| scale_tiers[k] == t)
                    .map(|k| support_samples(cfg, freqs[k]) + 2 * lens[t] / scales[k].m)
                    .max()
                    .unwrap_or(0)
            })
            .collect();
        // The first tier's margin, the block's, is the lowest scale's support (the overlap-save
        // margin of the whole block), or a shorter frame's margin where that is wider (a band of
        // high scales only, whose lowest scale is in a short frame too).
        let half = margins[1..]
            .iter()
            .copied()
            .fold(half_support(cfg), usize::max);
        margins[0] = half;
        // The block is shortened (by at most BLOCK_GIVE) where that makes it a whole number of
        // a shorter tier's shares: a frame more for a few samples would cost a whole frame.
        let mut block = n - 2 * half;
        for t in 1..lens.len() {
            let share = lens[t] - 2 * margins[t];
            let whole = (block / share).max(1) * share;
            if whole <= block && whole as f64 >= (1.0 - BLOCK_GIVE) * block as f64 {
                block = whole;
            }
        }
        let tiers: Vec<Tier> = lens
            .iter()
            .zip(&margins)
            .map(|(&len, &margin)| {
                debug_assert!(margin <= half, "a tier's margin fits the block's");
                let share = (len - 2 * margin).min(block);
                let frames = block.div_ceil(share);
                let offsets: Vec<usize> = (0..frames)
                    .map(|i| half + (i * share).min(block - share) - margin)
                    .collect();
                let mut bounds: Vec<usize> = (0..frames).map(|i| half + i * share).collect();
                bounds.push(half + block);
                Tier {
                    len,
                    fwd: planner.plan_fft_forward(len),
                    offsets,
                    bounds,
                }
            })
            .collect();
        let mut groups: Vec<RateGroup> = Vec::new();
        for (k, (sc, &t)) in scales.iter().zip(&scale_tiers).enumerate() {
            let step = lens[t] / sc.m;
            match groups.last_mut() {
                Some(g) if g.tier == t && g.step == step && g.count < LANES => g.count += 1,
                _ => groups.push(RateGroup {
                    first: k,
                    count: 1,
                    tier: t,
                    step,
                    power: Vec::new(),
                    cum_weights: Vec::new(),
                }),
            }
        }
        for g in &mut groups {
            let frames = tiers[g.tier].offsets.len();
            g.power = vec![vec![[0.0; LANES]; lens[g.tier] / g.step + 3]; frames];
            let mut cum = [0.0f64; 4];
            g.cum_weights = vec![cum];
            for q in 0..g.step {
                let u = q as f64 / g.step as f64;
                let (u2, u3) = (u * u, u * u * u);
                let w = [
                    0.5 * (-u3 + 2.0 * u2 - u),
                    0.5 * (3.0 * u3 - 5.0 * u2 + 2.0),
                    0.5 * (-3.0 * u3 + 4.0 * u2 + u),
                    0.5 * (u3 - u2),
                ];
                for (c, w) in cum.iter_mut().zip(w) {
                    *c += w;
                }
                g.cum_weights.push(cum);
            }
        }
        let longest = scales.iter().map(|sc| sc.m).max().unwrap_or(1);
        StreamingWps {
            scales,
            tiers,
            groups,
            half,
            block,
            history: vec![0.0; n],
            filled: 0,
            #[cfg(test)]
            phase: 0,
            spectrum: vec![Complex::new(0.0f32, 0.0); n],
            buf: vec![Complex::new(0.0f32, 0.0); longest],
            scratch: Vec::new(),
            lane_rows: vec![0.0; LANES * (longest + 3)],
            next_out: 0,
            next_in: 0,
            rows: vec![0.0; RUN_CHUNK * (freqs.len() + LANES)],
            runs: Vec::new(),
            #[cfg(target_arch = "x86_64")]
            avx2: std::arch::is_x86_feature_detected!("avx2"),
        }
    }

    /// Samples between an input sample and its output (the wavelet's half support).
    pub fn delay_samples(&self) -> usize {
        self.half
    }

    /// Feeds samples; calls `out(sample_index, power_per_scale)` for every sample whose
    /// power is complete, in order.
    pub fn push(&mut self, x: &[f64], out: &mut impl FnMut(u64, &[f32])) {
        self.push_runs(x, &mut PerSample { out, next: 0 });
    }

    /// Ends the stream: feeds zero padding until every pushed sample has had its output.
    pub fn flush(&mut self, out: &mut impl FnMut(u64, &[f32])) {
        self.flush_runs(&mut PerSample { out, next: 0 });
    }

    /// Feeds samples; every stretch of samples whose power is complete goes to `sink`, in
    /// order, as runs of the sink's choosing.
    pub fn push_runs(&mut self, x: &[f64], sink: &mut impl PowerSink) {
        for &v in x {
            let n = FFT_LEN;
            self.history[n - self.block + self.filled] = v;
            self.filled += 1;
            self.next_in += 1;
            if self.filled == self.block {
                self.process(sink);
                self.history.copy_within(self.block.., 0);
                self.filled = 0;
            }
        }
    }

    /// Ends the stream of [`StreamingWps::push_runs`]: feeds zero padding until every
    /// pushed sample has gone to `sink`.
    pub fn flush_runs(&mut self, sink: &mut impl PowerSink) {
        let end = self.next_in;
        let zeros = vec![0.0; self.block];
        let mut until = Until {
            inner: sink,
            end,
            inner_runs: 0,
        };
        while self.next_out < end as i64 {
            let need = self.block - self.filled;
            self.push_runs(&zeros[..need], &mut until);
        }
    }

    fn process(&mut self, sink: &mut impl PowerSink) {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: the CPU has AVX2 (detected in `new`).
            return unsafe { self.process_avx2(sink) };
        }
        self.process_on_any_cpu::<false>(sink);
    }

    /// [`Self::process`] compiled for AVX2: its loops (the bins' weighting, the power points,
    /// the run sums, all on eight lanes) take half the instructions of the SSE2 baseline.
    /// The same operations in the same order, so the same output to the bit (nothing is fused
    /// into FMAs).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn process_avx2(&mut self, sink: &mut impl PowerSink) {
        self.process_on_any_cpu::<true>(sink);
    }

    /// The block processing; `AVX2`: inlined into [`Self::process_avx2`] (which may call AVX2
    /// code).
    #[inline(always)]
    fn process_on_any_cpu<const AVX2: bool>(&mut self, sink: &mut impl PowerSink) {
        let n = FFT_LEN;
        for (t, tier) in self.tiers.iter().enumerate() {
            let len = tier.len;
            let norm = 1.0 / (len as f32).powi(2);
            for (frame, (&off, share)) in
                tier.offsets.iter().zip(tier.bounds.windows(2)).enumerate()
            {
                let spectrum = &mut self.spectrum[..len];
                for (c, &v) in spectrum.iter_mut().zip(&self.history[off..off + len]) {
                    *c = Complex::new(v as f32, 0.0);
                }
                tier.fwd.process(spectrum);
                // The frame positions whose outputs this frame gives.
                let (first_pos, last_pos) = (share[0] - off, share[1] - 1 - off);
                // Scale by scale through one buffer, which stays in cache: its bins, shifted
                // down to 0 (the output comes out demodulated, its magnitude unchanged; m ≥ the
                // bin span, so nothing wraps), inverse-transformed, and its power at the
                // reduced-rate points those outputs need (from the one before the first to the
                // second after the last) in a row of its own; the group's rows are then
                // interleaved into its `[point][lane]` array.
                for grp in self.groups.iter_mut().filter(|g| g.tier == t) {
                    let m = len / grp.step;
                    // Point p at index p + 1 of `power`, p from i0 − 1.
                    let (i0, i1) = (first_pos / grp.step, last_pos / grp.step + 3);
                    let count = i1 - i0 + 1;
                    let rows = &mut self.lane_rows[..LANES * count];
                    for (row, sc) in rows
                        .chunks_exact_mut(count)
                        .zip(&self.scales[grp.first..grp.first + grp.count])
                    {
                        let span = sc.weights.len();
                        let buf = &mut self.buf[..m];
                        let bins = &self.spectrum[sc.lo..sc.lo + span];
                        for ((b, &x), &w) in buf[..span].iter_mut().zip(bins).zip(&sc.weights) {
                            *b = x * w;
                        }
                        buf[span..].fill(Complex::new(0.0, 0.0));
                        if self.scratch.len() < sc.ifft.get_inplace_scratch_len() {
                            self.scratch
                                .resize(sc.ifft.get_inplace_scratch_len(), Complex::new(0.0, 0.0));
                        }
                        sc.ifft.process_with_scratch(buf, &mut self.scratch);
                        if i0 >= 1 && i1 <= m {
                            // No wrap-around (every block but those of an unusual configuration).
                            for (o, z) in row.iter_mut().zip(&buf[i0 - 1..i1]) {
                                *o = z.norm_sqr() * norm;
                            }
                        } else {
                            for (o, i) in row.iter_mut().zip(i0..) {
                                *o = buf[(i + m - 1) % m].norm_sqr() * norm;
                            }
                        }
                    }
                    rows[grp.count * count..].fill(0.0);
                    let points = &mut grp.power[frame][i0..=i1];
                    #[cfg(target_arch = "x86_64")]
                    if AVX2 {
                        // SAFETY: AVX2 is true only inside `process_avx2`, run when the CPU
                        // has AVX2.
                        unsafe { interleave_avx2(rows, points) };
                        continue;
                    }
                    interleave(rows, points, 0);
                }
            }
        }
        // history[0] holds global sample next_in − N; positions half..half+block are valid,
        // those before the stream's start (g < 0) are not output.
        let g0 = self.next_in as i64 - n as i64;
        let skip = (-(g0 + self.half as i64)).clamp(0, self.block as i64) as usize;
        let (first, count) = (self.half + skip, self.block - skip);
        if count > 0 {
            let mut runs = std::mem::take(&mut self.runs);
            runs.clear();
            sink.runs((g0 + first as i64) as u64, count, &mut runs);
            debug_assert_eq!(runs.iter().sum::<usize>(), count, "runs cover the stretch");
            // Group by group over a chunk of runs, each group's points and weights staying in
            // cache, into `rows` (`[run][scale]`); then the chunk's rows go to the sink.
            let nsc = self.scales.len();
            let stride = nsc + LANES;
            let end = first + count;
            let mut a = first;
            for chunk in runs.chunks(RUN_CHUNK) {
                for grp in &self.groups {
                    let tier = &self.tiers[grp.tier];
                    // Runs come in order: the frame holding a run's start only moves on.
                    let mut frame = 0;
                    let mut ra = a;
                    for (row, &len) in self.rows.chunks_exact_mut(stride).zip(chunk) {
                        let rb = (ra + len).min(end);
                        while ra >= tier.bounds[frame + 1] {
                            frame += 1;
                        }
                        let sums = grp.run_sum(tier, frame, ra, rb);
                        // Clamped at 0: the cubic may undershoot near a zero of power. All
                        // lanes are stored (one vector store); those past `count` fall on the
                        // next group's scales, written after, or on the row's padding.
                        for (o, &v) in row[grp.first..grp.first + LANES].iter_mut().zip(&sums) {
                            *o = v.max(0.0);
                        }
                        ra = rb;
                    }
                }
                for (row, &len) in self.rows.chunks_exact(stride).zip(chunk) {
                    sink.power(&row[..nsc]);
                    a = (a + len).min(end);
                }
            }
            self.runs = runs;
        }
        self.next_out = g0 + (self.half + self.block) as i64;
    }

    /// Whether the output of `sample` at `scale` is computed directly (not interpolated).
    #[cfg(test)]
    fn exact_at(&self, scale: usize, sample: u64) -> bool {
        let phase = self.phase as i64;
        // The block whose valid positions half..half + block hold the sample.
        let b = (sample as i64 + FFT_LEN as i64 + phase - self.half as i64) / self.block as i64;
        let pos = (sample as i64 - (b * self.block as i64 - phase - FFT_LEN as i64)) as usize;
        let grp = self
            .groups
            .iter()
            .find(|g| (g.first..g.first + g.count).contains(&scale))
            .expect("every scale is in a group");
        let tier = &self.tiers[grp.tier];
        let frame = tier
            .bounds
            .windows(2)
            .position(|w| pos < w[1])
            .expect("the sample is in the block");
        (pos - tier.offsets[frame]).is_multiple_of(grp.step)
    }
}

#[cfg(test)]
mod tests {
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
            .map(|_| {
                2.0 * (-2.0 * uniform().max(1e-300).ln()).sqrt() * (2.0 * PI * uniform()).cos()
            })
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
}
