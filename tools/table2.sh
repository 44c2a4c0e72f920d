#!/usr/bin/env bash
# The paper's Table 2: each scene rendered by the reference and by the layered tracer (one run
# each), the layered frame's GPU time split into the paper's columns, its error against the
# reference at the same lens samples, and the frame's peak device memory. Prints a Markdown
# table. Usage:
#   tools/table2.sh [WxH] [SPP] [SCENE[:fresnel]...]
# Both tracers follow the paper's one-bounce model (the reference at --bounces 1, what the
# layered tracer traces), so that the error is the image-space method's alone.
# Defaults: 800x600, 100 lens samples, teapot_mirror dragon_mirror water water:fresnel
# (":fresnel" renders both tracers with --glass fresnel). Each render is timed after WARMUP
# frames thrown away (1 by default: lavapipe compiles a pipeline's shader on its first use).
# LAYERED_ARGS adds arguments to the layered tracer's renders (LAYERED_ARGS=--no-tile-classes
# for the primary trace with one kernel).
#
# Columns: primary rays = every primary/* pass (camera layers, N-buffers, the primary trace with
# its marking); clustering = secondary/specular_* and secondary/classify_*; representation =
# the clusters' layered images (secondary/layers/*, cluster_surface, cull_layers); secondary rays
# = the clusters' ray batches (secondary/marked_pixels, spawn, trace, bvh/trace, gather). Frame = wall clock of the frame.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/dofray-target}"
size="${1:-800x600}"; shift || true
spp="${1:-100}"; shift || true
warmup="${WARMUP:-1}"
read -r -a layered_args <<< "${LAYERED_ARGS:-}"
scenes=("$@")
[ ${#scenes[@]} -gt 0 ] || scenes=(teapot_mirror dragon_mirror water water:fresnel)
cargo build --release -p dofray -q
bin="$CARGO_TARGET_DIR/release/dofray"
out=out/table2
mkdir -p "$out"

sum() { awk -v re="$1" '$1 ~ re && $3 == "ms" {s += $2} END {printf "%.1f", s / 1000}'; }

echo "| scene | glass | triangles | clusters | primary rays (s) | clustering (s) | representation (s) | secondary rays (s) | frame (s) | reference (s) | speed-up | PSNR (dB) | rel MSE | peak MiB |"
echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
for entry in "${scenes[@]}"; do
    name="${entry%%:*}"
    glass=refract
    [ "$entry" != "$name" ] && glass="${entry#*:}"
    tag="${name}_${glass}_${size}_${spp}"
    ref=$("$bin" render "scenes/$name.toml" --tracer reference --glass "$glass" --bounces 1 --size "$size" --spp "$spp" --warmup "$warmup" -o "$out/${tag}_reference.exr")
    lay=$("$bin" render "scenes/$name.toml" --tracer layered --glass "$glass" --bounces 1 --size "$size" --spp "$spp" --warmup "$warmup" "${layered_args[@]}" -o "$out/${tag}_layered.exr")
    cmp=$("$bin" compare "$out/${tag}_layered.exr" "$out/${tag}_reference.exr")
    tri=$(echo "$lay" | awk '/lens samples,/ {for (i = 1; i <= NF; i++) if ($i ~ /^triangles/) print $(i - 1)}')
    clusters=$(echo "$lay" | awk '/secondary:/ {for (i = 1; i <= NF; i++) if ($i ~ /^clusters/) print $(i - 1)}')
    primary=$(echo "$lay" | sum '^primary/')
    clustering=$(echo "$lay" | sum '^secondary/(specular|classify)')
    representation=$(echo "$lay" | sum '^secondary/(layers/|cluster_surface|cull_layers)')
    secondary=$(echo "$lay" | sum '^secondary/(marked_pixels|spawn|trace|bvh/trace|gather)$')
    frame=$(echo "$lay" | awk '/wall clock/ {printf "%.1f", $3 / 1000}')
    reference=$(echo "$ref" | awk '/wall clock/ {printf "%.1f", $3 / 1000}')
    peak=$(echo "$lay" | awk '/peak device memory/ {print $4}')
    psnr=$(echo "$cmp" | awk '/^PSNR/ {print $2}')
    relmse=$(echo "$cmp" | awk '/^rel MSE/ {print $3}')
    speedup=$(awk -v a="$reference" -v b="$frame" 'BEGIN {printf "%.2f", a / b}')
    echo "| $name | $glass | $tri | ${clusters:-0} | $primary | $clustering | $representation | $secondary | $frame | $reference | $speedup | $psnr | $relmse | $peak |"
done
"$bin" devices | head -2 | tail -1
