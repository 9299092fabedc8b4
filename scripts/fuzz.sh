#!/usr/bin/env bash
# Fuzzes the four input parsers with cargo-fuzz (libFuzzer): the CAN FD frame decoder, the
# candump log reader, the scenario parser and the configuration parser.
#
#   scripts/fuzz.sh            a smoke run, FUZZ_SECONDS (default 20) per target — part of
#                              scripts/test.sh
#   FUZZ_SECONDS=600 scripts/fuzz.sh [TARGET...]   the long runs (docs/fuzzing.md)
#
# Stable Rust is enough (no sanitizer: `-s none`); debug assertions and overflow checks are on
# (`-a`), so an arithmetic overflow is a crash. Seeds are fuzz/corpus/TARGET (committed); new
# inputs go to target/fuzz-corpus/TARGET, crashes to fuzz/artifacts/TARGET. Exit 1 on a crash.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${FUZZ_SECONDS:-20}
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(frame_decode candump_log scenario config)
if ! cargo fuzz --version >/dev/null 2>&1; then
  echo "installing cargo-fuzz (from crates.io) ..." >&2
  cargo install --locked --quiet cargo-fuzz@0.13.2
fi
flags=(-s none --release -a)
(cd fuzz && cargo fuzz build "${flags[@]}")
declare -A max_len=([frame_decode]=128 [candump_log]=4096 [scenario]=16384 [config]=8192)
for t in "${targets[@]}"; do
  work="target/fuzz-corpus/$t"
  mkdir -p "$work"
  log="target/fuzz-corpus/$t.log"
  echo "fuzz $t for ${seconds}s ..." >&2
  if ! (cd fuzz && cargo fuzz run "${flags[@]}" "$t" "../$work" "corpus/$t" -- \
      -max_total_time="$seconds" -max_len="${max_len[$t]}" -print_final_stats=1) >"$log" 2>&1; then
    tail -40 "$log" >&2
    echo "fuzz $t: CRASH (input in fuzz/artifacts/$t, log $log)" >&2
    exit 1
  fi
  runs=$(grep -a '^stat::number_of_executed_units' "$log" | awk '{print $2}')
  cov=$(grep -a '^Done\|cov:' "$log" | grep -ao 'cov: [0-9]*' | tail -1)
  echo "fuzz $t: ${runs:-?} executions in ${seconds}s, no crash (${cov:-cov: ?})"
done
