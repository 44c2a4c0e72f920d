#!/usr/bin/env bash
# Installs what building and running dofray needs on Debian 12: Mesa's lavapipe (Vulkan on the
# CPU), the Vulkan loader, the Khronos validation layer, SPIRV-Tools (spirv-val) and what the
# shaderc crate needs to build glslang from source (cmake, ninja, python3); Xvfb (and xauth, for
# xvfb-run in tools/view_speed.sh and tools/viewer_screenshot.sh) and the X11
# client libraries winit loads at run time, for `dofray view` and its tests (tools/tests/viewer.rs).
set -euo pipefail
pkgs="mesa-vulkan-drivers libvulkan-dev vulkan-validationlayers spirv-tools glslang-tools cmake ninja-build python3 g++ xvfb xauth libxkbcommon-x11-0 libxcursor1 libxi6 libxrandr2 libx11-xcb1"
missing=""
for p in $pkgs; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
if [ -n "$missing" ]; then
    SUDO=""
    [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $missing
fi
command -v cargo >/dev/null || { echo "setup: cargo not found; install Rust (rustup) first" >&2; exit 1; }
