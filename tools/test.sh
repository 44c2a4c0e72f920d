#!/usr/bin/env bash
# The test command: every test of the workspace on the Vulkan device the loader lists first by
# preference (lavapipe on a machine without a GPU), with the validation layer on in each.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/dofray-target}"
cargo build --release --workspace --all-targets
"$CARGO_TARGET_DIR/release/dofray" validate-shaders
cargo test --release --workspace
