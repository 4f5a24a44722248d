#!/usr/bin/env bash
# Mutation testing of the control, physics and metrics code (cargo-mutants: `cargo install
# cargo-mutants`).
#
#   scripts/mutants.sh                                   # every mutant of shoal-agents and shoal-plant
#   scripts/mutants.sh agents/src/trigger.rs agents/src/hold.rs   # only these files
#   scripts/mutants.sh plant/src/model.rs --sharding round-robin --shard 0/6   # a sample
#   scripts/mutants.sh --metrics                         # the metrics code (the orchestrator's)
#
# Every other option is handed to cargo mutants (--shard K/N, --iterate, --output DIR, ...).
#
# A mutant of shoal-agents or shoal-plant is built and tested with the tests that guard both
# crates: their unit tests and integration tests (the Python reference of agents/tests/reference.rs
# among them; the plant's tests drive the agents' models and the other way round). The metrics
# code (orchestrator/src/metrics.rs, orchestrator/src/record/tally.rs) is tested with the
# orchestrator's unit tests of the tally and the metrics (`record::tally`, `metrics::`; the
# others parse scenarios, draw reports, write files or run benches and never reach a tally),
# built unoptimised (the `mutants` profile) from a copy of target/. The workspace's end-to-end tests are not in the loop: each mutant would rebuild
# and rerun the release binary for minutes. A timeout counts as missed (cargo-mutants reports
# it apart; the README's figures add it to the missed). The timeout is at least 60 s, so that a
# loaded machine does not turn a slow test run into one (the Python reference alone takes 14 s).
# Results go to mutants.out/ (outcomes.json, caught.txt, missed.txt, timeout.txt,
# unviable.txt) unless --output says otherwise.
set -euo pipefail
cd "$(dirname "$0")/.."
files=()
passthrough=()
metrics=0
jobs="${MUTANTS_JOBS:-2}"
while (($#)); do
    case "$1" in
        --metrics) metrics=1 ;;
        *.rs) files+=(--file "$1") ;;
        --jobs | -j)
            jobs="$2"
            shift
            ;;
        --shard | --sharding | --output | -o | --timeout | --re | -F)
            passthrough+=("$1" "$2")
            shift
            ;;
        *) passthrough+=("$1") ;;
    esac
    shift
done
# Every run: the jobs, and a timeout of 3× the unmutated tests' time, at least 60 s.
common=(--jobs "$jobs" --timeout-multiplier 3 --minimum-test-timeout 60)
if ((metrics)); then
    if ((${#files[@]})); then
        echo "scripts/mutants.sh: --metrics mutates metrics.rs and record/tally.rs; give no files with it" >&2
        exit 2
    fi
    exec cargo mutants \
        --package shoal-orchestrator --test-package shoal-orchestrator \
        --copy-target true --profile mutants \
        --file orchestrator/src/metrics.rs --file orchestrator/src/record/tally.rs \
        "${common[@]}" "${passthrough[@]}" -- -- record::tally metrics::
fi
exec cargo mutants \
    --package shoal-agents --package shoal-plant \
    --test-package shoal-agents --test-package shoal-plant \
    "${common[@]}" "${files[@]}" "${passthrough[@]}"
