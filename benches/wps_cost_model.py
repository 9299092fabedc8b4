#!/usr/bin/env python3
"""Cost model of the streaming WPS (crates/signal/src/wps/), to see what a change of block layout could
buy before writing it. Per input sample it counts each scale's inverse FFT (m·log2 m) and the
power points it turns out (m), divided by the samples a block yields (n − 2·half support),
plus the forward FFT, weighted by the profile of the column-sum bench (perf, docs/features.md:
~45% FFTs, ~25% power points and clearing, ~14% run sums, ~16% the rest, which no layout
changes). Prints the speed-up over the one 16384-point layout that crates/signal/src/wps/ had before its
frames of 6144 and 2048 points for the high scales (predicted ~1.27x with three lengths;
measured 1.32x, docs/features.md) for:
  - two or three block lengths (low scales in long blocks, high scales in short ones),
  - the spectral support cut at |sω − ω0| = 4.5 instead of 5.

    python3 benches/wps_cost_model.py
"""
import math

FS, OMEGA0, SUPPORT, HALF_WIDTH, OVERSAMPLE = 10240.0, 6.0, 5.0, 5.0, 3
LAMBDA = 4 * math.pi / (OMEGA0 + math.sqrt(2 + OMEGA0**2))
FREQS = [20.0 * 100.0 ** (i / 127) for i in range(128)]
# Today's layout: 705 m·log2 m units and 54 points per sample make ~45% and ~25% of the time.
FFT_UNIT, POINT_UNIT, FIXED = 0.45 / 705.1, 0.25 / 53.97, 0.30


def half_support(f_hz):
    return math.ceil(SUPPORT / (f_hz * LAMBDA) * FS)


def scale_cost(f_hz, n, half, half_width):
    dw = 2 * math.pi * FS / n
    s = 1 / (f_hz * LAMBDA)
    lo = max(1, math.floor((OMEGA0 - half_width) / s / dw))
    hi = min(n // 2, math.ceil((OMEGA0 + half_width) / s / dw))
    m = min(n, 1 << math.ceil(math.log2(OVERSAMPLE * (hi - lo + 1))))
    return (m * math.log2(m) * FFT_UNIT + m * POINT_UNIT) / (n - 2 * half)


def cost(tiers, half_width=HALF_WIDTH):
    """tiers: (block length, lowest frequency it takes); each scale goes to the tier with the
    highest lowest frequency not above it."""
    tiers = sorted(tiers, key=lambda t: t[1])
    total = FIXED
    for n, f_lo in tiers:
        block = n - 2 * half_support(f_lo)
        if block <= 0:
            return math.inf
        total += n * math.log2(n) * FFT_UNIT * 0.5 / block
    for f in FREQS:
        n, f_lo = [t for t in tiers if t[1] <= f][-1]
        total += scale_cost(f, n, half_support(f_lo), half_width)
    return total


def main():
    base = cost([(16384, 20.0)])
    two = min(
        ((cost([(16384, 20.0), (n, f)]), n, f) for n in (1024, 2048, 4096, 8192) for f in (100, 150, 200, 250, 320, 400, 500, 640, 800)),
    )
    three = min(
        (cost([(16384, 20.0), (n1, f1), (n2, f2)]), n1, f1, n2, f2)
        for n1 in (2048, 4096, 8192) for f1 in (60, 80, 100, 150, 200, 320)
        for n2 in (512, 1024, 2048) for f2 in (320, 500, 640, 800, 1000, 1300) if f2 > f1
    )
    print(f"two block lengths, best: {two[1]} points above {two[2]} Hz: {base / two[0]:.2f}x")
    print(f"three, best: {three[1]} above {three[2]} Hz, {three[3]} above {three[4]} Hz: {base / three[0]:.2f}x")
    print(f"spectral support 4.5 alone: {base / cost([(16384, 20.0)], 4.5):.2f}x")
    print(f"two block lengths and support 4.5: {base / cost([(16384, 20.0), (two[1], two[2])], 4.5):.2f}x")


if __name__ == "__main__":
    main()
