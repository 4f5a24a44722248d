#!/usr/bin/env bash
# The whole test suite beside two CPU-bound busy loops (not in CI): no test may depend on the
# machine's speed. The loops are killed however the suite ends.
#
#   scripts/test-under-load.sh            # runs `cargo test --release --workspace`
set -euo pipefail
cd "$(dirname "$0")/.."
hogs=()
cleanup() { for p in "${hogs[@]}"; do kill "$p" 2>/dev/null || true; done; }
trap cleanup EXIT INT TERM
for _ in 1 2; do
    sh -c 'while :; do :; done' &
    hogs+=("$!")
done
cargo build --release
cargo test --release --workspace "$@"
