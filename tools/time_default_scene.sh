#!/usr/bin/env bash
# Times the bundled default scene with the reference tracer: RUNS renders at 800x600 with 100
# lens samples, printing each run's GPU time of the trace pass and the median. Usage:
#   tools/time_default_scene.sh [RUNS] [extra dofray render flags...]
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/dofray-target}"
runs="${1:-5}"; shift || true
cargo build --release -p dofray -q
bin="$CARGO_TARGET_DIR/release/dofray"
times=()
for i in $(seq "$runs"); do
    out=$("$bin" render --size 800x600 --spp 100 -o out/default.exr "$@")
    t=$(echo "$out" | awk '/wall clock/ {print $3}')
    echo "run $i: $(echo "$out" | awk '/reference\/trace/ {print $2}') ms trace, $t ms wall"
    times+=("$t")
done
printf '%s\n' "${times[@]}" | sort -g | awk '{a[NR]=$1} END {print "median wall clock: " a[int((NR+1)/2)] " ms over " NR " runs"}'
"$bin" devices | head -3
