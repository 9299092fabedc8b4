//! A rate group: up to [`LANES`] consecutive scales of one tier that share a reduced rate,
//! their power interleaved point by point so that a run's power is summed for all of them at
//! once (SIMD-friendly, with an AVX2 transpose where the CPU has it).

use super::stream::Tier;

/// Runs summed per pass over the groups (their rows: 139 KB at 128 scales, in L2).
pub(super) const RUN_CHUNK: usize = 256;

/// Scales interleaved per point in a group: eight f32, one AVX register (two SSE2 ones).
pub(super) const LANES: usize = 8;

/// Up to [`LANES`] consecutive scales of one tier with the same reduced rate. Their power is
/// interleaved, `[point][lane]`, so that summing a run adds whole points of them at once (no
/// transpose of a `[scale][sample]` block), and a group's points stay small enough for the
/// cache.
pub(super) struct RateGroup {
    pub(super) first: usize,
    pub(super) count: usize,
    pub(super) tier: usize,
    /// Samples per reduced-rate point (the frame length over the scales' IFFT length).
    pub(super) step: usize,
    /// Per frame of the tier: power at the frame's reduced-rate points −1..=m+1, point p at
    /// index p + 1 (the transform is circular: point −1 is point m − 1, m is 0, m + 1 is 1).
    /// Lanes past `count` stay zero.
    pub(super) power: Vec<Vec<[f32; LANES]>>,
    /// Sums of the cubic (Catmull–Rom) interpolation weights of points j−1, j, j+1, j+2
    /// over the samples 0..q after point j, q = 0..=step: a run's power is a sum of weighted
    /// points, never sample by sample. In f64: a run's weights are differences of them.
    pub(super) cum_weights: Vec<[f64; 4]>,
}

/// `rows` (`[lane][point]`, [`LANES`] rows of `out.len()` points) into `out` (`[point][lane]`),
/// from point `from` on.
#[inline(always)]
pub(super) fn interleave(rows: &[f32], out: &mut [[f32; LANES]], from: usize) {
    let count = out.len();
    for (p, point) in out.iter_mut().enumerate().skip(from) {
        *point = std::array::from_fn(|k| rows[k * count + p]);
    }
}

/// [`interleave`] (from point 0) eight points at a time, an 8 × 8 transpose in AVX registers (the compiler
/// makes the plain loop a store per value, which was an eighth of the whole transform's time).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(super) fn interleave_avx2(rows: &[f32], out: &mut [[f32; LANES]]) {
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
pub(super) fn add_point(acc: &mut [f32; LANES], point: &[f32; LANES], w: f32) {
    for (o, &v) in acc.iter_mut().zip(point) {
        *o += w * v;
    }
}

impl RateGroup {
    /// Adds the power of the frame positions `a..b` of `points`, summed, to `acc`.
    #[inline(always)]
    pub(super) fn add_run(
        &self,
        points: &[[f32; LANES]],
        a: usize,
        b: usize,
        acc: &mut [f32; LANES],
    ) {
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
    pub(super) fn run_sum(
        &self,
        tier: &Tier,
        mut frame: usize,
        mut a: usize,
        b: usize,
    ) -> [f32; LANES] {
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
