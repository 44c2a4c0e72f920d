#!/usr/bin/env bash
# The README's screenshot of `dofray view` (scenes/renders/viewer.png): a scripted run in Xvfb
# on the default scene at 800x600: a click on the teapot, the aperture doubled (`]`), 24 lens
# samples, then the window as shown (readout included), validation layer on.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/dofray-target}"
cargo build --release -p dofray
script=$(mktemp)
printf 'f1 click 400 330\nf2 key ]\n' > "$script"
xvfb-run -a -s "-screen 0 1024x768x24" "$CARGO_TARGET_DIR/release/dofray" view --size 800x600 --spp 24 \
    --validate --script "$script" --frames 60 --screenshot scenes/renders/viewer.png
rm -f "$script" scenes/renders/viewer.exr
