#!/usr/bin/env bash
# The survivors of a mutation run through the end-to-end tests.
#
#   scripts/mutants-e2e.sh mutants.out                 # every missed or timed-out mutant, golden.rs
#   scripts/mutants-e2e.sh mutants.out golden paper_mission   # other tests of tests/tests/
#   MUTANTS_E2E_MAX=3 scripts/mutants-e2e.sh mutants.out      # the first three only
#
# scripts/mutants.sh tests each mutant with the unit and integration tests of shoal-agents and
# shoal-plant; the workspace's end-to-end tests (tests/tests/, the release binary on real runs)
# would cost each of a thousand mutants minutes. This is the second stage: every mutant those
# tests missed (or timed out on) is applied to a scratch worktree of HEAD, the release binary is
# rebuilt, and the given end-to-end tests run on it. `golden` (the default) runs every scenario
# of scenarios/ and the embedded paper mission in both engines and compares trace_digest,
# channel_digest and both CSV files with their golden values: a mutant that changes any run's
# trace is caught. A mutant whose diff no longer applies to HEAD (the file changed since the
# mutation run) is reported as stale, not tested.
#
# Prints one line per mutant (caught / missed / stale) and a count; writes e2e.txt into the
# outcomes folder. Each mutant costs a release build of the crates above the mutated one and
# the tests' time (about 5 min here); the first build of the scratch worktree about 8 min.
set -euo pipefail
out="${1:?usage: scripts/mutants-e2e.sh MUTANTS_OUT_DIR [TEST…] (a cargo-mutants output folder)}"
shift
tests=("$@")
((${#tests[@]})) || tests=(golden)
[[ -f "$out/outcomes.json" ]] || {
    echo "scripts/mutants-e2e.sh: $out/outcomes.json: no such file (give the folder cargo mutants wrote)" >&2
    exit 2
}
out=$(cd "$out" && pwd)
cd "$(dirname "$0")/.."
root=$(pwd)
scratch=$(mktemp -d /tmp/shoal-mutants-e2e-XXXXXX)
git worktree add --quiet --detach "$scratch/tree" HEAD
cleanup() {
    git -C "$root" worktree remove --force "$scratch/tree" 2>/dev/null || true
    rm -rf "$scratch"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM
# Its own target: never a build of the main tree's sources against the worktree's.
export CARGO_TARGET_DIR="$scratch/target"

# name <TAB> mutated file <TAB> diff path, for every missed or timed-out mutant.
python3 - "$out/outcomes.json" "${MUTANTS_E2E_MAX:-0}" > "$scratch/survivors.tsv" <<'EOF'
import json, sys
outcomes = json.load(open(sys.argv[1]))["outcomes"]
limit = int(sys.argv[2])
rows = [
    (o["scenario"]["Mutant"]["name"], o["scenario"]["Mutant"]["file"], o["diff_path"])
    for o in outcomes
    if o.get("summary") in ("MissedMutant", "Timeout") and isinstance(o.get("scenario"), dict)
]
for name, file, diff in rows[: limit or None]:
    print(f"{name}\t{file}\t{diff}")
EOF
total=$(wc -l < "$scratch/survivors.tsv")
echo "$total survivor(s) of $out through: ${tests[*]}"
: > "$out/e2e.txt"
caught=0 missed=0 stale=0
# cargo-mutants' diffs name the file on the `---` line only (`+++` holds the mutation's name).
apply() { patch --quiet --force -d "$scratch/tree" -p0 "$@" "$file" < "$out/$diff" > /dev/null; }
while IFS=$'\t' read -r name file diff; do
    if ! apply --dry-run; then
        verdict=stale
        stale=$((stale + 1))
    else
        apply
        args=()
        for t in "${tests[@]}"; do args+=(--test "$t"); done
        if (cd "$scratch/tree" && cargo build --release --quiet 2>"$scratch/build.log"); then
            if (cd "$scratch/tree" && cargo test --release --quiet -p shoal-tests "${args[@]}" \
                > "$scratch/test.log" 2>&1); then
                verdict=missed
                missed=$((missed + 1))
            else
                verdict=caught
                caught=$((caught + 1))
            fi
        else
            # cargo-mutants built it, so a failure here is this machine's, not the mutant's.
            echo "scripts/mutants-e2e.sh: the release build failed with $name applied:" >&2
            tail -5 "$scratch/build.log" >&2
            exit 3
        fi
        git -C "$scratch/tree" checkout --quiet -- . && git -C "$scratch/tree" clean -fdq
    fi
    echo "$verdict  $name" | tee -a "$out/e2e.txt"
done < "$scratch/survivors.tsv"
echo "end-to-end ($(IFS=,; echo "${tests[*]}")): $caught caught, $missed missed, $stale stale of $total" \
    | tee -a "$out/e2e.txt"
