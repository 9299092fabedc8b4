#!/usr/bin/env bash
# Windows of a route set as a dataset with a train's share of healthy track: the routes are
# rendered (or their recordings reused), each one's windows computed as on a train
# (`axlewatch features`, track map, start from GNSS) and picked by
# models/training/route_windows.py (every defect window, 3% of the healthy ones weighted,
# and with MODEL=… the healthy windows that model gets wrong), then joined into OUT/windows.
#
#   scripts/route_windows.sh train  [OUT]   # fine-tuning windows, hard negatives of MODEL
#   scripts/route_windows.sh dev    [OUT]   # the windows the temperature is fitted on
#   scripts/route_windows.sh report [OUT]   # the windows its calibration error is reported on
#
# Sets and seeds: scripts/routes.sh; OUT defaults to out/routes-SET (as route_bench.sh's, so
# recordings kept there with KEEP_LOGS=1 are reused). A route's windows are ~3.2 GB while it
# is picked, then deleted. PYTHON: an interpreter with numpy and onnxruntime (and onnx);
# AXLEWATCH_BIN=DIR as in route_bench.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
# shellcheck source=scripts/routes.sh
. scripts/routes.sh
set_name=${1:-}
[ -n "$set_name" ] || { echo "usage: $0 train|dev|report|ci [OUT]" >&2; exit 2; }
route_set "$set_name" || exit 2
out=${2:-out/routes-$set_name}
python=${PYTHON:-python3}
mkdir -p "$out/runs" "$out/parts"
bin=$(route_binaries)

windows_of() {
  local seed=$1 km=$2 out=$3 bin=$4 python=$5 model=$6
  local r="$out/runs/route-$seed" f="$out/features-$seed"
  render_route "$seed" "$km" "$out" "$bin"
  "$bin/axlewatch" features "$r.log" --route "$r.route.geojson" --route-start gnss \
    --out "$f" --quiet 2> "$f.txt"
  # shellcheck disable=SC2086
  "$python" models/training/route_windows.py pick "$f" --out "$out/parts/$seed" --seed "$seed" \
    ${model:+--model "$model"}
  rm -rf "$f"
  [ "${KEEP_LOGS:-0}" = 1 ] || rm -f "$r.log"
}
export -f windows_of render_route
echo "$set_name route windows: seeds $(echo $seeds), $km km each → $out/windows" >&2
printf '%s\n' $seeds | xargs -P 2 -I{} bash -c 'windows_of "$@"' _ {} "$km" "$out" "$bin" \
  "$python" "${MODEL:-}"
parts=()
for s in $seeds; do parts+=("$out/parts/$s"); done
# The set's seed: the first route's, so sets of different route sets never share one.
"$python" models/training/route_windows.py join "${parts[@]}" --out "$out/windows" \
  --seed "$(echo $seeds | cut -d' ' -f1)"
