# Sourced by route_bench.sh and route_windows.sh: the route sets and how one is rendered.
#
# The seeds were fixed before any route of the set was looked at; the sets are disjoint.
#   train   5000–5009  windows the model is fine-tuned on (route_windows.sh)
#   dev     1000–1019  settings and thresholds are chosen here (1000–1009 also the model's
#                      temperature; 1010–1019 added when 100 km proved too few false alarms
#                      to choose between alarm settings)
#   report  6000–6009  the published figures, never tuned on
#   ci      3000–3001  the short set tests/routes.rs grades in CI
# Retired report sets, once looked at while settings were worked on: 2000–2009 (model v7's),
# 4000–4009 (model v8's first settings and the masked-axle rule).
# DEV_FIRST=1 keeps the first 100 km of the development set (1000–1009).


route_set() {
  case "$1" in
    train) seeds=$(seq 5000 5009); km=10 ;;
    dev) if [ "${DEV_FIRST:-0}" = 1 ]; then seeds=$(seq 1000 1009); else seeds=$(seq 1000 1019); fi; km=10 ;;
    report) seeds=$(seq 6000 6009); km=10 ;;
    ci) seeds="3000 3001"; km=5 ;;
    *) echo "unknown route set '$1': train, dev, report or ci" >&2; return 2 ;;
  esac
}

# The directory of the binaries: $AXLEWATCH_BIN, or target/release built now.
route_binaries() {
  if [ -n "${AXLEWATCH_BIN:-}" ]; then
    echo "$AXLEWATCH_BIN"
  else
    cargo build --release --workspace --quiet >&2 && echo target/release
  fi
}

# render_route SEED KM OUT BIN: OUT/runs/route-SEED.{toml,log,truth.json,route.geojson,
# assets.geojson}, unless its recording is there already. Of every three routes one has a
# wheel flat, one an out-of-round wheel and one sound wheels.
render_route() {
  local seed=$1 km=$2 out=$3 bin=$4 wheel
  case $((seed % 3)) in
    0) wheel="--wheel flat" ;;
    1) wheel="--wheel out-of-round" ;;
    *) wheel="" ;;
  esac
  local r="$out/runs/route-$seed"
  if [ ! -f "$r.log" ] || [ ! -f "$r.assets.geojson" ]; then
    # shellcheck disable=SC2086
    "$bin/axlewatch-sim" route --seed "$seed" --km "$km" $wheel --out "$r.toml"
    "$bin/axlewatch-sim" render "$r.toml" --out "$r.log" --quiet \
      --assets --assets-missing 0.1 --assets-misplaced 0.1
  fi
}
