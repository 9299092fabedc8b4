#!/usr/bin/env bash
# How the default alarm settings were chosen (docs/reference.md, "State of the work"): replays a rendered run with
# truth beside it under each combination of min_confirmations, high_confidence and TSS7's
# min_confidence, and prints recall, false alarms per km, class accuracy and localisation.
# Choose on the validation run, report on the demo:
#
#   target/release/axlewatch-sim render simulator/scenarios/validation.toml --out /tmp/val/run.log
#   scripts/sweep_alarms.sh /tmp/val/run.log
set -euo pipefail
cd "$(dirname "$0")/.."
log=${1:?usage: scripts/sweep_alarms.sh RUN.log (RUN.truth.json beside it)}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
for conf in 2 3 4; do
  for high in 0.95 1.0; do
    for t7 in 0.5 0.8 0.9; do
      AXLEWATCH__ICEORYX2__ENABLED=false \
      AXLEWATCH__ALARMS__MIN_CONFIRMATIONS=$conf \
      AXLEWATCH__ALARMS__HIGH_CONFIDENCE=$high \
      AXLEWATCH__ALARMS__MIN_CONFIDENCE=0.5,0.5,0.5,0.5,0.5,0.5,$t7,0.5,0.5,0.5 \
        target/release/axlewatch replay "$log" --quiet --journal "$work/j$conf$high$t7.db" \
        --json "$work/r.json" >/dev/null
      python3 - "$work/r.json" "$conf" "$high" "$t7" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))["score"]
print(f"min_confirmations {sys.argv[2]}  high_confidence {sys.argv[3]}  TSS7 min_confidence {sys.argv[4]}:"
      f"  recall {100 * s['recall']:.1f}%  false alarms {s['false_alarms_per_km']:.2f}/km"
      f"  class accuracy {100 * s['class_accuracy']:.1f}%  localisation p95 {s['localisation_p95_m']:.2f} m")
PY
    done
  done
done
