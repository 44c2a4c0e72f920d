#!/usr/bin/env bash
# Whether `--bounces 1` still renders what the one-bounce tracer did, bit for bit: renders every
# scene that existed before `--bounces` (issue 13) with an older dofray binary (OLD, built from a
# commit before it) and with this checkout's at --bounces 1 (reference refract, reference
# Fresnel, layered), and prints `dofray compare`'s PSNR of each pair ("inf (identical)" for
# equal pixels). Also a check for the layered tracer's later bounces (engine/src/secondary/
# bounces.rs): its images at one bounce must not move either, in both glass modes.
# Usage: tools/one_bounce_check.sh OLD_BINARY [SIZE] [SPP]   (defaults 160x120 8)
set -euo pipefail
cd "$(dirname "$0")/.."
old="$1"; size="${2:-160x120}"; spp="${3:-8}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/dofray-target}"
cargo build --release -p dofray -q
new="$CARGO_TARGET_DIR/release/dofray"
# An older binary that knows --bounces (issue 13's reference) is run at one bounce too.
old_bounces=()
if "$old" render --help | grep -q -- '--bounces'; then old_bounces=(--bounces 1); fi
out=out/one_bounce
mkdir -p "$out"
for s in sphere_mirror teapot_mirror dragon_mirror thin_posts water scaling_10k; do
    for mode in refract fresnel layered layered_fresnel; do
        case $mode in
            layered) args=(--tracer layered) ;;
            layered_fresnel) args=(--tracer layered --glass fresnel) ;;
            *) args=(--glass "$mode") ;;
        esac
        "$old" render "scenes/$s.toml" --size "$size" --spp "$spp" "${old_bounces[@]}" "${args[@]}" -o "$out/${s}_${mode}_old.exr" > /dev/null 2>&1
        "$new" render "scenes/$s.toml" --size "$size" --spp "$spp" --bounces 1 "${args[@]}" -o "$out/${s}_${mode}_new.exr" > /dev/null 2>&1
        echo "$s $mode: $("$new" compare "$out/${s}_${mode}_new.exr" "$out/${s}_${mode}_old.exr" | grep PSNR)"
    done
done
