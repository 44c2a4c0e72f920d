#!/usr/bin/env python3
"""Render a dofray Mitsuba export with Mitsuba 3 and compare it with our EXR.

Where it fits: the independent check of the reference tracer (engine/ARCHITECTURE.md). `dofray export-mitsuba`
(engine/src/export/mitsuba.rs) writes EXPORT_DIR/scene.xml with PLY meshes; this script renders
it, and prints relMSE and PSNR between our image (a) and Mitsuba's (b), both linear RGB:

    relMSE = mean over pixels and channels of (a - b)^2 / (b^2 + 0.01)
    PSNR   = 10 log10(1 / MSE)            (linear values, peak 1)

It writes mitsuba.exr, mitsuba.png, ours.png, diff.exr (|a - b|) and diff.png (relative error
per pixel as a heat map, 0 black .. >= 0.25 white) into --out (default: EXPORT_DIR).

Not part of CI (needs `pip install mitsuba numpy`; minutes of CPU per image). Variants:
`llvm_ad_rgb` (vectorised and multi-threaded; needs libLLVM >= 16 where Dr.Jit can find it: on
Debian bookworm `apt-get install libllvm19`, from bookworm main) or `scalar_rgb` (needs nothing,
several times slower). `--variant auto` (default) tries llvm_ad_rgb on a tiny scene in a child
process first (an unusable LLVM aborts the process rather than raising) and falls back to
scalar_rgb. Measured on the 2-core dev machine at 200x150: llvm_ad_rgb 7-11 M samples/s,
scalar_rgb 2.4 M samples/s.

Exit status: 0, or 1 when --max-relmse is given and exceeded, 2 on bad input.
"""

import argparse
import os
import subprocess
import sys
import time

PROBE = r"""
import mitsuba as mi
mi.set_variant('llvm_ad_rgb')
s = mi.load_dict({'type': 'scene', 'integrator': {'type': 'path', 'max_depth': 3},
    'sensor': {'type': 'thinlens', 'aperture_radius': 0.1, 'focus_distance': 3.0,
               'film': {'type': 'hdrfilm', 'width': 8, 'height': 8, 'rfilter': {'type': 'box'}},
               'sampler': {'type': 'independent', 'sample_count': 4}},
    'sphere': {'type': 'sphere', 'bsdf': {'type': 'conductor'}},
    'env': {'type': 'constant'}})
img = mi.render(s)
print(float(mi.TensorXf(img).numpy().mean()))
"""


def pick_variant(requested):
    if requested != "auto":
        return requested
    try:
        r = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=300)
        if r.returncode == 0:
            return "llvm_ad_rgb"
        tail = (r.stderr or r.stdout).strip().splitlines()[-1:] or ["?"]
        print(f"llvm_ad_rgb unusable ({tail[0][:200]}); using scalar_rgb", file=sys.stderr)
    except subprocess.TimeoutExpired:
        print("llvm_ad_rgb probe timed out; using scalar_rgb", file=sys.stderr)
    return "scalar_rgb"


def read_rgb(mi, np, path):
    bmp = mi.Bitmap(path)
    bmp = bmp.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.Float32, srgb_gamma=False)
    return np.array(bmp, dtype=np.float32)


def write_png(mi, np, path, rgb):
    # Clamp to [0, 1]; Bitmap.write applies the sRGB curve for 8-bit PNG output.
    img = np.clip(np.nan_to_num(rgb, nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0).astype(np.float32)
    bmp = mi.Bitmap(img, mi.Bitmap.PixelFormat.RGB)
    bmp.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.UInt8, srgb_gamma=True).write(path)


