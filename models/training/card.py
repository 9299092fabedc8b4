#!/usr/bin/env python3
"""Renders the confusion matrix of a metrics-<arch>.json as PNG and prints a markdown table.

    python3 models/training/card.py models/metrics-compact.json models/confusion-compact.png
"""
import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def main():
    m = json.load(open(sys.argv[1]))
    cm = np.array(m["confusion"])
    fig, ax = plt.subplots(figsize=(6.5, 5.5), constrained_layout=True)
    im = ax.imshow(cm / cm.sum(axis=1, keepdims=True).clip(min=1), cmap="viridis", vmin=0, vmax=1)
    for i in range(10):
        for j in range(10):
            ax.text(j, i, str(cm[i, j]), ha="center", va="center", color="w" if cm[i, j] < cm[i].sum() / 2 else "k", fontsize=7)
    ax.set_xticks(range(10), [f"TSS{k}" for k in range(1, 11)], rotation=45)
    ax.set_yticks(range(10), [f"TSS{k}" for k in range(1, 11)])
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    ax.set_title(f"{m['arch']}: accuracy {m['accuracy']:.4f} on {m['test_windows']} held-out windows")
    fig.colorbar(im, label="fraction of the true class")
    fig.savefig(sys.argv[2], dpi=90)
    print("| true \\ predicted | " + " | ".join(f"TSS{k}" for k in range(1, 11)) + " | recall |")
    print("|---" * 12 + "|")
    for i in range(10):
        print(f"| TSS{i + 1} | " + " | ".join(str(v) for v in cm[i]) + f" | {m['per_class'][i]['recall']:.3f} |")
    print("| precision | " + " | ".join(f"{c['precision']:.3f}" for c in m["per_class"]) + " | |")


if __name__ == "__main__":
    main()
