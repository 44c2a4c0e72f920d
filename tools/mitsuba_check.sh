#!/usr/bin/env bash
# The independent check of the reference tracer (issues 2 and 13), dofray's reference at 1024
# lens samples against Mitsuba 3's path integrator at 1024 samples, both box-filtered, 320x240:
# - the mirror-sphere scene in unlit mode, one bounce (max_depth 2);
# - closed glass objects (scenes/glass_spheres.toml: a clear sphere, an absorbing cube, a thin
#   pane) with deep paths: our Fresnel mode at --bounces 16 against Mitsuba's dielectric,
#   thindielectric and an interior homogeneous medium (volpath) at max_depth 17.
# Needs `pip install mitsuba numpy` and, for the fast variant, Debian's libllvm19. Not part of CI.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/dofray-target}"
out=out/mitsuba
mkdir -p "$out"
cargo build --release -p dofray -q
bin="$CARGO_TARGET_DIR/release/dofray"
"$bin" render scenes/sphere_mirror.toml --size 320x240 --spp 1024 --bounces 1 -o "$out/ours.exr"
"$bin" export-mitsuba scenes/sphere_mirror.toml -o "$out/export" --size 320x240 --spp 1024 --unlit --bounces 1
python3 tools/mitsuba_compare.py "$out/export" "$out/ours.exr" --spp 1024 --out "$out" --max-relmse 2e-3

glass="$out/glass"
mkdir -p "$glass"
"$bin" render scenes/glass_spheres.toml --size 320x240 --spp 1024 --glass fresnel --bounces 16 -o "$glass/ours.exr"
"$bin" export-mitsuba scenes/glass_spheres.toml -o "$glass/export" --size 320x240 --spp 1024 --unlit --bounces 16
python3 tools/mitsuba_compare.py "$glass/export" "$glass/ours.exr" --spp 1024 --out "$glass" --max-relmse 2e-3
