#!/usr/bin/env python3
"""How often a model sees a fastener defect, by the defect's size: of the held-out windows
whose class has a fastener defect (TSS7–TSS10), the share predicted as some fastener class,
by count of fasteners × stiffness factor; and how often windows without one are called one.
The sizes come from each window's defect TOML in `meta.jsonl`.

    python3 models/training/errors_by_fastener.py models/axlewatch-compact.onnx data/test5

Needs numpy and onnxruntime only (the test environment has both).
"""
import collections
import json
import pathlib
import re
import sys

import numpy as np
import onnxruntime as ort

FASTENER_CLASSES = {7, 8, 9, 10}


def severity(factor):
    if factor == 0.0:
        return "missing"
    return "0.05–0.2" if factor <= 0.2 else ("0.2–0.35" if factor <= 0.35 else "0.35–0.5")


def main():
    model, ds = sys.argv[1], pathlib.Path(sys.argv[2])
    sess = ort.InferenceSession(model)
    name = sess.get_inputs()[0].name
    x = np.concatenate([np.load(p) for p in sorted(ds.glob("features_*.npy"))])
    y = np.concatenate([np.load(p) for p in sorted(ds.glob("labels_*.npy"))]).astype(int)
    meta = [json.loads(line)["meta"] for line in (ds / "meta.jsonl").read_text().splitlines()]
    pred = np.array([sess.run(None, {name: x[i:i + 1, None]})[0].argmax() + 1 for i in range(len(x))])
    seen = collections.defaultdict(lambda: [0, 0])
    false_calls, without = 0, 0
    for m, t, p in zip(meta, y, pred):
        if t not in FASTENER_CLASSES:
            without += 1
            false_calls += p in FASTENER_CLASSES
            continue
        block = next(b for b in m["defects"].split("[[defect]]") if 'kind = "fastener"' in b)
        count = int(re.search(r"count = (\d+)", block).group(1))
        factor = float(re.search(r"stiffness_factor = ([\d.]+)", block).group(1))
        cell = seen[(count, severity(factor))]
        cell[0] += 1
        cell[1] += p in FASTENER_CLASSES
    cols = ["missing", "0.05–0.2", "0.2–0.35", "0.35–0.5"]
    print(f"accuracy {np.mean(pred == y):.4f} on {len(y)} windows; fastener defect seen, by size:")
    print("| fasteners \\ stiffness factor | " + " | ".join(cols) + " |")
    print("|---" * (len(cols) + 1) + "|")
    for count in sorted({k[0] for k in seen}):
        cells = [seen.get((count, c), [0, 0]) for c in cols]
        print(f"| {count} | " + " | ".join(f"{s}/{n} = {s / max(n, 1):.3f}" for n, s in cells) + " |")
    print(f"windows without a fastener defect called one: {false_calls}/{without}")


if __name__ == "__main__":
    main()
