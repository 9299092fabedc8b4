#!/usr/bin/env python3
"""Windows of whole simulated routes as a dataset, with the share of healthy track a train
sees, for fine-tuning (hard negatives) and for calibration.

    axlewatch features RUN.log --out FEAT --route RUN.route.geojson --route-start gnss --quiet
    python3 models/training/route_windows.py pick FEAT --out PART --seed ROUTE_SEED \
        [--model models/axlewatch-compact.onnx --hard-p 0.3] [--healthy-fraction 0.03]
    python3 models/training/route_windows.py join PART [PART ...] --out DS --seed S

A route is mostly healthy track: every labelled defect window is kept, a random
`--healthy-fraction` of the healthy ones (their meta carries `weight` = 1 / fraction, so
sums over the dataset estimate sums over the whole routes), and with `--model` every healthy
window that model calls a defect, or calls healthy with less than `1 - hard_p` (hard
negatives: the windows today's model raises false sightings on; `weight` 1, as each is kept
whatever the draw). Windows labelled neither (a defect only at their edge) are left out.

`pick` writes one route's PART, `join` the routes' parts as one set DS (each route one
scenario, so train.py's validation split keeps a route whole), both in `axlewatch-sim
dataset`'s format (features_NNN.npy, labels_NNN.npy, meta.jsonl, dataset.json): train.py
and calibrate.py read them like any other set. scripts/route_windows.sh runs it all.
"""
import argparse
import json
import pathlib

import numpy as np


def probabilities(model, x, bs=256):
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    sess = ort.InferenceSession(str(model), so, providers=["CPUExecutionProvider"])
    # The shipped models take one window at a time ([1, 1, 128, 256], static).
    out = np.empty((len(x), 10), np.float32)
    for i in range(len(x)):
        out[i] = sess.run(None, {"wps": np.ascontiguousarray(x[i : i + 1, None])})[0][0]
    return out


def pick(a):
    if not 0 < a.healthy_fraction <= 1:
        raise SystemExit(f"--healthy-fraction {a.healthy_fraction}: must be in (0, 1]")
    rng = np.random.default_rng(a.seed)
    d = a.features
    idx = json.loads((d / "index.json").read_text())
    x = np.load(d / "windows.npy", mmap_mode="r")
    wins = idx["windows"]
    if len(wins) != len(x):
        raise SystemExit(f"{d}: index.json lists {len(wins)} windows, windows.npy holds {len(x)}")
    tss = np.array([w["tss"] if w["tss"] is not None else 0 for w in wins])
    usable = np.array([bool(w["usable"]) for w in wins])
    healthy = (tss == 1) & usable
    keep_defect = (tss >= 2) & usable
    keep_random = healthy & (rng.random(len(tss)) < a.healthy_fraction)
    keep_hard = np.zeros(len(tss), bool)
    if a.model is not None:
        cand = np.flatnonzero(healthy & ~keep_random)
        p = probabilities(a.model, x[cand]) if len(cand) else np.zeros((0, 10))
        hard = cand[(p[:, 0] < 1 - a.hard_p) | (p.argmax(1) != 0)]
        if len(hard) > a.max_hard:
            hard = rng.choice(hard, a.max_hard, replace=False)
        keep_hard[hard] = True
    rows = np.flatnonzero(keep_defect | keep_random | keep_hard)
    metas = []
    for i in rows:
        kind = "defect" if keep_defect[i] else ("random" if keep_random[i] else "hard")
        w = wins[i]
        metas.append({"meta": {
            "scenario": 0, "run": idx["log"], "kind": kind,
            "weight": 1.0 / a.healthy_fraction if kind == "random" else 1.0,
            "tss": int(tss[i]), "axle": w["axle"], "rail": w["rail"], "start_m": w["start_m"],
            "speed_mps": w["speed_mps"],
        }})
    write(a.out, np.asarray(x[rows], np.float32), tss[rows], metas, {
        "feature_hash": idx["feature_hash"], "seed": a.seed, "runs": [idx["log"]],
        "healthy_fraction": a.healthy_fraction, "healthy_windows_on_the_routes": int(healthy.sum()),
        "hard_negatives_from": str(a.model) if a.model else None, "hard_p": a.hard_p,
    })


