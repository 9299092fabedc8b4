#!/usr/bin/env python3
"""Train the axlewatch track-state classifier on `axlewatch-sim dataset` output and export it
to ONNX for the daemon (tract).

    python3 models/training/train.py --train DS_TRAIN --test DS_TEST --arch compact --out models/

Architectures:
  paper   — the study's table 2: conv3×3 32,32, pool, 64,64, pool, 128,128, pool, 256,256,
            then FC 256, 256, 10 with dropout and L2 (weight decay). The study's FC-5 is 256×256,
            so the 256 conv channels are global-average-pooled first (≈1.7 GMAC).
  compact — our faster design (≈0.05 GMAC, shipped): strided stem and a pool, four
            conv-BN-ReLU stages with pooling, global average pooling, one FC layer.
  compact-wide — v1 of compact (≈0.13 GMAC): the same without the early pool; on the v2 data
            it was both slower and less accurate (0.706 vs 0.740).
Input: one channel, the feature window [128 scales × 256 columns] (the study fed an RGB
rendering of the same WPS; the log-power values themselves carry the same information).

Reproducible: every seed is fixed, the data order too; CPU only, channels_last, bf16 autocast where the CPU has it natively (else float32).
"""
import argparse
import json
import pathlib
import random
import time

import numpy as np
import onnx
import torch
import torch.nn as nn
import torch.nn.functional as F

CLASSES = [f"TSS{i}" for i in range(1, 11)]


def load(ds: pathlib.Path):
    meta = json.loads((ds / "dataset.json").read_text())
    feats = [np.load(p, mmap_mode="r") for p in sorted(ds.glob("features_*.npy"))]
    labels = [np.load(p) for p in sorted(ds.glob("labels_*.npy"))]
    x = np.concatenate([np.asarray(f) for f in feats]).astype(np.float32)
    y = np.concatenate(labels).astype(np.int64) - 1
    scen = np.array([json.loads(l)["meta"]["scenario"] for l in (ds / "meta.jsonl").read_text().splitlines()])
    return x, y, scen, meta


def conv_bn(cin, cout, stride=1):
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class Paper(nn.Module):
    def __init__(self):
        super().__init__()
        c = lambda a, b: nn.Sequential(nn.Conv2d(a, b, 3, 1, 1), nn.ReLU(inplace=True))  # noqa: E731
        self.features = nn.Sequential(
            c(1, 32), c(32, 32), nn.MaxPool2d(2),
            c(32, 64), c(64, 64), nn.MaxPool2d(2),
            c(64, 128), c(128, 128), nn.MaxPool2d(2),
            c(128, 256), c(256, 256),
        )
        self.head = nn.Sequential(
            nn.Flatten(), nn.Linear(256, 256), nn.ReLU(inplace=True), nn.Dropout(0.5),
            nn.Linear(256, 256), nn.ReLU(inplace=True), nn.Dropout(0.5), nn.Linear(256, 10),
        )

        # He initialisation: ten ReLU convolutions without normalisation do not train from
        # PyTorch's default (scaled-down) init — the loss stayed at ln 10 for epochs.
        for m in self.modules():
            if isinstance(m, (nn.Conv2d, nn.Linear)):
                nn.init.kaiming_normal_(m.weight, nonlinearity="relu")
                nn.init.zeros_(m.bias)

    def forward(self, x):
        return self.head(F.adaptive_avg_pool2d(self.features(x), 1))


class Compact(nn.Module):
    """`early_pool`: pool right after the stem, so every stage runs at a quarter of the pixels
    (≈0.05 GMAC instead of ≈0.13)."""

    def __init__(self, early_pool=False):
        super().__init__()
        stem = [conv_bn(1, 16, 2)] + ([nn.MaxPool2d(2)] if early_pool else [])
        self.features = nn.Sequential(
            *stem,                                  # 64 × 128 (early_pool: 32 × 64)
            conv_bn(16, 32), nn.MaxPool2d(2),       # 32 × 64 (16 × 32)
            conv_bn(32, 64), nn.MaxPool2d(2),       # 16 × 32 (8 × 16)
            conv_bn(64, 128), nn.Identity() if early_pool else nn.MaxPool2d(2),  # 8 × 16
            conv_bn(128, 128),
        )
        self.head = nn.Sequential(nn.Flatten(), nn.Dropout(0.3), nn.Linear(128, 10))

    def forward(self, x):
        return self.head(F.adaptive_avg_pool2d(self.features(x), 1))


class WithSoftmax(nn.Module):
    def __init__(self, m):
        super().__init__()
        self.m = m

    def forward(self, x):
        return torch.softmax(self.m(x), dim=1)


