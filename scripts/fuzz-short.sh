#!/usr/bin/env bash
# Every cargo fuzz target for a short, fixed number of inputs on top of its
# corpus in fuzz/corpus/ (what .ci/run runs; a campaign is `cargo +nightly
# fuzz run TARGET` with no limit). Installs the nightly toolchain and
# cargo-fuzz where a fresh machine lacks them. New inputs go to a temporary
# directory, so the repository's corpora do not change. RUNS (default
# 20000) sets the number of inputs a target.
set -euo pipefail
cd "$(dirname "$0")/.."
runs="${RUNS:-20000}"

if ! rustup toolchain list | grep -q '^nightly'; then
  echo "== installing the nightly toolchain: cargo fuzz builds with its sanitizer support" >&2
  rustup toolchain install nightly --profile minimal
fi
if ! cargo fuzz --version >/dev/null 2>&1; then
  echo "== installing cargo-fuzz" >&2
  cargo install cargo-fuzz --locked
fi

scratch="$(mktemp -d)"
trap 'rm -rf "$scratch"' EXIT
for t in $(cargo +nightly fuzz list); do
  echo "== fuzz $t: $runs inputs on top of fuzz/corpus/$t" >&2
  mkdir -p "$scratch/$t"
  if ! cargo +nightly fuzz run "$t" "$scratch/$t" "fuzz/corpus/$t" -- \
    -runs="$runs" -timeout=5 -rss_limit_mb=2048 -print_final_stats=1 >"$scratch/$t.log" 2>&1; then
    tail -40 "$scratch/$t.log" >&2
    echo "fuzz $t failed: the input is under fuzz/artifacts/$t/" >&2
    exit 1
  fi
  grep -E "^Done|stat::peak_rss_mb" "$scratch/$t.log" >&2 || true
done
