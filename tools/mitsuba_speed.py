#!/usr/bin/env python3
"""Time to equal error: dofray's two tracers against Mitsuba 3 on the same scene.

Where it fits: the peer a CPU user would pick instead of dofray. `dofray export-mitsuba`
writes EXPORT_DIR/scene.xml (see tools/mitsuba_check.sh); this script renders it with Mitsuba at
a high sample count as the ground truth, then renders it with Mitsuba, dofray's reference tracer
and dofray's layered tracer at each of a few sample counts, times each (a warm render: the
second of two for Mitsuba, whose kernels are compiled on the first; `dofray render --warmup 1`
for dofray, whose shaders are compiled on the first use of each pipeline), measures its PSNR
against the ground truth, and reports, per renderer, the time it needs to reach a target PSNR
(interpolated between the two sample counts around it, linearly in log time). Prints Markdown.

    PSNR = 10 log10(1 / MSE) over linear RGB, peak 1 (as tools/mitsuba_compare.py)

Not part of CI: needs `pip install mitsuba numpy` (and Debian's libllvm19 for llvm_ad_rgb).
"""

import argparse
import math
import os
import re
import subprocess
import sys
import time


def psnr(np, a, b):
    d = a.astype(np.float64) - b.astype(np.float64)
    mse = float(np.mean(d * d))
    return float("inf") if mse == 0 else 10.0 * math.log10(1.0 / mse)


def read_rgb(mi, np, path):
    bmp = mi.Bitmap(path).convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.Float32, srgb_gamma=False)
    return np.nan_to_num(np.array(bmp, dtype=np.float32), nan=0.0, posinf=0.0, neginf=0.0)


def time_to(target, points):
    """Seconds to reach `target` dB from (seconds, dB) points, or None when no two bracket it."""
    pts = sorted(points)
    for (t0, p0), (t1, p1) in zip(pts, pts[1:]):
        if p0 < target <= p1 and p1 > p0:
            f = (target - p0) / (p1 - p0)
            return math.exp(math.log(t0) + f * (math.log(t1) - math.log(t0)))
    reached = [t for t, p in pts if p >= target]
    return min(reached) if reached else None


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("export_dir", help="directory holding scene.xml (dofray export-mitsuba)")
    ap.add_argument("scene", help="the dofray scene file the export came from")
    ap.add_argument("--dofray", required=True, help="the dofray program")
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--spp", default="4,16,64,256", help="sample counts, comma-separated")
    ap.add_argument("--truth-spp", type=int, default=1024)
    ap.add_argument("--target-db", type=float, default=34.7)
    ap.add_argument("--variant", default="llvm_ad_rgb")
    ap.add_argument("--out", default="out/mitsuba_speed")
    args = ap.parse_args()

    import numpy as np
    import mitsuba as mi

    mi.set_variant(args.variant)
    os.makedirs(args.out, exist_ok=True)
    scene = mi.load_file(os.path.join(args.export_dir, "scene.xml"))
    truth_path = os.path.join(args.out, f"truth_{args.truth_spp}.exr")
    if os.path.isfile(truth_path):
        truth = read_rgb(mi, np, truth_path)
    else:
        truth = np.array(mi.render(scene, spp=args.truth_spp), dtype=np.float32)[..., :3]
        mi.Bitmap(truth, mi.Bitmap.PixelFormat.RGB).write(truth_path)

    rows = {"mitsuba " + args.variant: [], "dofray reference": [], "dofray layered": []}
    for spp in [int(s) for s in args.spp.split(",")]:
        mi.render(scene, spp=spp)  # compiles the kernels of this sample count
        t0 = time.time()
        img = np.array(mi.render(scene, spp=spp), dtype=np.float32)[..., :3]
        rows["mitsuba " + args.variant].append((spp, time.time() - t0, psnr(np, img, truth)))
        for tracer in ("reference", "layered"):
            exr = os.path.join(args.out, f"{tracer}_{spp}.exr")
            r = subprocess.run(
                [args.dofray, "render", args.scene, "--tracer", tracer, "--size", args.size, "--spp", str(spp), "--warmup", "1", "--bounces", "1", "-o", exr],
                capture_output=True, text=True, check=True)
            wall = float(re.search(r"wall clock\s+([\d.]+) ms", r.stdout).group(1)) / 1e3
            rows["dofray " + tracer].append((spp, wall, psnr(np, read_rgb(mi, np, exr), truth)))

    print(f"Ground truth: Mitsuba {mi.__version__} {args.variant} at {args.truth_spp} samples; {args.size}.\n")
    print("| renderer | samples | seconds | PSNR dB |")
    print("|---|---|---|---|")
    for name, pts in rows.items():
        for spp, t, p in pts:
            print(f"| {name} | {spp} | {t:.3f} | {p:.2f} |")
    print(f"\n| renderer | seconds to {args.target_db} dB |")
    print("|---|---|")
    for name, pts in rows.items():
        t = time_to(args.target_db, [(t, p) for _, t, p in pts])
        print(f"| {name} | {'not reached' if t is None else f'{t:.3f}'} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