def load_onnx_weights(model, path):
    """Start from a shipped model: its ONNX export folded each BatchNorm into the convolution
    before it, so each conv gets the folded weights and its BatchNorm becomes the identity plus
    the folded bias (running mean 0, variance 1). `freeze_batchnorm` keeps those statistics
    while fine-tuning, so the network starts as exactly the shipped function."""
    from onnx import numpy_helper

    m = onnx.load(path)
    init = {i.name: numpy_helper.to_array(i) for i in m.graph.initializer}
    convs = [n for n in m.graph.node if n.op_type == "Conv"]
    gemms = [n for n in m.graph.node if n.op_type == "Gemm"]
    blocks = [b for b in model.features if isinstance(b, nn.Sequential)]
    if len(convs) != len(blocks) or len(gemms) != 1:
        raise SystemExit(f"{path}: {len(convs)} convolutions and {len(gemms)} dense layers do not fit this architecture")
    with torch.no_grad():
        for n, (conv, bn, _) in zip(convs, blocks):
            w, b = np.array(init[n.input[1]]), np.array(init[n.input[2]])
            if tuple(w.shape) != tuple(conv.weight.shape):
                raise SystemExit(f"{path}: a {w.shape} convolution where this architecture has {tuple(conv.weight.shape)}")
            conv.weight.copy_(torch.from_numpy(w))
            bn.running_mean.zero_()
            bn.running_var.fill_(1.0)
            bn.weight.fill_(float(np.sqrt(1.0 + bn.eps)))
            bn.bias.copy_(torch.from_numpy(b))
        fc = model.head[-1]
        fc.weight.copy_(torch.from_numpy(np.array(init[gemms[0].input[1]])))
        fc.bias.copy_(torch.from_numpy(np.array(init[gemms[0].input[2]])))


def freeze_batchnorm(model):
    for mod in model.modules():
        if isinstance(mod, nn.BatchNorm2d):
            mod.eval()


def augment(xb, rng):
    # Shift along the track (the defect's place in the window varies) and a small gain.
    out = torch.empty_like(xb)
    for i in range(xb.shape[0]):
        s = int(rng.integers(-24, 25))
        out[i] = torch.roll(xb[i], s, dims=-1)
    return out + torch.from_numpy(rng.normal(0, 0.05, (xb.shape[0], 1, 1, 1)).astype(np.float32))


def metrics(pred, y):
    cm = np.zeros((10, 10), dtype=int)
    for t, p in zip(y, pred):
        cm[t, p] += 1
    per = []
    for k in range(10):
        tp = cm[k, k]
        p = tp / max(cm[:, k].sum(), 1)
        r = tp / max(cm[k].sum(), 1)
        per.append({"tss": k + 1, "precision": p, "recall": r, "f1": 2 * p * r / max(p + r, 1e-12)})
    return {"accuracy": float(np.trace(cm) / max(cm.sum(), 1)), "per_class": per, "confusion": cm.tolist()}


def cpu_has_bf16():
    """bf16 autocast pays off only with native bf16 arithmetic (AVX512-BF16 or AMX); on an
    AVX2 CPU it is emulated and ~10x slower than float32 (measured on a Zen 3 EPYC)."""
    try:
        flags = pathlib.Path("/proc/cpuinfo").read_text().split()
    except OSError:
        return False
    return "avx512_bf16" in flags or "amx_bf16" in flags


