//! The streaming transform ([`StreamingWps`]): overlap-save blocks, tiers of shorter frames
//! for the higher scales, per-scale short inverse transforms at a reduced rate, and the power
//! summed over runs of samples for a [`PowerSink`]; see the parent module for the method.

#[cfg(target_arch = "x86_64")]
use super::rate_group::interleave_avx2;
use super::rate_group::{interleave, RateGroup, LANES, RUN_CHUNK};
use super::*;
struct Scale {
    lo: usize,
    weights: Vec<f32>,
    m: usize,
    ifft: Arc<dyn Fft<f32>>,
}

/// A frame length and the scales transformed in frames of it. The lowest scales need the
/// longest frames (their wavelet spans thousands of samples), which set the block; the high
/// scales' short wavelets are transformed in shorter frames inside the same block, so that
/// their inverse transforms are not spent on a wide wrap-around margin they do not need.
pub(super) struct Tier {
    pub(super) len: usize,
    pub(super) fwd: Arc<dyn Fft<f32>>,
    /// Start of each frame in the block's history (the first tier: one frame, at 0).
    pub(super) offsets: Vec<usize>,
    /// Positions in the history assigned to each frame: frame i gives bounds[i]..bounds[i+1].
    pub(super) bounds: Vec<usize>,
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
    pub(super) avx2: bool,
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
    pub(super) fn with_phase(mut self, phase: usize) -> StreamingWps {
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
    pub(super) fn exact_at(&self, scale: usize, sample: u64) -> bool {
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
