"""Lattice model benchmark: exact counting (compiled vs plain-Python reference) and sampling.

    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/bench_lattice.py [--quick]

Prints markdown tables. Times are wall-clock on one core, best of `--repeat` runs after a warm-up
(the JIT compile time is measured separately, in a fresh process with an empty Numba cache).
Counting is exact, so "error" is the comparison with the independent reference in the same run.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from rvlp_hpc.lattice import LatticeModel, Sampler  # noqa: E402
from rvlp_hpc.lattice.compiled import CompiledTransfer  # noqa: E402
from rvlp_hpc.lattice.reference import ReferenceTransfer  # noqa: E402

TARGETS = {(20, 5): 0.5, (20, 8): 10.0, (60, 5): 30.0}


def best_of(fn, repeat):
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        val = fn()
        sec = time.perf_counter() - t0
        if sec < best:
            best, out = sec, val
    return best, out


def compile_seconds() -> float:
    """First count (N=20, K=5) in a fresh process with an empty Numba cache, minus a warm count."""
    code = ("import time;t=time.perf_counter();from rvlp_hpc.lattice.compiled import "
            "CompiledTransfer;from rvlp_hpc.lattice import LatticeModel;"
            "CompiledTransfer(LatticeModel());a=time.perf_counter()-t;t=time.perf_counter();"
            "CompiledTransfer(LatticeModel());print(a,time.perf_counter()-t)")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                             check=True).stdout.split()
    return float(out[0]) - float(out[1])


def counting(cases, repeat, ref_cases):
    print("### Exact counting (compiled engine)\n")
    print("| N | K | total (exact) | graph nodes | edges | graph s | count s (graph + DP + CRT) | target s | "
          "reference (Python) s | same as reference |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for n, k in cases:
        m = LatticeModel(n=n, resolution=k)
        def run():   # what count(model) does, without its per-process cache
            ct = CompiledTransfer(m)
            return ct, ct.poly(ct.empty, n, 0)
        sec, (ct, poly) = best_of(run, repeat if n * k <= 300 else 1)
        tot = sum(poly)
        ref_s, same = "—", "—"
        if (n, k) in ref_cases:
            t0 = time.perf_counter()
            ref = ReferenceTransfer(m).poly(ct.empty, n, 0)
            ref_s = f"{time.perf_counter() - t0:.2f}"
            same = "yes" if ref == poly else "**NO**"
        tgt = TARGETS.get((n, k))
        print(f"| {n} | {k} | {tot} ({float(tot):.3e}) | {len(ct.mind)} | {len(ct.e_child)} | "
              f"{ct.graph_seconds:.3f} | {sec:.3f} | {tgt if tgt else '—'} | {ref_s} | {same} |")
    print()


def sampling(repeat, quick):
    print("### Uniform sampling (exact unranking)\n")
    print("| N | K | mode | configurations | seconds | per second | set-up s |")
    print("|---|---|---|---|---|---|---|")
    rng = np.random.default_rng(1)
    m = LatticeModel()
    t0 = time.perf_counter()
    s = Sampler(m, engine="compiled")
    setup = time.perf_counter() - t0
    count = 20_000 if quick else 200_000
    ranks = rng.integers(0, s.total, count)
    sec, confs = best_of(lambda: s.unrank_many(ranks), repeat)
    print(f"| 20 | 5 | unrank_many, uniform over all | {count} | {sec:.3f} | {count / sec:,.0f} | "
          f"{setup:.2f} |")
    hs = int(max(s._hist, key=s._hist.get))
    rr = rng.integers(0, s.count_height_sum(hs), count)
    sec, _ = best_of(lambda: s.unrank_many(rr, hs), repeat)
    print(f"| 20 | 5 | unrank_many in one S (S={hs}) | {count} | {sec:.3f} | {count / sec:,.0f} | "
          "— |")
    few = confs[: count // 20]
    sec, _ = best_of(lambda: [s.rank(c) for c in few], 1)
    print(f"| 20 | 5 | rank (one call per configuration) | {len(few)} | {sec:.3f} | "
          f"{len(few) / sec:,.0f} | — |")
    ref = Sampler(m, engine="reference")
    few_r = ranks[:500]
    sec, _ = best_of(lambda: [ref.unrank(int(r)) for r in few_r], 1)
    print(f"| 20 | 5 | reference engine (plain Python) unrank | {len(few_r)} | {sec:.3f} | "
          f"{len(few_r) / sec:,.0f} | — |")
    big = LatticeModel(n=60)
    t0 = time.perf_counter()
    sb = Sampler(big, engine="compiled")
    setup = time.perf_counter() - t0
    nb = 20_000 if quick else 100_000
    from rvlp_hpc.lattice.sampling import uniform_int
    rb = [uniform_int(rng, sb.total) for _ in range(nb)]
    sec, _ = best_of(lambda: sb.unrank_many(rb), repeat)
    print(f"| 60 | 5 | unrank_many, total {float(sb.total):.2e} > 2^63 (two 62-bit limbs) | {nb} "
          f"| {sec:.3f} | {nb / sec:,.0f} | {setup:.2f} |")
    sb._tables = None   # the exact Python-integer walk (used beyond 2^124)
    few_b = rb[:200]
    sec, _ = best_of(lambda: [sb.unrank(r) for r in few_b], 1)
    print(f"| 60 | 5 | Python-integer walk (fallback beyond 2^124) | {len(few_b)} | {sec:.3f} | "
          f"{len(few_b) / sec:,.0f} | — |")
    print()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer cases (CI smoke run)")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} cores, "
          f"NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS')}, "
          f"load average {os.getloadavg()[0]:.2f} at start\n")
    CompiledTransfer(LatticeModel(n=3))   # warm-up: load the compiled kernels from the cache
    print(f"JIT compile time (fresh process, empty cache): {compile_seconds():.1f} s\n")
    if args.quick:
        cases = [(20, 5), (20, 8), (60, 5)]
    else:
        cases = [(20, 4), (20, 5), (20, 6), (20, 7), (20, 8), (20, 9), (20, 10),
                 (30, 5), (40, 5), (60, 5), (60, 4), (60, 6), (40, 8), (60, 8), (60, 10)]
    counting(cases, args.repeat, ref_cases={(20, 5), (20, 6)} if not args.quick else {(20, 5)})
    sampling(args.repeat, args.quick)
    print(f"load average {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
