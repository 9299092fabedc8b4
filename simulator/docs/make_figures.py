#!/usr/bin/env python3
"""Draws simulator/docs/wps_<kind>.png: the wavelet power spectrum (Torrence & Compo,
Morlet w0 = 6) of axle-1 acceleration over each defect kind, next to the same stretch of
healthy track (same random irregularity). Needs numpy and matplotlib, and a built
`axlewatch-sim` (cargo build --release -p axlewatch-sim).

Regenerate only on purpose:  python3 simulator/docs/make_figures.py
"""
import json
import pathlib
import subprocess
import tempfile

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
SIM = ROOT / "target" / "release" / "axlewatch-sim"
DOCS = ROOT / "simulator" / "docs"
AT = 40.0
SPEED = 20.0

BASE = f"""seed = 21
speed_jitter = 0.0
[vehicle]
preset = "metro-b"
[track]
length_m = 70.0
irregularity = "good"
[sensor]
noise_rms_mps2 = 0.05
[[speed]]
at_m = 0.0
mps = {SPEED}
"""

KINDS = {
    "squat": ('kind = "squat"\nrail = "left"\nlength_mm = 70.0\ndepth_mm = 0.3', "left"),
    "corrugation": ('kind = "corrugation"\nrail = "both"\nextent_m = 3.0\nwavelength_mm = 100.0\ndepth_mm = 0.2', "left"),
    "joint": ('kind = "joint"\nrail = "left"\nlength_mm = 400.0\ndepth_mm = 2.0\ngap_mm = 8.0', "left"),
    "joint_squat": ('kind = "joint_squat"\nrail = "left"\nlength_mm = 400.0\ndepth_mm = 1.0\ngap_mm = 8.0', "left"),
    "weld": ('kind = "weld"\nrail = "left"\nlength_mm = 500.0\nheight_mm = 1.5', "left"),
    "fastener": ('kind = "fastener"\nrail = "left"\ncount = 2\nstiffness_factor = 0.0\ndamping_factor = 0.0', "left"),
}


def simulate(text: str, tmp: pathlib.Path, name: str):
    scen = tmp / f"{name}.toml"
    scen.write_text(text)
    out = tmp / name
    subprocess.run([str(SIM), "signals", str(scen), "--out", str(out), "--quiet"], check=True)
    accel = np.load(out / "accel.npy")
    chain = np.load(out / "chainage_m.npy")
    fs = json.loads((out / "channels.json").read_text())["sample_rate_hz"]
    return accel, chain, fs


def morlet_power(x, fs, freqs, w0=6.0):
    n = len(x)
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    xf = np.fft.fft(x - x.mean(), nfft)
    w = 2 * np.pi * np.fft.fftfreq(nfft, 1 / fs)
    ff = 4 * np.pi / (w0 + np.sqrt(2 + w0**2))
    out = np.empty((len(freqs), n))
    for i, f in enumerate(freqs):
        s = 1 / (f * ff)
        psi = np.sqrt(2 * np.pi * s * fs) * np.pi**-0.25 * np.exp(-0.5 * (s * w - w0) ** 2) * (w > 0)
        out[i] = np.abs(np.fft.ifft(xf * psi)[:n]) ** 2
    return out


def main():
    freqs = np.geomspace(20, 2500, 128)
    with tempfile.TemporaryDirectory() as t:
        tmp = pathlib.Path(t)
        h_acc, h_x, fs = simulate(BASE, tmp, "healthy")
        for kind, (fields, _) in KINDS.items():
            d_acc, d_x, _ = simulate(BASE + f"[[defect]]\nat_m = {AT}\n{fields}\n", tmp, kind)
            sel_h = (h_x > AT - 3) & (h_x < AT + 3)
            sel_d = (d_x > AT - 3) & (d_x < AT + 3)
            ph = morlet_power(h_acc[0, sel_h].astype(float), fs, freqs)
            pd = morlet_power(d_acc[0, sel_d].astype(float), fs, freqs)
            vmax = max(ph.max(), pd.max())
            fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True, constrained_layout=True)
            for ax, p, x, title in ((axes[0], ph, h_x[sel_h], "healthy track"), (axes[1], pd, d_x[sel_d], f"{kind} at {AT:.0f} m")):
                m = ax.pcolormesh(x, freqs, p, shading="auto", cmap="viridis", norm=matplotlib.colors.LogNorm(vmin=vmax * 1e-4, vmax=vmax))
                ax.set_yscale("log")
                ax.set_xlabel("chainage of axle 1 (m)")
                ax.set_title(title)
            axes[0].set_ylabel("frequency (Hz)")
            fig.colorbar(m, ax=axes, label="wavelet power |W|² (m²/s⁴)")
            fig.suptitle(f"Axle 1 left, {SPEED:.0f} m/s, metro-b aw2, good irregularity — max power healthy {ph.max():.3g}, {kind} {pd.max():.3g}")
            fig.savefig(DOCS / f"wps_{kind}.png", dpi=90)
            plt.close(fig)
            print(f"wrote {DOCS / f'wps_{kind}.png'}")


if __name__ == "__main__":
    main()
