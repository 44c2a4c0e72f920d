#!/usr/bin/env bash
# The README's table of hostile inputs (section "Hostile input"): makes each input in a
# scratch directory, runs the dofray command a user would, and prints one markdown row each
# with the first line of what dofray said, its exit code, the wall time and the peak memory
# (GNU time's maximum resident set size). Nothing here is typed: rerun it to refresh the table.
#   bash tools/hostile_table.sh > /tmp/table.md
set -uo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/dofray-target}"
cargo build --release -p dofray >&2 || exit 1
dofray="$CARGO_TARGET_DIR/release/dofray"
command -v /usr/bin/time >/dev/null || { echo "needs GNU time (apt-get install time)" >&2; exit 1; }
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
mkdir -p "$dir/scene/sub"

# The inputs: glTF files written by a few lines of Python (JSON is easiest there).
python3 - "$dir" <<'PY'
import base64, json, os, struct, sys
d = sys.argv[1]; s = os.path.join(d, "scene")
pos = [0,0,0, 0,0,1, 1,0,1, 1,0,0]
quad = struct.pack("<12f", *pos) + struct.pack("<6I", 0,1,2,0,2,3)
open(os.path.join(s, "quad.bin"), "wb").write(quad)
open(os.path.join(d, "secret.bin"), "wb").write(quad)
def gltf(uri, mode=4, prims=1, nodes=1, acc=None):
    j = {"asset": {"version": "2.0"}, "buffers": [{"byteLength": 72, "uri": uri}],
         "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 48}, {"buffer": 0, "byteOffset": 48, "byteLength": 24}],
         "accessors": [{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [0,0,0], "max": [1,0,1]},
                       {"bufferView": 1, "componentType": 5125, "count": 6, "type": "SCALAR"}],
         "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1, "mode": mode}] * prims}],
         "nodes": [{"mesh": 0}] * nodes, "scenes": [{"nodes": list(range(nodes))}], "scene": 0}
    if acc: j["accessors"] = acc
    return j
data = "data:application/octet-stream;base64," + base64.b64encode(quad).decode()
cases = {
    "abs_passwd.gltf": gltf("/etc/passwd"),
    "dotdot.gltf": gltf("../secret.bin"),
    "percent.gltf": gltf("%2E%2E%2Fsecret.bin"),
    "dev_zero.gltf": gltf("/dev/zero"),
    "link_zero.gltf": gltf("zero.bin"),
    "fifo.gltf": gltf("fifo.bin"),
    "lines.gltf": gltf("quad.bin", mode=1),
    "prims.gltf": gltf(data, mode=1, prims=2000, nodes=2000),
}
sparse = struct.pack("<I3f", 0, 1.0, 0.0, 0.0)
z = gltf("data:application/octet-stream;base64," + base64.b64encode(sparse).decode())
z["buffers"][0]["byteLength"] = 16
z["bufferViews"] = [{"buffer": 0, "byteOffset": 0, "byteLength": 4}, {"buffer": 0, "byteOffset": 4, "byteLength": 12}]
z["accessors"] = [{"componentType": 5126, "count": 32000000, "type": "VEC3", "min": [0,0,0], "max": [1,0,0],
                   "sparse": {"count": 1, "indices": {"bufferView": 0, "componentType": 5125}, "values": {"bufferView": 1}}}]
z["meshes"][0]["primitives"] = [{"attributes": {"POSITION": 0}}]
cases["zeros.gltf"] = z
for name, j in cases.items():
    open(os.path.join(s, name), "w").write(json.dumps(j))
    open(os.path.join(s, name.replace(".gltf", ".toml")), "w").write(
        '[camera]\nposition = [0.5, 1, 2]\ntarget = [0.5, 0, 0.5]\nyfov_degrees = 45\n[[object]]\nfile = "%s"\n' % name)
cam = '[camera]\nposition = [0.5, 1, 2]\ntarget = [0.5, 0, 0.5]\nyfov_degrees = 45\n'
box = '[[object]]\nshape = "box"\n'
scenes = {
    "aperture.toml": cam + "aperture_radius = 3e38\n" + box,
    "colour.toml": cam + box + "material = { base_color = [3e38, 0, 0] }\n",
    "scale.toml": cam + box + "scale = 1e19\n",
    "mirror.toml": '[camera]\nposition = [0, 1, 0.2]\ntarget = [0, 0, 0]\nyfov_degrees = 60\n'
                   '[[object]]\nshape = "plane"\nsize = [40, 40]\nmaterial = { kind = "mirror" }\n',
}
for name, t in scenes.items():
    open(os.path.join(s, name), "w").write(t)
