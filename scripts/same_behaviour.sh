#!/usr/bin/env bash
# Checks that two builds behave the same: the same recordings rendered from the bundled
# scenarios, the same windows (bit for bit) and the same alarms. For changes that must not
# change behaviour (restructuring, a crate swapped for hand-written code).
#
#   scripts/same_behaviour.sh OLD_BIN_DIR [NEW_BIN_DIR]
#
# Each directory holds an `axlewatch` and an `axlewatch-sim` binary (NEW defaults to
# target/release). Keep the old ones first: `cp target/release/axlewatch{,-sim} DIR/`.
# Exits non-zero, naming the first output that differs.
set -euo pipefail
cd "$(dirname "$0")/.."
old=${1:?usage: scripts/same_behaviour.sh OLD_BIN_DIR [NEW_BIN_DIR]}
new=${2:-target/release}
work=${AXLEWATCH_SAME_OUT:-out/same-behaviour}
scenarios=${AXLEWATCH_SAME_SCENARIOS:-short demo load}
rm -rf "$work"
export AXLEWATCH__ICEORYX2__ENABLED=false
status=0
# Runs a command with its output kept in $d/steps.txt, shown only if it fails.
step() {
    "$@" >>"$d/steps.txt" 2>&1 || {
        cat "$d/steps.txt" >&2
        echo "failed: $*" >&2
        exit 2
    }
}
differs() {
    echo "DIFFERS: $1" >&2
    status=1
}
for s in $scenarios; do
    for side in old new; do
        bin=$old
        [ "$side" = new ] && bin=$new
        # One path for both builds: outputs that name their input then compare too.
        d=$work/$s/run
        mkdir -p "$d"
        step "$bin/axlewatch-sim" render --quiet --assets "simulator/scenarios/$s.toml" --out "$d/run.log"
        step "$bin/axlewatch" features --quiet "$d/run.log" --route "$d/run.route.geojson" --out "$d/features"
        step "$bin/axlewatch" replay --quiet "$d/run.log" --route "$d/run.route.geojson" \
            --alarms "$d/alarms.jsonl" --journal "$d/journal.db" --json "$d/replay.json"
        mv "$d" "$work/$s/$side"
    done
    o=$work/$s/old n=$work/$s/new
    for f in run.log run.truth.json features/windows.npy features/index.json alarms.jsonl; do
        cmp -s "$o/$f" "$n/$f" || differs "$s: $f"
    done
    # Maps compare by content: the GeoJSON writer may order an object's keys its own way.
    for f in run.route.geojson run.assets.geojson; do
        if command -v jq >/dev/null; then
            cmp -s <(jq -S . "$o/$f") <(jq -S . "$n/$f") || differs "$s: $f"
        else
            cmp -s "$o/$f" "$n/$f" || differs "$s: $f"
        fi
    done
    # The replay summary holds wall-clock timings; compare everything else.
    strip='del(.summary.seconds, .summary.alarm_latency_p50_ms, .summary.alarm_latency_p99_ms, .summary.journal_commit_p50_ms, .summary.journal_commit_p99_ms)'
    # Counters the new build added are listed, not compared.
    if command -v jq >/dev/null; then
        keys=$(jq -c '.summary | keys' "$o/replay.json")
        added=$(jq -r --argjson k "$keys" '.summary | keys - $k | join(", ")' "$n/replay.json")
        [ -n "$added" ] && echo "$s: new summary counters: $added"
        common="$strip | .summary |= with_entries(select(.key as \$x | \$k | index(\$x)))"
        cmp -s <(jq -S --argjson k "$keys" "$common" "$o/replay.json") \
            <(jq -S --argjson k "$keys" "$common" "$n/replay.json") ||
            differs "$s: replay.json (timings aside)"
    fi
    echo "$s: $(wc -l <"$n/alarms.jsonl") alarms, $(stat -c %s "$n/features/windows.npy") bytes of windows compared"
done
[ "$status" = 0 ] && echo "same behaviour: $scenarios"
exit "$status"
