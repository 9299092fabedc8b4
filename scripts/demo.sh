#!/usr/bin/env bash
# The main job: build, then `axlewatch demo` — the whole chain on the bundled simulator with no
# CAN hardware: render the 3 km demo run (14 defect sites, every track service state) as CAN FD
# frames, run them through the daemon's pipeline (position fusion, streaming WPS, DCNN, alarm
# logic), journal the alarms, publish them over iceoryx2 to a subscriber that prints them as
# they come, then a table against truth, alarms.geojson and strip.png.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
out=${AXLEWATCH_DEMO_OUT:-out/demo}
cargo build --release --workspace
./target/release/axlewatch demo --out "$out"
