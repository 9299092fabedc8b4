#!/usr/bin/env python3
"""Per-window latency of an ONNX model with onnxruntime, batch 1, one thread.

    model_ort.py MODEL N  →  JSON {p50_ms, p99_ms, n}
"""
import json
import sys
import time

import numpy as np
import onnxruntime as ort

model, n = sys.argv[1], int(sys.argv[2])
so = ort.SessionOptions()
so.intra_op_num_threads = 1
so.inter_op_num_threads = 1
sess = ort.InferenceSession(model, so, providers=["CPUExecutionProvider"])
name = sess.get_inputs()[0].name
rng = np.random.default_rng(1)
x = rng.normal(0.0, 0.5, (1, 1, 128, 256)).astype(np.float32)
for _ in range(20):
    sess.run(None, {name: x})
t = []
for _ in range(n):
    t0 = time.perf_counter()
    sess.run(None, {name: x})
    t.append((time.perf_counter() - t0) * 1e3)
t = np.sort(np.array(t))
print(json.dumps({"p50_ms": float(np.percentile(t, 50)), "p99_ms": float(np.percentile(t, 99)), "n": n}))
