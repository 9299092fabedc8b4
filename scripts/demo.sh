#!/usr/bin/env bash
# The main job: build, simulate the bundled example run, show what each defect does to the
# axle-box signals. Until the daemon exists (pipeline issue) the demo is a simulator run.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
out=${AXLEWATCH_DEMO_OUT:-out/demo}
cargo build --release -p axlewatch-sim
./target/release/axlewatch-sim signals simulator/scenarios/example.toml --out "$out"
echo
echo "Signals are in $out (accel.npy [8, samples] m/s², chainage_m.npy, truth.json)."
echo "Physics checks: ./target/release/axlewatch-sim validate"
