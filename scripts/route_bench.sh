#!/usr/bin/env bash
# The held-out benchmark: random line-like routes (`axlewatch-sim route`) rendered, replayed as
# on a train (track map, start found from GNSS) and scored together (`axlewatch score`).
#
#   scripts/route_bench.sh dev    [OUT]   # development routes: settings and models are chosen here
#   scripts/route_bench.sh report [OUT]   # report routes: the published figures, never tuned on
#   scripts/route_bench.sh ci     [OUT]   # the short set tests/routes.rs grades in CI
#
# The sets and their seeds: scripts/routes.sh. Each route is 10 km (ci: 5 km); of every
# three routes one has a wheel flat, one an out-of-round wheel and one sound wheels. Writes OUT/score.txt (the table) and OUT/score.json; every run's files
# stay in OUT/runs. ~10 s per km on 2 cores. AXLEWATCH_BIN=DIR uses the binaries in DIR
# instead of building; KEEP_LOGS=1 keeps the recordings (and a recording already in OUT/runs
# is replayed, not rendered again). MAP=assets replays with the map that also lists the
# route's welds and joints (an asset register with 10% of them missing and 10% misplaced by
# 2-10 m) instead of the line alone.
set -euo pipefail
cd "$(dirname "$0")/.."
# shellcheck source=scripts/routes.sh
. scripts/routes.sh
set_name=${1:-}
[ -n "$set_name" ] || { echo "usage: $0 dev|report|ci|train [OUT]" >&2; exit 2; }
route_set "$set_name" || exit 2
map=${MAP:-route}
case "$map" in route|assets) ;; *) echo "MAP=$map: route or assets" >&2; exit 2 ;; esac
out=${2:-out/routes-$set_name}
mkdir -p "$out/runs"
bin=$(route_binaries)

one() {
  local seed=$1 km=$2 out=$3 bin=$4 map=$5
  local r="$out/runs/route-$seed"
  render_route "$seed" "$km" "$out" "$bin"
  rm -f "$r.alarms.jsonl" "$r.journal.db"*
  "$bin/axlewatch" replay "$r.log" --route "$r.$map.geojson" --route-start gnss \
    --alarms "$r.alarms.jsonl" --journal "$r.journal.db" --json "$r.replay.json" --quiet > "$r.summary.txt"
  # The recording is the bulk (~27 MB a km) and is made again from the seed at will; kept
  # with KEEP_LOGS=1 (to replay the routes again with other settings).
  [ "${KEEP_LOGS:-0}" = 1 ] || rm -f "$r.log"
  echo "route $seed: $(cat "$r.summary.txt" | head -n 1)" >&2
}
export -f one render_route
echo "$set_name routes: seeds $(echo $seeds), $km km each, map $map → $out" >&2
printf '%s\n' $seeds | xargs -P 2 -I{} bash -c 'one "$@"' _ {} "$km" "$out" "$bin" "$map"
pairs=()
for s in $seeds; do
  pairs+=("$out/runs/route-$s.truth.json" "$out/runs/route-$s.alarms.jsonl")
done
"$bin/axlewatch" score "${pairs[@]}" | tee "$out/score.txt"
"$bin/axlewatch" score "${pairs[@]}" --format json > "$out/score.json"
