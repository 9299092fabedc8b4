#!/usr/bin/env python3
"""Parity of tract (axlewatch eval --probabilities) with onnxruntime on the same windows.

    onnx_parity.py MODEL DATASET_DIR TRACT_PROBS.npy N TOLERANCE
Prints a JSON line {windows, max_abs_diff, argmax_agree}; exits 1 above the tolerance.
"""
import json
import pathlib
import sys

import numpy as np
import onnxruntime as ort

model, ds, probs, n, tol = sys.argv[1], pathlib.Path(sys.argv[2]), sys.argv[3], int(sys.argv[4]), float(sys.argv[5])
x = np.concatenate([np.load(p) for p in sorted(ds.glob("features_*.npy"))])[:n]
tract = np.load(probs)[:n]
so = ort.SessionOptions()
so.intra_op_num_threads = 1
sess = ort.InferenceSession(model, so, providers=["CPUExecutionProvider"])
name = sess.get_inputs()[0].name
ref = np.concatenate([sess.run(None, {name: w[None, None].astype(np.float32)})[0] for w in x])
diff = float(np.abs(ref - tract).max())
agree = float((ref.argmax(1) == tract.argmax(1)).mean())
print(json.dumps({"windows": int(len(x)), "max_abs_diff": diff, "argmax_agree": agree}))
sys.exit(0 if len(x) == n and diff <= tol else 1)
