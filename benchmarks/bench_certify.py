"""Growth plus static certificate (admissibility LP at mu, max-min normal force, mu_min by
bisection), wall time against N on one core; the DEM verdict is not included (see docs/growth.md).

    NUMBA_NUM_THREADS=1 nice -n 10 .venv/bin/python benchmarks/bench_certify.py [N ...]
"""
from __future__ import annotations

import math
import platform
import sys
import time

from rvlp_hpc.growth import GrowthParams, grow
from rvlp_hpc.growth.certify import certify_statics


def main():
    sizes = [int(float(a)) for a in sys.argv[1:]] or [1000, 3000, 10000]
    grow(GrowthParams(n=50, width=5, seed=0))
    print(f"machine: {platform.node()} {platform.processor() or platform.machine()}\n")
    print("| N | width | growth (s) | certificate (s) | admissible at mu = 10 | unbalanced disks | mu_min |")
    print("|---|---|---|---|---|---|---|")
    for n in sizes:
        w = max(20, round(math.sqrt(n)))
        t0 = time.perf_counter()
        pk = grow(GrowthParams(n=n, width=w, seed=1))
        t1 = time.perf_counter()
        c = certify_statics(pk.positions, w, 10.0)
        t2 = time.perf_counter()
        print(f"| {n} | {w} | {t1 - t0:.2f} | {t2 - t1:.1f} | {c.admissible} | {len(c.unbalanced)} | {c.mu_min:.4g} |",
              flush=True)


if __name__ == "__main__":
    main()