def metrics(np, a, b):
    d = a.astype(np.float64) - b.astype(np.float64)
    relmse = float(np.mean(d * d / (b.astype(np.float64) ** 2 + 0.01)))
    mse = float(np.mean(d * d))
    psnr = float("inf") if mse == 0 else 10.0 * np.log10(1.0 / mse)
    return relmse, psnr, mse


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("export_dir", help="directory holding scene.xml (dofray export-mitsuba)")
    ap.add_argument("ours", help="our render, linear RGB EXR of the same size")
    ap.add_argument("--variant", default="auto", help="auto (default), llvm_ad_rgb or scalar_rgb")
    ap.add_argument("--spp", type=int, default=None, help="override the exported sample count")
    ap.add_argument("--out", default=None, help="output directory (default: export_dir)")
    ap.add_argument("--mitsuba-exr", default=None, help="reuse this Mitsuba render instead of rendering")
    ap.add_argument("--max-relmse", type=float, default=None, help="exit 1 when relMSE exceeds this")
    args = ap.parse_args()

    import numpy as np

    xml = os.path.join(args.export_dir, "scene.xml")
    if not os.path.isfile(xml) or not os.path.isfile(args.ours):
        print(f"need {xml} and {args.ours}", file=sys.stderr)
        return 2
    out = args.out or args.export_dir
    os.makedirs(out, exist_ok=True)

    variant = pick_variant(args.variant) if args.mitsuba_exr is None else "scalar_rgb"
    import mitsuba as mi

    mi.set_variant(variant)

    if args.mitsuba_exr:
        ref = read_rgb(mi, np, args.mitsuba_exr)
        print(f"mitsuba: reusing {args.mitsuba_exr}")
    else:
        scene = mi.load_file(xml)
        film = scene.sensors()[0].film()
        spp = args.spp or scene.sensors()[0].sampler().sample_count()
        t0 = time.time()
        img = mi.render(scene, spp=spp)
        ref = np.array(img, dtype=np.float32)[..., :3]
        dt = time.time() - t0
        w, h = film.size()
        print(f"mitsuba {mi.__version__} {variant}: {w}x{h} at {spp} spp in {dt:.2f} s "
              f"({w * h * spp / dt / 1e6:.2f} M samples/s)")
        mi.Bitmap(ref, mi.Bitmap.PixelFormat.RGB).write(os.path.join(out, "mitsuba.exr"))

    ours = read_rgb(mi, np, args.ours)
    if ours.shape != ref.shape:
        print(f"size mismatch: ours {ours.shape[1]}x{ours.shape[0]}, mitsuba {ref.shape[1]}x{ref.shape[0]}",
              file=sys.stderr)
        return 2
    bad = int(np.count_nonzero(~np.isfinite(ours)))
    if bad:
        print(f"warning: {bad} non-finite values in our image (set to 0 for the metrics)")
        ours = np.nan_to_num(ours, nan=0.0, posinf=0.0, neginf=0.0)

    relmse, psnr, mse = metrics(np, ours, ref)
    print(f"relMSE {relmse:.6f}  PSNR {psnr:.2f} dB  (MSE {mse:.3e})")
    mo, mr = ours.reshape(-1, 3).mean(0), ref.reshape(-1, 3).mean(0)
    print("mean RGB ours   " + " ".join(f"{c:.5f}" for c in mo))
    print("mean RGB mitsuba" + " ".join(f" {c:.5f}" for c in mr))
    # A mirrored camera convention would show up as a better match of the flipped image.
    for name, flipped in (("left-right", ours[:, ::-1]), ("up-down", ours[::-1, :])):
        r, _, _ = metrics(np, flipped, ref)
        if r < 0.5 * relmse:
            print(f"warning: our image flipped {name} matches better (relMSE {r:.6f}): a camera convention differs")

    diff = np.abs(ours - ref)
    mi.Bitmap(diff.astype(np.float32), mi.Bitmap.PixelFormat.RGB).write(os.path.join(out, "diff.exr"))
    rel = np.sqrt(np.mean(diff * diff / (ref * ref + 0.01), axis=2))
    heat = np.clip(rel / 0.25, 0.0, 1.0)
    heat_rgb = np.stack([np.clip(3 * heat, 0, 1), np.clip(3 * heat - 1, 0, 1), np.clip(3 * heat - 2, 0, 1)], axis=2)
    write_png(mi, np, os.path.join(out, "diff.png"), heat_rgb)
    write_png(mi, np, os.path.join(out, "mitsuba.png"), ref)
    write_png(mi, np, os.path.join(out, "ours.png"), ours)
    written = ([] if args.mitsuba_exr else ["mitsuba.exr"]) + ["diff.exr", "diff.png", "mitsuba.png", "ours.png"]
    print(f"wrote {', '.join(written)} to {out}")

    if args.max_relmse is not None and relmse > args.max_relmse:
        print(f"FAIL: relMSE {relmse:.6f} > {args.max_relmse}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