# An EXR whose header claims 10^12 pixels: a 1x1 file from dofray with its data window patched.
PY
ln -s /dev/zero "$dir/scene/zero.bin"
mkfifo "$dir/scene/fifo.bin" "$dir/fifo.exr"
s="$dir/scene"
"$dofray" render "$s/mirror.toml" --size 2x2 --spp 1 -o "$dir/tiny.exr" >/dev/null 2>&1
python3 - "$dir" <<'PY'
import struct, sys
p = sys.argv[1] + "/tiny.exr"; b = bytearray(open(p, "rb").read())
k = b"dataWindow\0box2i\0"; i = b.index(k) + len(k) + 4
b[i + 8:i + 16] = struct.pack("<ii", 999999, 999999)
open(sys.argv[1] + "/huge.exr", "wb").write(b)
PY

echo "| input | command | what dofray says (first line) | exit | time s | peak MiB |"
echo "|---|---|---|---|---|---|"
row() {
    local what=$1; shift
    local out="$dir/out.txt" t="$dir/time.txt"
    # 60 s at most: a hang shows as exit 124.
    /usr/bin/time -f "%e %M" -o "$t" timeout 60 "$@" >"$out.stdout" 2>"$out" </dev/null
    local code=$?
    local said
    said=$(grep -v -E '^(device:|validation:)' "$out" | grep -m1 . | sed "s|$dir|DIR|g; s/|/\\\\|/g" | cut -c1-220)
    [ -z "$said" ] && said=$(grep -m1 -E '^wrote' "$out.stdout" | sed "s|$dir|DIR|g")
    read -r secs kib < <(tail -n 1 "$t") || true
    local cmd="${*:2}"
    cmd=$(echo "$cmd" | sed "s|$dir|DIR|g; s|$dofray|dofray|g")
    printf '| %s | `dofray %s` | %s | %s | %s | %s |\n' "$what" "$cmd" "$said" "$code" "$secs" "$(( ${kib:-0} / 1024 ))"
}
r=(render --size 64x48 --spp 1 -o "$dir/o.exr")
row "buffer URI /etc/passwd" "$dofray" "${r[@]}" "$s/abs_passwd.toml"
row "buffer URI ../secret.bin" "$dofray" "${r[@]}" "$s/dotdot.toml"
row "buffer URI %2E%2E%2Fsecret.bin" "$dofray" "${r[@]}" "$s/percent.toml"
row "buffer URI /dev/zero" "$dofray" "${r[@]}" "$s/dev_zero.toml"
row "buffer URI: a link to /dev/zero" "$dofray" "${r[@]}" "$s/link_zero.toml"
row "buffer URI: a FIFO" "$dofray" "${r[@]}" "$s/fifo.toml"
row "scene file /dev/urandom" "$dofray" "${r[@]}" /dev/urandom
row "scene file: a FIFO" "$dofray" "${r[@]}" "$s/fifo.bin"
row "glTF of lines only" "$dofray" "${r[@]}" "$s/lines.toml"
row "2000 nodes x 2000 line primitives (60 KB)" "$dofray" "${r[@]}" "$s/prims.toml"
row "32M zero-filled vertices (a sparse accessor, 500 bytes)" "$dofray" "${r[@]}" "$s/zeros.toml"
row "aperture_radius = 3e38" "$dofray" "${r[@]}" "$s/aperture.toml"
row "base_color = [3e38, 0, 0]" "$dofray" "${r[@]}" "$s/colour.toml"
row "scale = 1e19" "$dofray" "${r[@]}" "$s/scale.toml"
row "-o x.png" "$dofray" render --size 64x48 --spp 1 -o "$dir/x.png" "$s/mirror.toml"
row "--budget-mib 0" "$dofray" "${r[@]}" --budget-mib 0 "$s/mirror.toml"
row "--budget-mib 2^60" "$dofray" "${r[@]}" --budget-mib 1152921504606846976 "$s/mirror.toml"
row "--budget-mib 1 (an 800x600 frame does not fit)" "$dofray" render --size 800x600 --spp 1 -o "$dir/o.exr" --budget-mib 1 "$s/mirror.toml"
row "EXR header claiming 10^12 pixels" "$dofray" compare "$dir/huge.exr" "$dir/tiny.exr"
row "EXR: a FIFO" "$dofray" compare "$dir/fifo.exr" "$dir/tiny.exr"
row "4K mirror frame, validation on" "$dofray" render --size 3840x2160 --spp 1 --validate -o "$dir/o.exr" "$s/mirror.toml"
