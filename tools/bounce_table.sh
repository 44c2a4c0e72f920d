#!/usr/bin/env bash
# Time and error of the layered tracer per bounce cap (README, "Glass"): each glass or mirror
# scene rendered by both tracers at --bounces N for N = 1 .. 4 (the same lens samples), the
# layered image's PSNR against the reference at the same N (the image-space method's error)
# and against the reference at the default cap (the error a user sees: method and truncation),
# beside the reference's own truncation error at N; wall-clock times after a warm-up run
# (WARMUP, default 1); the rays of the layered frame's later bounces and its peak memory.
# Usage: tools/bounce_table.sh [SIZE] [SPP] [SCENE[:fresnel] ...]
#        (defaults 320x240 36 glass_spheres glass_spheres:fresnel glass_dragon mirror_corridor)
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/dofray-target}"
size="${1:-320x240}"; shift || true
spp="${1:-36}"; shift || true
warmup="${WARMUP:-1}"
scenes=("$@")
[ ${#scenes[@]} -gt 0 ] || scenes=(glass_spheres glass_spheres:fresnel glass_dragon mirror_corridor)
cargo build --release -p dofray -q
bin="$CARGO_TARGET_DIR/release/dofray"
out=out/bounce_table
mkdir -p "$out"
psnr() { "$bin" compare "$1" "$2" | awk '/^PSNR/ {print $2}'; }
wall() { awk '/wall clock/ {printf "%.2f", $3 / 1000}'; }

echo "| scene | glass | bounces | reference (s) | layered (s) | speed-up | PSNR vs reference at N (dB) | PSNR vs reference at 16 (dB) | reference at N vs 16 (dB) | later-bounce rays | layered peak MiB |"
echo "|---|---|---|---|---|---|---|---|---|---|---|"
for entry in "${scenes[@]}"; do
    name="${entry%%:*}"
    glass=refract
    [ "$entry" != "$name" ] && glass="${entry#*:}"
    tag="${name}_${glass}_${size}_${spp}"
    common=(--glass "$glass" --size "$size" --spp "$spp")
    "$bin" render "scenes/$name.toml" --tracer reference --bounces 16 "${common[@]}" -o "$out/${tag}_reference_16.exr" > /dev/null
    for n in 1 2 3 4; do
        ref=$("$bin" render "scenes/$name.toml" --tracer reference --bounces "$n" --warmup "$warmup" "${common[@]}" -o "$out/${tag}_reference_$n.exr")
        lay=$("$bin" render "scenes/$name.toml" --tracer layered --bounces "$n" --warmup "$warmup" "${common[@]}" -o "$out/${tag}_layered_$n.exr")
        tr=$(echo "$ref" | wall)
        tl=$(echo "$lay" | wall)
        rays=$(echo "$lay" | awk '/^  bounce [0-9]+:/ {s += $3} END {print s + 0}')
        peak=$(echo "$lay" | awk '/peak device memory/ {print $4}')
        speedup=$(awk -v a="$tr" -v b="$tl" 'BEGIN {printf "%.2f", a / b}')
        echo "| $name | $glass | $n | $tr | $tl | $speedup | $(psnr "$out/${tag}_layered_$n.exr" "$out/${tag}_reference_$n.exr") | $(psnr "$out/${tag}_layered_$n.exr" "$out/${tag}_reference_16.exr") | $(psnr "$out/${tag}_reference_$n.exr" "$out/${tag}_reference_16.exr") | $rays | $peak |"
    done
done
"$bin" devices | head -2 | tail -1
