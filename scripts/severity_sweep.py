#!/usr/bin/env python3
"""The severity index on simulated sweeps (docs/results.md, "Severity").

One defect on 400 m of good track at 200 m of the left rail, its size stepped, rendered with
`axlewatch-sim render` and replayed with `axlewatch replay`; prints, per run, the class and
`severity_db` of the left-rail alarm at the defect (None: no alarm there).

    scripts/severity_sweep.py --seeds 71 --payloads aw2 --speeds 10,25 [--bin target/release] [--out DIR]
"""
import argparse
import itertools
import json
import os
import subprocess
import tempfile

SWEEPS = {
    "squat": ("depth_mm", [0.1, 0.2, 0.3, 0.4, 0.5], 'kind = "squat"\nlength_mm = 40.0\ndepth_mm = {}'),
    "joint": ("depth_mm", [0.5, 1.0, 1.5, 2.0, 3.0], 'kind = "joint"\nlength_mm = 400.0\ngap_mm = 8.0\ndepth_mm = {}'),
    "corrugation": ("depth_mm", [0.05, 0.1, 0.15, 0.2, 0.3],
                    'kind = "corrugation"\nextent_m = 3.0\nwavelength_mm = 60.0\ndepth_mm = {}'),
    "fastener": ("count", [1, 2, 3], 'kind = "fastener"\nstiffness_factor = 0.0\ndamping_factor = 0.0\ncount = {}'),
}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="71")
    ap.add_argument("--payloads", default="aw2")
    ap.add_argument("--speeds", default="10,25")
    ap.add_argument("--bin", default="target/release")
    ap.add_argument("--out", default=None, help="keep the runs here (default: a temporary directory)")
    a = ap.parse_args()
    out = a.out or tempfile.mkdtemp(prefix="severity-")
    os.makedirs(out, exist_ok=True)
    env = dict(os.environ, AXLEWATCH__ICEORYX2__ENABLED="false")
    for seed, payload, speed, (kind, (key, sizes, defect)) in itertools.product(
        a.seeds.split(","), a.payloads.split(","), [float(s) for s in a.speeds.split(",")], SWEEPS.items()
    ):
        for size in sizes:
            p = os.path.join(out, f"{kind}-{key}{size}-{speed:g}-{payload}-{seed}")
            with open(p + ".toml", "w") as f:
                f.write(
                    f'seed = {seed}\n[vehicle]\npreset = "metro-b"\npayload = "{payload}"\n[track]\n'
                    f'length_m = 400.0\nirregularity = "good"\n[[speed]]\nat_m = 0.0\nmps = {speed}\n'
                    f'[[speed]]\nat_m = 400.0\nmps = {speed}\n[[defect]]\nat_m = 200.0\nrail = "left"\n'
                    + defect.format(size) + "\n"
                )
            subprocess.run([f"{a.bin}/axlewatch-sim", "render", p + ".toml", "--quiet", "--out", p + ".log"],
                           check=True, capture_output=True)
            for stale in (p + ".jsonl", p + ".db"):
                if os.path.exists(stale):
                    os.remove(stale)
            subprocess.run([f"{a.bin}/axlewatch", "replay", p + ".log", "--quiet", "--alarms", p + ".jsonl",
                            "--journal", p + ".db"], check=True, capture_output=True, env=env)
            best = None
            with open(p + ".jsonl") as f:
                for line in f:
                    r = json.loads(line)
                    if r.get("target") != "track" or r["rail"] != "left" or abs(r["chainage_m"] - 200.0) > 4.0:
                        continue
                    if best is None or r["severity_db"] > best["severity_db"]:
                        best = r
            print(json.dumps({"kind": kind, key: size, "speed_mps": speed, "payload": payload, "seed": int(seed),
                              "tss": best and best["tss"], "severity_db": best and round(best["severity_db"], 1)}),
                  flush=True)


if __name__ == "__main__":
    main()
