#!/usr/bin/env bash
# The independent check of the reference tracer (issue 2): the mirror-sphere scene in unlit mode
# at 320x240, dofray's reference at 1024 lens samples against Mitsuba 3's path integrator
# (max_depth 2) at 1024 samples, both box-filtered. Needs `pip install mitsuba numpy` and, for
# the fast variant, Debian's libllvm19. Not part of CI.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/dofray-target}"
out=out/mitsuba
mkdir -p "$out"
cargo build --release -p dofray -q
bin="$CARGO_TARGET_DIR/release/dofray"
"$bin" render scenes/sphere_mirror.toml --size 320x240 --spp 1024 -o "$out/ours.exr"
"$bin" export-mitsuba scenes/sphere_mirror.toml -o "$out/export" --size 320x240 --spp 1024 --unlit
python3 tools/mitsuba_compare.py "$out/export" "$out/ours.exr" --spp 1024 --out "$out" --max-relmse 2e-3
