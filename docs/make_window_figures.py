#!/usr/bin/env python3
"""Draws docs/windows_<kind>.png: one feature window (what the classifier sees) per defect
kind, next to a healthy window, from `axlewatch features` output of simulator/scenarios/short.toml.
Needs numpy, matplotlib and a release build. Regenerate only on purpose:

    python3 docs/make_window_figures.py
"""
import json
import pathlib
import subprocess
import tempfile

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
REL = ROOT / "target" / "release"
KINDS = {2: "squat", 3: "corrugation", 4: "joint", 5: "joint_squat", 6: "weld", 7: "fastener", 9: "squat_on_fastener"}


def main():
    with tempfile.TemporaryDirectory() as t:
        t = pathlib.Path(t)
        subprocess.run([REL / "axlewatch-sim", "render", ROOT / "simulator/scenarios/short.toml", "--quiet", "--out", t / "run.log"], check=True)
        subprocess.run([REL / "axlewatch", "features", t / "run.log", "--quiet", "--out", t / "f"], check=True)
        idx = json.loads((t / "f" / "index.json").read_text())
        W = np.load(t / "f" / "windows.npy")
    cfg = idx["feature_config"]
    freqs = np.geomspace(cfg["f_min_hz"], cfg["f_max_hz"], cfg["scales"])
    wins = [w for w in idx["windows"] if w["axle"] == 1]
    healthy = next(w for w in wins if w["tss"] == 1 and w["start_m"] > 20)
    vmin, vmax = float(W.min()), float(W.max())
    for tss, name in KINDS.items():
        cands = [w for w in wins if w["tss"] == tss]
        if not cands:
            continue
        # The window whose centre is nearest the defect's (windows overlap by half).
        w = cands[len(cands) // 2]
        fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharey=True, constrained_layout=True)
        for ax, win, title in ((axes[0], healthy, "healthy (TSS1)"), (axes[1], w, f"{name} (TSS{tss})")):
            x = np.linspace(win["start_m"], win["end_m"], cfg["columns"] + 1)
            m = ax.pcolormesh(x, np.append(freqs, freqs[-1] * (freqs[1] / freqs[0])), W[win["i"]], cmap="viridis", vmin=vmin, vmax=vmax, shading="flat")
            ax.set_yscale("log")
            ax.set_xlabel("chainage of the axle (m)")
            ax.set_title(f"{title}, axle 1 {win['rail']}, {win['speed_mps']:.1f} m/s")
        axes[0].set_ylabel("frequency (Hz)")
        fig.colorbar(m, ax=axes, label="feature = (log10(P + 1e-3) − 1) / 2")
        out = ROOT / "docs" / f"windows_{name}.png"
        fig.savefig(out, dpi=80)
        plt.close(fig)
        print(f"wrote {out}")


if __name__ == "__main__":
    main()
