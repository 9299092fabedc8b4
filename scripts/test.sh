#!/usr/bin/env bash
# The full test suite, as CI runs it. Installs what it needs: a C toolchain (setup.sh), a
# Python venv with the small test-only packages (target/pyenv: cantools, onnxruntime,
# iceoryx2, numpy), systemd-analyze, Chromium for the report's browser test, Mosquitto and
# PostgreSQL for the uplink's and back office's tests, cargo-deb for the package tests, cargo-fuzz for the fuzz smoke
# run, and — for the vcan tests — QEMU, busybox and can-utils through apt (tests/vcan/vm.sh),
# since this kernel has no CAN.
# AXLEWATCH_SKIP_VCAN=1 skips the VM tests, and says so loudly.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
py=target/pyenv
if [ ! -x "$py/bin/python" ] || ! cmp -s tests/requirements.txt "$py/requirements.txt"; then
  python3 -m venv "$py" 2>/dev/null || {
    echo "installing python3-venv ..." >&2
    if [ "$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq python3-venv >/dev/null; else sudo apt-get install -y -qq python3-venv >/dev/null; fi
    python3 -m venv "$py"
  }
  "$py/bin/pip" install -q --disable-pip-version-check -r tests/requirements.txt
  cp tests/requirements.txt "$py/requirements.txt"
fi
export AXLEWATCH_PYTHON="$PWD/$py/bin/python"
# tests/deploy.rs verifies the systemd unit with systemd-analyze.
if ! command -v systemd-analyze >/dev/null 2>&1; then
  echo "installing systemd (for systemd-analyze verify) ..." >&2
  if [ "$(id -u)" = 0 ]; then apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends systemd >/dev/null
  else sudo apt-get update -qq && sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends systemd >/dev/null; fi
fi
# tests/report.rs loads the HTML report in headless Chromium.
if ! command -v chromium >/dev/null 2>&1; then
  echo "installing chromium (for the report's browser test) ..." >&2
  if [ "$(id -u)" = 0 ]; then apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium >/dev/null
  else sudo apt-get update -qq && sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium >/dev/null; fi
fi
# tests/uplink.rs and tests/office.rs send records to a real MQTT broker (Mosquitto);
# tests/office.rs keeps them in a PostgreSQL server of its own too.
if { ! command -v mosquitto >/dev/null 2>&1 && [ ! -x /usr/sbin/mosquitto ]; } || ! command -v openssl >/dev/null 2>&1 \
   || ! ls /usr/lib/postgresql/*/bin/initdb >/dev/null 2>&1; then
  echo "installing mosquitto, openssl and postgresql (for the uplink's and back office's tests) ..." >&2
  if [ "$(id -u)" = 0 ]; then apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends mosquitto openssl postgresql >/dev/null
  else sudo apt-get update -qq && sudo DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends mosquitto openssl postgresql >/dev/null; fi
fi
# tests/deploy.rs and tests/systemd.rs build the Debian package with cargo-deb.
if ! cargo deb --version 2>/dev/null | grep -qx 'cargo-deb 3.8.0'; then
  echo "installing cargo-deb (from crates.io) ..." >&2
  cargo install --locked --quiet cargo-deb@3.8.0
fi
cargo fmt --all -- --check
cargo clippy --workspace --all-targets --release -- -D warnings
cargo test --workspace --release --no-fail-fast
# A short fuzz smoke run of the four input parsers (scripts/fuzz.sh; docs/fuzzing.md).
scripts/fuzz.sh
