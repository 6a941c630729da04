"""Growth benchmark: speed (10^5 disks on one core) and phi against N and against the n=1/n=2 mix.

    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/bench_growth.py [--quick]

Prints markdown tables.  phi is measured in the documented band (Band() defaults: 5 D above the
floor to 3 D below the lowest point of the top surface); mean +- standard error over seeds.
"""
from __future__ import annotations

import argparse
import math
import platform
import time

import numpy as np

from rvlp_hpc.growth import Band, GrowthParams, band_limits, band_phi, grow


def phi_of(p: GrowthParams):
    pk = grow(p)
    lo, hi = band_limits(pk.positions, pk.width, Band())
    return pk, band_phi(pk.positions, pk.width, lo, hi), lo, hi


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    t0 = time.perf_counter()
    grow(GrowthParams(n=50, width=5, seed=0))
    print(f"machine: {platform.node()} {platform.processor() or platform.machine()}, "
          f"first call (JIT compile or cache load) {time.perf_counter() - t0:.2f} s\n")

    print("### Speed, one core (p_bridge 0.5, mu_max inf)\n")
    print("| N | width (D) | wall time (s), best of 3 | disks/s | phi (band) |")
    print("|---|---|---|---|---|")
    for n, w in [(10**4, 50), (10**5, 50), (10**5, 316)]:
        times = []
        for _ in range(3):
            pk = grow(GrowthParams(n=n, width=w, seed=1))
            times.append(pk.wall_time)
        lo, hi = band_limits(pk.positions, w)
        print(f"| {n} | {w} | {min(times):.3f} | {n / min(times):.3g} | {band_phi(pk.positions, w, lo, hi):.4f} |")

    print("\n### phi against N (p_bridge 0.5, width = max(8, round(sqrt(N) / 2)))\n")
    print("| N | width | seeds | phi (band) mean | std. error | band height (D) | bridge fraction |")
    print("|---|---|---|---|---|---|---|")
    for n in (100, 300, 1000, 3000, 10**4, 3 * 10**4, 10**5):
        w = max(8, round(0.5 * math.sqrt(n)))
        seeds = 2 if args.quick else (20 if n <= 3000 else (5 if n <= 3 * 10**4 else 3))
        phis, bh, bf = [], [], []
        for s in range(seeds):
            pk, phi, lo, hi = phi_of(GrowthParams(n=n, width=w, seed=s + 1))
            phis.append(phi)
            bh.append(hi - lo)
            bf.append(pk.bridge_fraction)
        se = np.std(phis, ddof=1) / math.sqrt(seeds)
        print(f"| {n} | {w} | {seeds} | {np.mean(phis):.4f} | {se:.4f} | {np.mean(bh):.1f} | {np.mean(bf):.3f} |")

    print("\n### phi against the n = 1 / n = 2 mix (N = 10^4, width 100)\n")
    print("| p_bridge | seeds | bridge fraction of disks | phi (band) mean | std. error |")
    print("|---|---|---|---|---|")
    for p in (0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0):
        seeds = 2 if args.quick else 5
        phis, bf = [], []
        for s in range(seeds):
            pk, phi, _, _ = phi_of(GrowthParams(n=10**4, width=100, p_bridge=p, seed=s + 1))
            phis.append(phi)
            bf.append(pk.bridge_fraction)
        se = np.std(phis, ddof=1) / math.sqrt(seeds)
        print(f"| {p} | {seeds} | {np.mean(bf):.3f} | {np.mean(phis):.4f} | {se:.4f} |")

    print("\n### phi against the friction the moves may use (N = 10^4, width 100, p_bridge 0.5)\n")
    print("| mu_max | bridge fraction | phi (band) | rejected as unstable / bridge attempts |")
    print("|---|---|---|---|")
    for mu in (0.1, 0.3, 0.5, 1.0, 2.0, math.inf):
        pk, phi, _, _ = phi_of(GrowthParams(n=10**4, width=100, mu_max=mu, seed=1))
        print(f"| {mu} | {pk.bridge_fraction:.3f} | {phi:.4f} | "
              f"{pk.stats['rejected_unstable']} / {pk.stats['bridge_attempts']} |")


if __name__ == "__main__":
    main()
