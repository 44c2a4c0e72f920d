#!/usr/bin/env bash
# Installs what building and running dofray needs on Debian 12: Mesa's lavapipe (Vulkan on the
# CPU), the Vulkan loader, the Khronos validation layer, SPIRV-Tools (spirv-val) and what the
# shaderc crate needs to build glslang from source (cmake, ninja, python3); Xvfb (and xauth, for
# xvfb-run in tools/view_speed.sh and tools/viewer_screenshot.sh) and the X11 client libraries
# winit loads at run time, for `dofray view` and its tests (tools/tests/viewer.rs); then builds
# shaderc's C++ once into a cache outside the clone and links it at target/shaderc, where every
# cargo profile finds it (.cargo/config.toml).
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

# One build of libshaderc_combined.a per shaderc-sys version, shared by every clone and profile.
cd "$(dirname "$0")/.."
version=$(awk '/^name = "shaderc-sys"$/ { getline; gsub(/[^0-9.]/, ""); print; exit }' Cargo.lock)
cache="${DOFRAY_SHADERC_CACHE:-$HOME/.cache/dofray-shaderc}/shaderc-sys-$version"
if [ ! -f "$cache/libshaderc_combined.a" ]; then
    mkdir -p "$cache"
    # A release build of this version already made by cargo (the target directory the README
    # names) is the same library; otherwise shaderc-sys builds it, forced to source by a
    # search directory that does not exist.
    target="${CARGO_TARGET_DIR:-$HOME/.cache/dofray-target}"
    built=$(ls -t "$target"/release/build/shaderc-sys-*/out/lib/libshaderc_combined.a 2>/dev/null | head -n 1 || true)
    if [ -z "$built" ] || ! grep -q "shaderc-sys-$version" "$(dirname "$(dirname "$(dirname "$built")")")/output" 2>/dev/null; then
        echo "setup: building glslang and SPIRV-Tools (shaderc-sys $version) once, into $cache" >&2
        SHADERC_LIB_DIR=/nonexistent/build-from-source cargo build --release -p shaderc-sys --target-dir "$cache/build"
        built=$(ls -t "$cache"/build/release/build/shaderc-sys-*/out/lib/libshaderc_combined.a | head -n 1)
    fi
    cp "$built" "$cache/libshaderc_combined.a.part" && mv "$cache/libshaderc_combined.a.part" "$cache/libshaderc_combined.a"
    rm -rf "$cache/build"
fi
mkdir -p target
ln -sfn "$cache" target/shaderc
