#!/usr/bin/env bash
# Mutation testing of the control and physics code (cargo-mutants: `cargo install cargo-mutants`).
#
#   scripts/mutants.sh                      # every mutant of shoal-agents and shoal-plant
#   scripts/mutants.sh agents/src/trigger.rs agents/src/hold.rs   # only these files
#
# Each mutant is built and tested with the tests that guard the crate: its own unit tests, its
# integration tests (the Python reference of agents/tests/reference.rs among them) and the other
# package's (the plant's tests drive the agents and the other way round). A timeout counts as
# missed (cargo-mutants reports it apart; the README's figures add it to the missed). Results go
# to mutants.out/ (outcomes.json, caught.txt, missed.txt, timeout.txt, unviable.txt).
set -euo pipefail
cd "$(dirname "$0")/.."
files=()
for f in "$@"; do files+=(--file "$f"); done
exec cargo mutants \
    --package shoal-agents --package shoal-plant \
    --test-package shoal-agents --test-package shoal-plant \
    --jobs "${MUTANTS_JOBS:-2}" \
    --timeout-multiplier 3 \
    "${files[@]}"
