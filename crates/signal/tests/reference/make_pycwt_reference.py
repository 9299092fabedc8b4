#!/usr/bin/env python3
"""Reference wavelet power from pycwt (PyPI; a Torrence & Compo implementation), for the
axlewatch WPS test. Regenerate only on purpose:

    pip install pycwt numpy && python3 crates/signal/tests/reference/make_pycwt_reference.py

The signal is a formula the Rust test regenerates; only pycwt's power is stored.
"""
import json
import pathlib

import numpy as np
import pycwt

FS = 10240.0
N = 16384
FREQS = np.geomspace(20.0, 2000.0, 16)
STRIDE = 32


def signal():
    t = np.arange(N) / FS
    x = np.sin(2 * np.pi * (40 * t + 120 * t * t)) + 0.4 * np.sin(2 * np.pi * 900 * t)
    x += 0.2 * np.cos(2 * np.pi * 1700 * t)
    x[8000:8010] += 3.0
    return x


def main():
    x = signal()
    wave, scales, freqs, coi, _, _ = pycwt.cwt(x, 1 / FS, wavelet=pycwt.Morlet(6), freqs=FREQS)
    power = np.abs(wave) ** 2
    out = {
        "source": f"pycwt {pycwt.__version__}, Morlet(6), freqs=geomspace(20, 2000, 16), dt=1/10240",
        "fs_hz": FS,
        "n": N,
        "stride": STRIDE,
        "freqs_hz": freqs.tolist(),
        "power": [row[::STRIDE].tolist() for row in power],
    }
    p = pathlib.Path(__file__).with_name("pycwt_power.json")
    p.write_text(json.dumps(out))
    print(f"wrote {p}")


if __name__ == "__main__":
    main()
