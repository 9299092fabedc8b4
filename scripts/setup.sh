# Sourced by demo.sh and test.sh: checks and installs what the build needs on Debian.
need_rust="1.91"
if ! command -v cargo >/dev/null 2>&1; then
  echo "error: cargo not found. Install Rust >= $need_rust (rustup, or the distribution's rustup package) and rerun." >&2
  exit 2
fi
ver=$(rustc --version | awk '{print $2}')
if [ "$(printf '%s\n' "$need_rust" "$ver" | sort -V | head -n1)" != "$need_rust" ]; then
  echo "error: rustc $ver is older than $need_rust; update Rust (rustup update) and rerun." >&2
  exit 2
fi
if ! command -v cc >/dev/null 2>&1; then
  echo "installing a C toolchain (build-essential) ..." >&2
  if [ "$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq build-essential >/dev/null
  else sudo apt-get update -qq && sudo apt-get install -y -qq build-essential >/dev/null; fi
fi