def predict(model, x, bf16, bs=128):
    model.eval()
    out = []
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
        for i in range(0, len(x), bs):
            xb = torch.from_numpy(x[i:i + bs])[:, None].contiguous(memory_format=torch.channels_last)
            out.append(model(xb).float().argmax(1).numpy())
    return np.concatenate(out)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--train", type=pathlib.Path, nargs="+", required=True,
                    help="one or more dataset directories (each made with its own seed)")
    ap.add_argument("--test", type=pathlib.Path, required=True)
    ap.add_argument("--arch", choices=["paper", "compact", "compact-wide"], default="compact")
    ap.add_argument("--epochs", type=int, default=25)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("models"))
    ap.add_argument("--version", default="4", help="model version written into the ONNX metadata")
    ap.add_argument("--precision", choices=["auto", "bf16", "fp32"], default="auto",
                    help="auto: bf16 autocast where the CPU has native bf16, else float32")
    ap.add_argument("--init", type=pathlib.Path,
                    help="fine-tune: start from this ONNX model of the same architecture (BatchNorm statistics frozen)")
    a = ap.parse_args()
    bf16 = a.precision == "bf16" or (a.precision == "auto" and cpu_has_bf16())
    print(f"precision: {'bf16 autocast' if bf16 else 'float32'}", flush=True)
    torch.manual_seed(a.seed)
    np.random.seed(a.seed)
    random.seed(a.seed)
    torch.set_num_threads(a.threads)
    torch.use_deterministic_algorithms(True, warn_only=True)

    sets = [load(d) for d in a.train]
    xt, yt, _, meta_t = load(a.test)
    for d, (_, _, _, m) in zip(a.train, sets):
        if m["feature_hash"] != meta_t["feature_hash"]:
            raise SystemExit(f"feature hashes differ: train {d} {m['feature_hash']} vs test {meta_t['feature_hash']}")
        if m["seed"] == meta_t["seed"]:
            raise SystemExit(f"the test set must be generated with another seed than {d} (seed {m['seed']})")
    seeds = [m["seed"] for *_, m in sets]
    if len(set(seeds)) != len(seeds):
        raise SystemExit(f"training sets with the same seed repeat each other: seeds {seeds}")
    meta = sets[0][3]
    x = np.concatenate([s[0] for s in sets])
    y = np.concatenate([s[1] for s in sets])
    # Scenario numbers restart in every set: offset them so the validation split keeps each
    # run whole (the first set's numbers unchanged, so a one-set run is as before).
    scen = np.concatenate([s[2].astype(np.int64) + k * 10**9 for k, s in enumerate(sets)])
    del sets
    # Validation: 10% of the training scenarios (windows of one scenario stay together).
    rng = np.random.default_rng(a.seed)
    us = np.unique(scen)
    val_s = set(rng.choice(us, size=max(1, len(us) // 10), replace=False).tolist())
    vmask = np.array([s in val_s for s in scen])
    xtr, ytr, xv, yv = x[~vmask], y[~vmask], x[vmask], y[vmask]

    model = {"paper": Paper, "compact": lambda: Compact(early_pool=True), "compact-wide": Compact}[a.arch]()
    if a.init is not None:
        if a.arch == "paper":
            raise SystemExit("--init: only the compact architectures (the paper one has no BatchNorm to refold)")
        load_onnx_weights(model, a.init)
    init_version = ({p.key: p.value for p in onnx.load(a.init).metadata_props}.get("version", str(a.init))
                    if a.init is not None else None)
    model = model.to(memory_format=torch.channels_last)
    opt = torch.optim.AdamW(model.parameters(), lr=a.lr, weight_decay=5e-4)
    steps = a.epochs * ((len(xtr) + a.batch - 1) // a.batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=a.lr, total_steps=steps)
    t0 = time.time()
    for ep in range(a.epochs):
        model.train()
        if a.init is not None:
            freeze_batchnorm(model)
        order = rng.permutation(len(xtr))
        tot = 0.0
        for i in range(0, len(order), a.batch):
            idx = order[i:i + a.batch]
            xb = augment(torch.from_numpy(xtr[idx])[:, None], rng).contiguous(memory_format=torch.channels_last)
            yb = torch.from_numpy(ytr[idx])
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                loss = F.cross_entropy(model(xb), yb, label_smoothing=0.05)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            tot += float(loss.detach()) * len(idx)
        va = metrics(predict(model, xv, bf16), yv)["accuracy"] if len(xv) else float("nan")
        print(f"epoch {ep + 1}/{a.epochs} loss {tot / len(xtr):.4f} val acc {va:.4f} ({time.time() - t0:.0f} s)", flush=True)
    train_s = time.time() - t0

    m = metrics(predict(model, xt, bf16), yt)
    # Latency per window, batch 1, one thread.
    torch.set_num_threads(1)
    model.eval()
    xb = torch.from_numpy(xt[:1])[:, None].contiguous(memory_format=torch.channels_last)
    with torch.no_grad():
        for _ in range(5):
            model(xb)
        t1 = time.perf_counter()
        for _ in range(20):
            model(xb)
        ms = (time.perf_counter() - t1) / 20 * 1e3
    a.out.mkdir(parents=True, exist_ok=True)
    onnx_path = a.out / f"axlewatch-{a.arch}.onnx"
    export = WithSoftmax(model.float().to(memory_format=torch.contiguous_format)).eval()
    torch.onnx.export(
        export, torch.zeros(1, 1, 128, 256), onnx_path, input_names=["wps"], output_names=["probabilities"],
        opset_version=17, dynamo=False,
    )
    om = onnx.load(onnx_path)
    for k, v in {
        "classes": json.dumps(CLASSES), "feature_hash": meta["feature_hash"],
        "features": json.dumps(meta["feature_config"], sort_keys=True), "train_seed": ",".join(str(s) for s in seeds),
        "test_seed": str(meta_t["seed"]), "arch": a.arch, "version": a.version,
        **({"fine_tuned_from": init_version} if a.init is not None else {}),
    }.items():
        p = om.metadata_props.add()
        p.key, p.value = k, v
    onnx.save(om, onnx_path)
    report = {
        "arch": a.arch, "train": ",".join(str(d) for d in a.train), "test": str(a.test), "train_windows": int(len(xtr)),
        "test_windows": int(len(xt)), "epochs": a.epochs, "train_seconds": train_s,
        "torch_ms_per_window_1thread": ms, "fine_tuned_from": init_version, "precision": "bf16" if bf16 else "fp32", "feature_hash": meta["feature_hash"], **m,
    }
    (a.out / f"metrics-{a.arch}.json").write_text(json.dumps(report, indent=1))
    print(json.dumps({k: report[k] for k in ("arch", "accuracy", "train_seconds", "torch_ms_per_window_1thread")}))
    print("recall per class:", [round(float(c["recall"]), 4) for c in m["per_class"]])


if __name__ == "__main__":
    main()
