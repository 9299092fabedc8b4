#!/usr/bin/env python3
"""WPS throughput, side by side on one core, same signal and scales (128 log-spaced Morlet
scales, 20–2000 Hz, 10240 Hz input): axlewatch's streaming transform (cargo bench --bench wps)
vs fCWT (PyPI `fcwt`, built from source against libfftw3-dev; one thread) vs pycwt.
axlewatch is measured twice: every sample's power (what fCWT and pycwt output) and the power
summed per 0.025 m distance column at 33 m/s (what the windows need; 7.8 samples a column).

    pip install numpy pycwt fcwt   # fcwt needs: apt-get install libfftw3-dev
    python3 benches/wps_compare.py [seconds] [rounds, default 3]

Run with nothing else on the machine.
"""
import os
import re
import statistics
import subprocess
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
import numpy as np  # noqa: E402

FS = 10240.0
SECS = float(sys.argv[1]) if len(sys.argv) > 1 else 60.0
ROUNDS = int(sys.argv[2]) if len(sys.argv) > 2 else 3
FREQS = np.geomspace(20.0, 2000.0, 128)
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def signal(n):
    t = np.arange(n) / FS
    return np.sin(2 * np.pi * (40 * t + 20 * t * t)) + 0.3 * np.sin(2 * np.pi * 900 * t)


def ours():
    # WPS_BENCH_BIN: a built bench binary instead (e.g. an older commit's, for a before/after).
    binary = os.environ.get("WPS_BENCH_BIN")
    cmd = [binary, str(SECS)] if binary else ["cargo", "bench", "-q", "--bench", "wps", "--", str(SECS)]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=True).stdout
    figure = lambda key: float(re.search(rf"^{key} ([0-9.]+)", out, re.M).group(1))  # noqa: E731
    return {k: figure(k) for k in ["samples_per_s", "median_samples_per_s", "columns_samples_per_s", "columns_median_samples_per_s"]}


def fcwt_rate():
    try:
        import fcwt
    except ImportError as e:
        return None, f"fcwt not installed ({e})"
    n = int(SECS * FS)
    x = signal(n).astype(np.float32)
    morl = fcwt.Morlet(1.0)  # ω0 = 2π·1.0 ≈ 6.3, the closest to Morlet(6)
    scales = fcwt.Scales(morl, fcwt.FCWT_LOGSCALES, int(FS), 20.0, 2000.0, 128)
    obj = fcwt.FCWT(morl, 1, False, True)  # one thread, no FFTW planning search
    out = np.zeros((128, n), dtype=np.complex64)
    best = None
    for _ in range(5):
        t0 = time.perf_counter()
        obj.cwt(x, scales, out)
        el = time.perf_counter() - t0
        best = el if best is None else min(best, el)
    return n / best, f"fcwt {getattr(fcwt, '__version__', '?')}, complex64, {n} samples, best of 5"


def pycwt_rate():
    import pycwt

    n = int(min(SECS, 10.0) * FS)
    x = signal(n)
    best = None
    for _ in range(3):
        t0 = time.perf_counter()
        w, *_ = pycwt.cwt(x, 1 / FS, wavelet=pycwt.Morlet(6), freqs=FREQS)
        _ = np.abs(w) ** 2
        el = time.perf_counter() - t0
        best = el if best is None else min(best, el)
    return n / best, f"pycwt {pycwt.__version__}, {n} samples, best of 3"


def main():
    # The machine's speed drifts by tens of percent within minutes: the three are measured in
    # turn, ROUNDS times, and each round's ratios (same minute) are printed with their median.
    ratios = {k: [] for k in ["sample_fcwt", "sample_pycwt", "cols_fcwt", "cols_pycwt"]}
    for k in range(ROUNDS):
        ours_ = ours()
        r_fcwt, note_fcwt = fcwt_rate()
        r_py, note_py = pycwt_rate()
        r_sample, r_cols = ours_["samples_per_s"], ours_["columns_samples_per_s"]
        print(f"round {k + 1} of {ROUNDS}")
        print(f"axlewatch, every sample    : {r_sample:12.0f} samples/s   (best of 5; median {ours_['median_samples_per_s']:.0f})")
        print(f"axlewatch, column sums     : {r_cols:12.0f} samples/s   (best of 5; median {ours_['columns_median_samples_per_s']:.0f})")
        if r_fcwt:
            print(f"fCWT (1 thread)            : {r_fcwt:12.0f} samples/s   ({note_fcwt})")
        else:
            print(f"fCWT                       : not measured: {note_fcwt}")
        print(f"pycwt                      : {r_py:12.0f} samples/s   ({note_py})")
        for what, key, r in [("every sample", "sample", r_sample), ("column sums", "cols", r_cols)]:
            if r_fcwt:
                ratios[f"{key}_fcwt"].append(r / r_fcwt)
                print(f"{what:13s}: ratio axlewatch / fCWT  : {r / r_fcwt:8.2f}  (target >= 1)")
            ratios[f"{key}_pycwt"].append(r / r_py)
            print(f"{what:13s}: ratio axlewatch / pycwt : {r / r_py:8.1f}  (target >= 50)")
    print(f"over {ROUNDS} rounds (median, min..max):")
    for key, values in ratios.items():
        if values:
            print(f"  {key:13s}: {statistics.median(values):8.2f}  ({min(values):.2f}..{max(values):.2f})")


if __name__ == "__main__":
    main()
