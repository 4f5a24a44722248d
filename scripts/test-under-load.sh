#!/usr/bin/env bash
# The whole test suite beside two CPU-bound busy loops (not in CI): no test may depend on the
# machine's speed. The loops are killed however the suite ends.
#
#   scripts/test-under-load.sh                  # the README's build and test command
#   scripts/test-under-load.sh --no-fail-fast   # extra options go to `cargo test`
#
# It builds and tests with `--all-features`, as the README's command does: a binary built
# without the zenoh feature fails every remote test. The Python and npm installs of the README
# must have been made (the Foxglove client of tests/live-client included).
set -euo pipefail
cd "$(dirname "$0")/.."
hogs=()
cleanup() { for p in "${hogs[@]}"; do kill "$p" 2>/dev/null || true; done; }
trap cleanup EXIT INT TERM
for _ in 1 2; do
    sh -c 'while :; do :; done' &
    hogs+=("$!")
done
cargo build --release --all-features
cargo test --release --workspace --all-features "$@"
