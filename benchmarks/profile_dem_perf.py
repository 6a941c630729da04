"""Where a 20-disk DEM step spends its cycles, by `perf record` on the compiled (Numba JIT) code.

    NUMBA_NUM_THREADS=1 nice -n 3 .venv/bin/python benchmarks/profile_dem_perf.py [--tree .] [--mu 0.5] [--steps 2000000]

Runs one trajectory (the pile of bench_dem_ab.py's trajectory workload, dt = 1e-4) of the code tree
`--tree` under `perf record`, copies the process's anonymous executable mappings (the JIT code) at
the end, and attributes the samples: Numba's reference-count functions (NRT_incref/NRT_decref,
found by their bytes), the rest of the JIT code by 4 KiB page (the largest pages are the pair loop
and the step loop; disassemble with `objdump -D -b binary -mi386:x86-64 OUT/seg_*.bin`), and
everything outside it (the interpreter, the garbage collector at exit, ...).  perf on this VM has
no hardware counters (cycles, branch-misses: not supported); samples are of the cpu-clock timer.
"""
import argparse
import collections
import ctypes
import json
import os
import subprocess
import sys
import time

NRT_INCREF = bytes.fromhex("b801000000f0480fc107")   # mov $1, %eax; lock xadd: the NRT segment's start


def inner(a):
    sys.path.insert(0, os.path.abspath(a.tree))
    from rvlp_hpc.dem import ContactModel, SettleParams, trajectory
    from rvlp_hpc.dem.starts import deposition_starts
    start = deposition_starts(1, 20, seed=3)[0]
    p = SettleParams(dt=1e-4)
    trajectory(start, ContactModel(mu=a.mu), 10, every=10, params=p)         # compile / load the cache
    t = time.process_time()
    trajectory(start, ContactModel(mu=a.mu), a.steps, every=a.steps, params=p)
    cpu = time.process_time() - t
    segs = []
    for line in open("/proc/self/maps"):
        f = line.split()
        if "x" in f[1] and len(f) < 6:                                     # anonymous + executable
            lo, hi = (int(v, 16) for v in f[0].split("-"))
            if hi - lo < 50_000_000:
                segs.append((lo, hi))
                with open(os.path.join(a.out, f"seg_{lo:x}.bin"), "wb") as fh:
                    fh.write(ctypes.string_at(lo, hi - lo))
    with open(os.path.join(a.out, "segs.json"), "w") as fh:
        json.dump(dict(segs=segs, cpu=cpu, steps=a.steps), fh)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tree", default=".")
    ap.add_argument("--mu", type=float, default=0.5)
    ap.add_argument("--steps", type=int, default=2_000_000)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "out", "perf"))
    ap.add_argument("--inner", action="store_true")
    a = ap.parse_args()
    if a.inner:
        return inner(a)
    os.makedirs(a.out, exist_ok=True)
    data = os.path.join(a.out, "perf.data")
    subprocess.run(["perf", "record", "-q", "-F", "4000", "-o", data, sys.executable, os.path.abspath(__file__),
                    "--inner", "--tree", a.tree, "--mu", str(a.mu), "--steps", str(a.steps), "--out", a.out],
                   check=True, env=dict(os.environ, NUMBA_NUM_THREADS="1"))
    info = json.load(open(os.path.join(a.out, "segs.json")))
    nrt = [lo for lo, hi in info["segs"]
           if open(os.path.join(a.out, f"seg_{lo:x}.bin"), "rb").read(len(NRT_INCREF)) == NRT_INCREF]
    ips = subprocess.run(["perf", "script", "-i", data, "-F", "ip"], capture_output=True, text=True,
                         check=True).stdout.split()
    where = collections.Counter()
    for ip in (int(v, 16) for v in ips):
        seg = next(((lo, hi) for lo, hi in info["segs"] if lo <= ip < hi), None)
        if seg is None:
            where["outside the JIT code"] += 1
        elif seg[0] in nrt:
            where["NRT_incref / NRT_decref"] += 1
        else:
            where[f"JIT page {seg[0]:x}+{(ip - seg[0]) & ~0xfff:x}"] += 1
    total = sum(where.values())
    jit = total - where["outside the JIT code"]      # (outside: mostly importing and loading the caches)
    print(f"{a.tree}, mu = {a.mu:g}: {info['steps']} steps, {info['cpu'] / info['steps'] * 1e6:.3f} CPU-µs per step; "
          f"{total} samples, {jit} in the JIT code; load average {os.getloadavg()[0]:.1f}")
    for k, v in where.most_common(8):
        print(f"  {v / total:6.1%} of all, " + (f"{v / jit:6.1%} of the JIT samples" if "JIT" in k or "NRT" in k else
                                               " " * 24) + f"  {k}")


if __name__ == "__main__":
    sys.exit(main())
