#!/usr/bin/env bash
# How many specular bounces the reference tracer needs: renders each glass or mirror scene with
# --bounces N for N = 1 .. MAX and prints the PSNR of N against N + 1 (the same lens samples at
# every N, so that the difference is the bounces' alone). The README's "Glass" table; the
# default, RenderSettings::bounces, is where every scene is past 50 dB.
# Usage: tools/bounce_convergence.sh [MAX] [SIZE] [SPP] [GLASS]   (defaults 12 160x120 16 refract)
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/dofray-target}"
max="${1:-12}"; size="${2:-160x120}"; spp="${3:-16}"; glass="${4:-refract}"
cargo build --release -p dofray -q
bin="$CARGO_TARGET_DIR/release/dofray"
out=out/bounces
mkdir -p "$out"
for scene in glass_dragon glass_spheres thin_glass mirror_corridor attenuation_test transmission_test water teapot_mirror; do
    line="$scene ($glass):"
    for n in $(seq 1 $((max + 1))); do
        "$bin" render "scenes/$scene.toml" --size "$size" --spp "$spp" --glass "$glass" --bounces "$n" -o "$out/${scene}_$n.exr" > /dev/null 2>&1
        if [ "$n" -gt 1 ]; then
            p=$("$bin" compare "$out/${scene}_$((n - 1)).exr" "$out/${scene}_$n.exr" | awk '/PSNR/ {print $2}')
            line="$line $((n - 1))->$n: $p"
        fi
    done
    echo "$line"
done
