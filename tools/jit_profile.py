#!/usr/bin/env python3
"""Where lavapipe's compiled kernels spend a render's time, instruction by instruction.

perf sees lavapipe's kernels as anonymous JIT code ("[JIT] tid N") without symbols. This script
runs `dofray render` with the arguments given, samples it with `perf record -e cpu-clock` for a
while once the render has started, copies every anonymous executable mapping of the process
out of /proc/PID/mem in the middle of that window (the kernels, as LLVM emitted them), and then
attributes the samples to those code regions: each region's share of the samples, and for the
largest ones the hottest instructions and 40-instruction windows, disassembled with objdump.
A region is one kernel (or a part of one); which pass it is shows from its share against the
render's own timing report, which is printed too. Needs perf, objdump and the right to read
the process's memory (root, or ptrace_scope 0). A measuring tool: nothing in the tests uses it.

Usage: tools/jit_profile.py [--start S] [--seconds N] [--top K] [--out DIR] -- RENDER-ARGS...
  e.g. tools/jit_profile.py -- scenes/water.toml --tracer layered --size 320x240 --spp 100 --warmup 6
The render must run longer than START + SECONDS (more --warmup frames make it so).
"""
import argparse
import collections
import os
import re
import subprocess
import sys
import time


def executable_regions(pid):
    regions = []
    with open(f"/proc/{pid}/maps") as maps:
        for line in maps:
            parts = line.split()
            perms, path = parts[1], (parts[5] if len(parts) > 5 else "")
            if "x" in perms and (path == "" or path.startswith("[anon")):
                lo, hi = (int(x, 16) for x in parts[0].split("-"))
                regions.append((lo, hi))
    return regions


def dump_regions(pid, out):
    dumped = []
    with open(f"/proc/{pid}/mem", "rb") as mem:
        for lo, hi in executable_regions(pid):
            try:
                mem.seek(lo)
                data = mem.read(hi - lo)
            except OSError:
                continue
            path = os.path.join(out, f"{lo:x}.bin")
            with open(path, "wb") as f:
                f.write(data)
            dumped.append((lo, hi, path))
    return dumped


def disassemble(lo, path):
    text = subprocess.run(["objdump", "-D", "-b", "binary", "-mi386:x86-64", f"--adjust-vma={lo:#x}", path],
                          capture_output=True, text=True, check=True).stdout
    rows = []
    for line in text.splitlines():
        m = re.match(r"\s*([0-9a-f]+):\s+(?:[0-9a-f]{2} )+\s*(.*)", line)
        if m and m.group(2).strip():
            rows.append((int(m.group(1), 16), m.group(2).strip()))
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--start", type=float, default=4.0, help="seconds after launch before sampling (default 4)")
    ap.add_argument("--seconds", type=float, default=10.0, help="seconds sampled (default 10)")
    ap.add_argument("--top", type=int, default=3, help="regions shown instruction by instruction (default 3)")
    ap.add_argument("--out", default="out/jit_profile", help="where the dumps and perf data go")
    ap.add_argument("--bin", default=os.path.join(os.environ.get("CARGO_TARGET_DIR", os.path.expanduser("~/.cache/dofray-target")), "release", "dofray"))
    ap.add_argument("render", nargs=argparse.REMAINDER, help="-- then the arguments of `dofray render`")
    a = ap.parse_args()
    args = a.render[1:] if a.render[:1] == ["--"] else a.render
    os.makedirs(a.out, exist_ok=True)
    for f in os.listdir(a.out):
        if f.endswith(".bin"):
            os.remove(os.path.join(a.out, f))
    log = open(os.path.join(a.out, "render.log"), "w")
    render = subprocess.Popen([a.bin, "render", *args, "-o", os.path.join(a.out, "render.exr")], stdout=log, stderr=subprocess.STDOUT)
    time.sleep(a.start)
    if render.poll() is not None:
        sys.exit("the render ended before sampling began: give it more --warmup frames or a smaller --start")
    data = os.path.join(a.out, "perf.data")
    perf = subprocess.Popen(["perf", "record", "-q", "-e", "cpu-clock", "-F", "2000", "-p", str(render.pid), "-o", data, "--", "sleep", str(a.seconds)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(a.seconds / 2)
    regions = dump_regions(render.pid, a.out) if render.poll() is None else []
    perf.wait()
    render.wait()
    log.close()
    if not regions:
        sys.exit("the render ended before its code could be copied: give it more --warmup frames")
    ips = subprocess.run(["perf", "script", "-i", data, "-F", "ip"], capture_output=True, text=True, check=True).stdout.split()
    samples = collections.Counter(int(x, 16) for x in ips)
    total = sum(samples.values())
    per_region = collections.Counter()
    for ip, n in samples.items():
        for lo, hi, path in regions:
            if lo <= ip < hi:
                per_region[(lo, hi, path)] += n
                break
    print(open(os.path.join(a.out, "render.log")).read().rstrip())
    print(f"\n{total} samples; in JIT code copied from the process: {sum(per_region.values())}")
    print("region            bytes   samples  share")
    for (lo, hi, path), n in per_region.most_common(12):
        print(f"{lo:#x}  {hi - lo:7d}  {n:8d}  {100 * n / total:5.1f}%")
    for (lo, hi, path), n in per_region.most_common(a.top):
        rows = disassemble(lo, path)
        print(f"\nregion {lo:#x} ({100 * n / total:.1f}% of the samples): hottest instructions")
        for addr, ins in sorted(rows, key=lambda r: -samples.get(r[0], 0))[:15]:
            print(f"  {samples.get(addr, 0):6d}  {addr:#x}  {ins}")
        w = 40
        windows = [(sum(samples.get(r[0], 0) for r in rows[i:i + w]), i) for i in range(0, max(len(rows) - w, 1), w)]
        print(f"  hottest {w}-instruction windows (samples, first address):")
        for s, i in sorted(windows, reverse=True)[:8]:
            print(f"  {s:6d}  {rows[i][0]:#x}")
        print("  (lock-prefixed atomics: {} samples at or just after them)".format(
            sum(samples.get(rows[j][0], 0) for i, (_, ins) in enumerate(rows) if ins.startswith("lock") for j in range(i, min(i + 2, len(rows))))))


if __name__ == "__main__":
    main()
