#!/usr/bin/env bash
# The paper mission in the process engine quiet, then beside a real `cargo build --release` of
# this workspace (a fresh clone and target folder, so the build compiles everything), then quiet
# again: the load a developer's machine has while they work, where `shoal bench lockstep --load N`
# has busy loops. Not in CI; the figure is reported once in BENCHMARKS.md.
#
#   scripts/beside-build.sh               # uses target/release/shoal (build it first)
#   SHOAL=/path/to/shoal RUNS=4 scripts/beside-build.sh
#
# Each run is `shoal run --no-report --quiet --duration 100` (10 000 ticks); a line per run gives
# its exit status, ticks/s (ticks / wall_s of metrics.json) and trace digest, which must be the
# same in every run. The build's scratch folders are removed however the script ends.
set -euo pipefail
cd "$(dirname "$0")/.."
shoal=${SHOAL:-$PWD/target/release/shoal}
runs=${RUNS:-4}
[ -x "$shoal" ] || { echo "error: $shoal: not built (cargo build --release)" >&2; exit 2; }
scratch=$(mktemp -d)
build_pid=
cleanup() {
    if [ -n "$build_pid" ]; then kill -- "-$build_pid" 2>/dev/null || true; fi
    rm -rf "$scratch"
}
trap cleanup EXIT INT TERM

run() {
    local dir="$scratch/$1" rc=0
    "$shoal" run --no-report --quiet --duration 100 --out "$dir" > "$dir.log" 2>&1 || rc=$?
    python3 - "$dir" "$1" "$rc" <<'PY'
import json, sys
d, label, rc = sys.argv[1:]
try:
    m = json.load(open(d + "/metrics.json"))
except OSError as e:
    print(f"{label}: exit {rc}, no metrics.json ({e.strerror})")
    sys.exit()
print(f"{label}: exit {rc}, {m['ticks'] / m['wall_s']:.0f} ticks/s "
      f"({m['ticks']} ticks in {m['wall_s']:.2f} s), trace {m['trace_digest'][:16]}")
PY
}

for i in $(seq 1 "$runs"); do run "quiet-$i"; done
git clone -q . "$scratch/clone"
# Its own process group, so that the whole build (rustc, the linker) is stopped at the end.
setsid bash -c "cd '$scratch/clone' && CARGO_TARGET_DIR='$scratch/target' exec cargo build --release" \
    > "$scratch/build.log" 2>&1 &
build_pid=$!
sleep 30 # past the build's first seconds (resolving, the first small crates)
for i in $(seq 1 "$runs"); do
    kill -0 "$build_pid" 2>/dev/null || { echo "(the build ended before run $i)"; break; }
    echo "  load: $(cut -d' ' -f1-3 /proc/loadavg)"
    run "beside-build-$i"
done
kill -- "-$build_pid" 2>/dev/null || true
wait "$build_pid" 2>/dev/null || true
build_pid=
for i in $(seq 1 "$runs"); do run "quiet-again-$i"; done
