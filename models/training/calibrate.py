#!/usr/bin/env python3
"""Temperature scaling of a shipped model on windows with a train's share of healthy track,
its calibration error before and after on other windows, and a reliability diagram.

    python3 models/training/calibrate.py --model models/axlewatch-compact.onnx \
        --fit DS_DEV --check DS_REPORT --out models/axlewatch-compact.onnx \
        --plot models/reliability-compact.png --json models/calibration-compact.json

DS_DEV and DS_REPORT are `route_windows.py` sets (without `--model`) of disjoint route
seeds: every defect window and a weighted random share of the healthy ones, so weighted
sums over them estimate sums over every window of the routes. The temperature T minimises
the weighted negative log-likelihood on DS_DEV; the written model divides the network's
log-probabilities by T before its softmax (the class ranking is unchanged, so the accuracy
is too), and records T in its metadata (`temperature`). The expected calibration error (ECE,
15 equal-width bins of the top probability, weighted) is reported on DS_REPORT for every
window and for the windows the model calls a defect (those that make sightings), each also
without the channels of the routes' defective wheels (which the alarm logic masks once the
wheel monitor has flagged them; the truth beside each recording names them).
"""
import argparse
import json
import pathlib

import numpy as np

BINS = 15


def defective_wheels(run):
    """(axle, rail) of the defective wheels of a route, from the truth beside its recording."""
    truth = pathlib.Path(run).with_suffix(".truth.json")
    if not truth.exists():
        return set()
    return {(w["axle"], w["rail"]) for w in json.loads(truth.read_text()).get("wheels", [])}


def load(ds):
    x = np.concatenate([np.load(p, mmap_mode="r") for p in sorted(ds.glob("features_*.npy"))])
    y = np.concatenate([np.load(p) for p in sorted(ds.glob("labels_*.npy"))]).astype(np.int64) - 1
    metas = [json.loads(line)["meta"] for line in (ds / "meta.jsonl").read_text().splitlines()]
    kinds = np.array([m.get("kind", "defect") for m in metas])
    w = np.array([float(m.get("weight", 1.0)) for m in metas])
    # Hard negatives were kept whatever the draw: the weighted random share stands for them.
    keep = kinds != "hard"
    # A defective wheel's channel (the alarm logic masks it once the wheel monitor has
    # flagged it): reported apart as well.
    wheels = {}
    on_wheel = np.array([
        (m.get("axle"), m.get("rail")) in wheels.setdefault(m.get("run"), defective_wheels(m.get("run", "")))
        for m in metas
    ])
    return x, y[keep], w[keep], keep, on_wheel[keep]


def log_probabilities(model, x, keep):
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 2
    sess = ort.InferenceSession(str(model), so, providers=["CPUExecutionProvider"])
    rows = np.flatnonzero(keep)
    out = np.empty((len(rows), 10), np.float64)
    for j, i in enumerate(rows):
        out[j] = sess.run(None, {"wps": np.ascontiguousarray(x[i : i + 1, None], np.float32)})[0][0]
    return np.log(np.clip(out, 1e-12, 1.0))


