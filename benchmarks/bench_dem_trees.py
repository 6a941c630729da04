"""Per-step and per-sedimentation cost of several DEM code trees in ONE process, interleaved, min and
median of --reps runs: less noisy than bench_dem_ab.py (a process per measurement) on a loaded
machine, and made for variants (a tree = a copy of rvlp_hpc/ with one edit, or `git archive`).

    git archive c7772f0 rvlp_hpc | tar -x -C benchmarks/out/old_c7772f0
    NUMBA_NUM_THREADS=1 nice -n 10 .venv/bin/python benchmarks/bench_dem_trees.py \\
        new=. old=benchmarks/out/old_c7772f0 [variant=/path/to/copy] [--parts traj,settle] [--reps 9]

Each tree's rvlp_hpc/ is copied to benchmarks/out/bench_dem_trees/NAME (times kept, so its Numba
cache stays valid between runs; the caches written under this script's module names must never land
in a real tree), its kernels.py and sediment.py are loaded by path
and sediment's kernels are pointed at the tree's own.  `traj`: a 20-disk pile from its start,
--steps steps at dt = 1e-4 (no rest test); `settle`: --count lattice starts at each tree's defaults
(c7772f0: dt 1e-4, rest_window 1).  `--history project` runs the trees that know ContactModel.history
with the projected one (trees before it always do).  The first tree is the reference of the speed ratios (min/median);
`identical` names the trees whose final states equal the reference's bitwise.
"""
import argparse
import importlib.util
import os
import shutil
import sys
import time

import numpy as np

from rvlp_hpc.dem import ContactModel, SettleParams
from rvlp_hpc.dem.io import read_starts
from rvlp_hpc.dem.starts import deposition_starts

HERE = os.path.dirname(os.path.abspath(__file__))


def load(name, path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("trees", nargs="+", help="name=path of a tree holding rvlp_hpc/ (first = reference)")
    ap.add_argument("--parts", default="traj,settle")
    ap.add_argument("--reps", type=int, default=9)
    ap.add_argument("--count", type=int, default=20)
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--mu", type=float, nargs="+", default=None)
    ap.add_argument("--starts-file", default=os.path.join(HERE, "out", "lattice_starts.h5"))
    ap.add_argument("--history", default=ContactModel.history,
                    help="ContactModel.history for the trees that have it (older trees always project)")
    a = ap.parse_args()
    copies = os.path.join(HERE, "out", "bench_dem_trees")
    trees = {}
    for t in a.trees:
        name, path = t.split("=", 1)
        old = os.path.exists(os.path.join(path, "rvlp_hpc", "dem", "kernels.py")) and \
            "namedtuple" not in open(os.path.join(path, "rvlp_hpc", "dem", "kernels.py")).read()
        copy = os.path.join(copies, name)
        shutil.copytree(os.path.join(path, "rvlp_hpc"), os.path.join(copy, "rvlp_hpc"),
                        ignore=shutil.ignore_patterns("__pycache__"), dirs_exist_ok=True)
        kernels = load(f"bench_kernels_{name}", os.path.join(copy, "rvlp_hpc/dem/kernels.py"))
        sediment = load(f"bench_sediment_{name}", os.path.join(copy, "rvlp_hpc/dem/sediment.py"))
        sediment.K = kernels
        trees[name] = (sediment, SettleParams(dt=1e-4, rest_window=1.0) if old else SettleParams())
    pile = deposition_starts(1, 20, seed=3)[0]
    starts = read_starts(a.starts_file)[0][:a.count] if "settle" in a.parts else None
    work = [("traj", mu) for mu in (a.mu or (0.0, 0.5)) if "traj" in a.parts]
    work += [("settle", mu) for mu in (a.mu or (0.05, 1.0)) if "settle" in a.parts]

    def once(name, kind, mu, warm=False):
        sediment, params = trees[name]
        model = ContactModel(mu=mu, history=a.history)
        t = time.process_time()
        if kind == "traj":
            steps = 10 if warm else a.steps
            _, rec = sediment.trajectory(pile, model, steps, every=steps, params=SettleParams(dt=1e-4))
            return time.process_time() - t, rec[-1].tobytes()
        res = [sediment.settle(x, model, params=params) for x in (starts[:1] if warm else starts)]
        return time.process_time() - t, b"".join(r.positions.tobytes() for r in res)

    for name in trees:
        for kind, mu in work:
            once(name, kind, mu, warm=True)
    load_ = os.getloadavg()
    print(f"load average at start {load_[0]:.1f} {load_[1]:.1f} {load_[2]:.1f}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    ref = next(iter(trees))
    for kind, mu in work:
        cpu = {n: [] for n in trees}
        out = {}
        for _ in range(a.reps):
            for name in trees:
                c, o = once(name, kind, mu)
                cpu[name].append(c)
                out[name] = o
        line = f"{kind} mu={mu:g}: " + ", ".join(f"{n} min {min(v):.4f} med {np.median(v):.4f} CPU-s" for n, v in cpu.items())
        line += f" | speed / {ref} (min, median): " + ", ".join(
            f"{n} {min(cpu[ref]) / min(v):.3f} {np.median(cpu[ref]) / np.median(v):.3f}" for n, v in cpu.items() if n != ref)
        line += " | identical to " + ref + ": " + ",".join(n for n in trees if out[n] == out[ref])
        print(line, flush=True)
    load_ = os.getloadavg()
    print(f"load average at end {load_[0]:.1f} {load_[1]:.1f} {load_[2]:.1f}")


if __name__ == "__main__":
    main()
