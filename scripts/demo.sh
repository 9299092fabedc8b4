#!/usr/bin/env bash
# The main job: build, then run the chain that exists so far on the bundled example run —
# simulate the axle-box signals, render the run as CAN FD traffic (a candump log), and turn
# the recorded frames into geo-tagged feature windows with the daemon's own code.
# (Classification, alarms and iceoryx2 publication arrive with the model and daemon issues.)
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
out=${AXLEWATCH_DEMO_OUT:-out/demo}
mkdir -p "$out"
cargo build --release --workspace
echo "== 1. simulate: example run (2 km, squat, corrugation, missing fasteners, low weld, dipped joint)"
./target/release/axlewatch-sim signals simulator/scenarios/example.toml --out "$out/signals"
echo
echo "== 2. render: the same run as CAN FD frames (8 accelerometers on can0/can1, odometry, GNSS)"
./target/release/axlewatch-sim render simulator/scenarios/example.toml --out "$out/run.log"
echo
echo "== 3. features: recorded frames -> clocks, position fusion, streaming WPS, distance windows"
./target/release/axlewatch features "$out/run.log" --out "$out/features"
echo
echo "Outputs in $out: signals/ (npy), run.log + run.truth.json (candump), features/ (windows.npy, index.json)."
echo "Look at windows: ./target/release/axlewatch features $out/run.log --out $out/features --png"