def scaled(logp, t):
    z = logp / t
    z -= z.max(1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(1, keepdims=True)


def nll(logp, y, w, t):
    p = scaled(logp, t)[np.arange(len(y)), y]
    return float(-(w * np.log(np.clip(p, 1e-12, 1))).sum() / w.sum())


def fit_temperature(logp, y, w):
    # The weighted NLL is unimodal in log T: golden-section search on [0.25, 8].
    lo, hi = np.log(0.25), np.log(8.0)
    g = (np.sqrt(5) - 1) / 2
    a, b = hi - g * (hi - lo), lo + g * (hi - lo)
    for _ in range(60):
        if nll(logp, y, w, np.exp(a)) < nll(logp, y, w, np.exp(b)):
            hi, b = b, a
            a = hi - g * (hi - lo)
        else:
            lo, a = a, b
            b = lo + g * (hi - lo)
    return float(np.exp(0.5 * (lo + hi)))


def reliability(p, y, w, mask=None):
    if mask is not None:
        p, y, w = p[mask], y[mask], w[mask]
    conf = p.max(1)
    right = (p.argmax(1) == y).astype(float)
    edges = np.linspace(0, 1, BINS + 1)
    b = np.clip(np.digitize(conf, edges) - 1, 0, BINS - 1)
    rows, ece = [], 0.0
    for k in range(BINS):
        m = b == k
        if not m.any():
            continue
        wk = w[m].sum()
        acc, cf = float((w[m] * right[m]).sum() / wk), float((w[m] * conf[m]).sum() / wk)
        ece += wk / w.sum() * abs(acc - cf)
        rows.append({"bin": [float(edges[k]), float(edges[k + 1])], "windows": int(m.sum()),
                     "weight": float(wk), "confidence": cf, "accuracy": acc})
    return {"ece": float(ece), "windows": int(len(y)), "bins": rows}


def write_scaled_model(src, dst, t):
    import onnx
    from onnx import helper, numpy_helper

    m = onnx.load(src)
    g = m.graph
    soft = [n for n in g.node if n.op_type == "Softmax"]
    if len(soft) != 1:
        raise SystemExit(f"{src}: expected one Softmax node, found {len(soft)}")
    # A model scaled before outputs softmax(z / T0): the new constant is T0 · t.
    prior = float({p.key: p.value for p in m.metadata_props}.get("temperature", 1.0))
    t_total = t * prior
    name = "calibration_temperature"
    for init in list(g.initializer):
        if init.name == name:
            g.initializer.remove(init)
    g.initializer.append(numpy_helper.from_array(np.array(t_total, np.float32), name))
    if not any(n.op_type == "Div" and name in n.input for n in g.node):
        div = helper.make_node("Div", [soft[0].input[0], name], ["calibrated_logits"], name="calibration")
        soft[0].input[0] = "calibrated_logits"
        g.node.insert(list(g.node).index(soft[0]), div)
    for p in list(m.metadata_props):
        if p.key == "temperature":
            m.metadata_props.remove(p)
    p = m.metadata_props.add()
    p.key, p.value = "temperature", f"{t_total:.6g}"
    onnx.checker.check_model(m)
    onnx.save(m, dst)
    return t_total


def plot(path, before, after, t):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.4))
    for ax, (title, key) in zip(axes, [("every window (sound wheels' channels)", "sound_wheels"),
                                      ("windows called a defect (sound wheels' channels)", "sound_wheels_called_defect")]):
        ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="perfectly calibrated")
        for r, lab, c in [(before, "as trained", "tab:red"), (after, f"T = {t:.2f}", "tab:blue")]:
            bins = r[key]["bins"]
            ax.plot([b["confidence"] for b in bins], [b["accuracy"] for b in bins], "o-", color=c,
                    label=f"{lab} (ECE {r[key]['ece']:.3f})")
        ax.set_xlabel("top-class probability")
        ax.set_ylabel("share right (weighted to the routes' healthy share)")
        ax.set_title(title)
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", type=pathlib.Path, required=True)
    ap.add_argument("--fit", type=pathlib.Path, required=True, help="route windows T is fitted on")
    ap.add_argument("--check", type=pathlib.Path, help="other route windows the ECE is reported on")
    ap.add_argument("--out", type=pathlib.Path, required=True, help="the model with T built in")
    ap.add_argument("--plot", type=pathlib.Path)
    ap.add_argument("--json", type=pathlib.Path)
    a = ap.parse_args()
    fit_seed = json.loads((a.fit / "dataset.json").read_text())["seed"]
    xf, yf, wf, kf, _ = load(a.fit)
    lf = log_probabilities(a.model, xf, kf)
    t = fit_temperature(lf, yf, wf)
    t_total = write_scaled_model(a.model, a.out, t)
    doc = {"model": str(a.out), "temperature": t_total, "temperature_fitted_now": t,
           "fit": str(a.fit), "fit_seed": fit_seed}
    if a.check is not None:
        check_seed = json.loads((a.check / "dataset.json").read_text())["seed"]
        if fit_seed == check_seed:
            raise SystemExit(f"--fit and --check have the same seed {fit_seed}: the check must be held out")
        xc, yc, wc, kc, wheel = load(a.check)
        lc = log_probabilities(a.model, xc, kc)

        def report(p):
            called = p.argmax(1) != 0
            return {"all": reliability(p, yc, wc), "called_defect": reliability(p, yc, wc, called),
                    "sound_wheels": reliability(p, yc, wc, ~wheel),
                    "sound_wheels_called_defect": reliability(p, yc, wc, called & ~wheel),
                    "nll": nll(np.log(np.clip(p, 1e-12, 1)), yc, wc, 1.0)}

        doc.update(check=str(a.check), check_seed=check_seed,
                   before=report(scaled(lc, 1.0)), after=report(scaled(lc, t)))
        if a.plot:
            plot(a.plot, doc["before"], doc["after"], t)
    if a.json:
        a.json.write_text(json.dumps(doc, indent=1) + "\n")
    summary = {"temperature": t_total}
    if "after" in doc:
        for k in ("all", "called_defect", "sound_wheels", "sound_wheels_called_defect"):
            summary[f"ece_{k}"] = [round(doc[b][k]["ece"], 4) for b in ("before", "after")]
        summary["nll"] = [doc["before"]["nll"], doc["after"]["nll"]]
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
