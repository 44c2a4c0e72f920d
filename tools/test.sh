#!/usr/bin/env bash
# The test command: every test of the workspace on the Vulkan device the loader lists first by
# preference (lavapipe on a machine without a GPU), with the validation layer on in each, then
# `dofray validate-shaders`. Ends with the total over every test binary, one line.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/dofray-target}"
cargo build --release --workspace --all-targets
"$CARGO_TARGET_DIR/release/dofray" validate-shaders
log=$(mktemp)
set +e
cargo test --release --workspace 2>&1 | tee "$log"
status=${PIPESTATUS[0]}
set -e
awk '/^test result:/ { for (i = 1; i <= NF; i++) { if ($(i) ~ /^passed;?$/) p += $(i-1); if ($(i) ~ /^failed;?$/) f += $(i-1) } }
     END { printf "%d passed, %d failed\n", p, f }' "$log"
rm -f "$log"
exit "$status"