def write(out, x, labels, metas, doc, shard=0):
    out.mkdir(parents=True, exist_ok=True)
    np.save(out / f"features_{shard:03}.npy", x)
    np.save(out / f"labels_{shard:03}.npy", np.asarray(labels, np.uint8))
    mode = "a" if shard else "w"
    with open(out / "meta.jsonl", mode) as f:
        f.write("".join(json.dumps(m) + "\n" for m in metas))
    kinds = {k: sum(m["meta"]["kind"] == k for m in metas) for k in ("defect", "hard", "random")}
    counts = np.bincount(np.asarray(labels, np.int64), minlength=11)[1:].tolist()
    if doc is None:
        return
    (out / "dataset.json").write_text(json.dumps({
        "format": "axlewatch-sim dataset layout; windows of whole routes (route_windows.py)",
        "n": len(labels), "per_class": counts, "kinds": kinds, **doc,
    }, indent=1) + "\n")
    if doc is not None:
        print(f"{out}: {len(labels)} windows {kinds}, per class {counts}", flush=True)


def join(a):
    parts = [json.loads((p / "dataset.json").read_text()) for p in a.parts]
    hashes = {p["feature_hash"] for p in parts}
    if len(hashes) != 1:
        raise SystemExit(f"the parts have different feature hashes: {sorted(hashes)}")
    seeds = [p["seed"] for p in parts]
    if len(set(seeds)) != len(seeds):
        raise SystemExit(f"parts with the same seed repeat each other: {seeds}")
    if a.out.exists():
        # dataset.json last: a set is complete once it is there.
        for f in [a.out / "dataset.json"] + list(a.out.glob("features_*.npy")) + list(a.out.glob("labels_*.npy")):
            f.unlink(missing_ok=True)
    n, counts, kinds = 0, np.zeros(10, np.int64), {}
    for k, (d, doc) in enumerate(zip(a.parts, parts)):
        metas = [json.loads(line) for line in (d / "meta.jsonl").read_text().splitlines()]
        for m in metas:
            m["meta"]["scenario"] = k  # one route, one scenario: the validation split keeps it whole
        x = np.load(d / "features_000.npy")
        y = np.load(d / "labels_000.npy")
        write(a.out, x, y, metas, None, shard=k)
        n += len(y)
        counts += np.bincount(y.astype(np.int64), minlength=11)[1:]
        for kk, v in doc["kinds"].items():
            kinds[kk] = kinds.get(kk, 0) + v
    (a.out / "dataset.json").write_text(json.dumps({
        "format": "axlewatch-sim dataset layout; windows of whole routes (route_windows.py join)",
        "feature_hash": hashes.pop(), "seed": a.seed, "n": n, "per_class": counts.tolist(), "kinds": kinds,
        "route_seeds": seeds, "runs": [r for p in parts for r in p["runs"]],
        "healthy_fraction": parts[0]["healthy_fraction"],
        "healthy_windows_on_the_routes": sum(p["healthy_windows_on_the_routes"] for p in parts),
        "hard_negatives_from": parts[0]["hard_negatives_from"], "hard_p": parts[0]["hard_p"],
    }, indent=1) + "\n")
    print(f"joined {len(parts)} routes: {n} windows {kinds} → {a.out}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("pick", help="one route's windows: every defect, a share of healthy, hard negatives")
    p.add_argument("features", type=pathlib.Path, help="an `axlewatch features` output directory")
    p.add_argument("--out", type=pathlib.Path, required=True)
    p.add_argument("--seed", type=int, required=True, help="the draw's seed, and the part's (use the route's seed)")
    p.add_argument("--healthy-fraction", type=float, default=0.03)
    p.add_argument("--model", type=pathlib.Path, help="also keep the healthy windows this model gets wrong")
    p.add_argument("--hard-p", type=float, default=0.3,
                   help="with --model: a healthy window is hard when p(TSS1) < 1 - hard_p or a defect class wins")
    p.add_argument("--max-hard", type=int, default=2000, help="at most this many hard negatives (drawn at random)")
    j = sub.add_parser("join", help="routes' parts into one set")
    j.add_argument("parts", type=pathlib.Path, nargs="+")
    j.add_argument("--out", type=pathlib.Path, required=True)
    j.add_argument("--seed", type=int, required=True, help="the set's seed (train.py refuses two sets with one)")
    a = ap.parse_args()
    pick(a) if a.cmd == "pick" else join(a)


if __name__ == "__main__":
    main()
