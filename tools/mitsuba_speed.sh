#!/usr/bin/env bash
# Time to equal error against Mitsuba 3 (tools/mitsuba_speed.py): the mirror-sphere scene in
# unlit mode at 320x240, Mitsuba's llvm_ad_rgb at 1024 samples as the ground truth, then
# Mitsuba, dofray's reference tracer and its layered tracer at 4, 16, 64 and 256 samples, and
# the time each needs to reach 34.7 dB. Needs `pip install mitsuba numpy` and Debian's
# libllvm19. Not part of CI.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/dofray-target}"
out=out/mitsuba_speed
mkdir -p "$out"
cargo build --release -p dofray -q
bin="$CARGO_TARGET_DIR/release/dofray"
"$bin" export-mitsuba scenes/sphere_mirror.toml -o "$out/export" --size 320x240 --spp 1024 --unlit --bounces 1 > /dev/null
python3 tools/mitsuba_speed.py "$out/export" scenes/sphere_mirror.toml --dofray "$bin" --out "$out" "$@"
