#!/usr/bin/env bash
# Frame rate and lens samples per second of `dofray view` at 800x600 for both tracers: 30 s of
# progressive refinement each (a 1000-sample target that is never reached, batches sized to the
# default 50 ms target), in Xvfb, on the device the loader lists first by preference. Prints the
# viewer's summary line of each run.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/dofray-target}"
cargo build --release -p dofray
for tracer in reference layered; do
    echo "$tracer:"
    xvfb-run -a -s "-screen 0 1024x768x24" "$CARGO_TARGET_DIR/release/dofray" view --tracer "$tracer" --size 800x600 \
        --spp 1000 --exit-after "${SECONDS_EACH:-30}" "$@" | grep -E '^(device|present|summary)'
done
