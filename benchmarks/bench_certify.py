"""Growth plus static certificate (admissibility LP at mu, max-min normal force, mu_min by
bisection), wall time against N on one core; the DEM verdict is not included (see docs/growth.md).

    NUMBA_NUM_THREADS=1 nice -n 10 .venv/bin/python benchmarks/bench_certify.py [--solver highs|clarabel]
        [--p-bridge P] [--mu MU] [N ...]
    NUMBA_NUM_THREADS=1 nice -n 10 .venv/bin/python benchmarks/bench_certify.py --series PNG

--series: small packs (N 200-800) at several bridge mixes, each certified at mu = 10 (statics and
a DEM relaxation of 10^5 steps): phi and mu_min against N and against the bridge fraction.
"""
from __future__ import annotations

import math
import platform
import sys
import time

from rvlp_hpc.growth import GrowthParams, grow
from rvlp_hpc.growth.certify import certify_statics


def series(png):
    import numpy as np

    from rvlp_hpc.dem import SettleParams
    from rvlp_hpc.growth import Band, band_limits, band_phi
    from rvlp_hpc.growth.certify import STAY_PUT_DISP, STAY_PUT_DPHI
    from rvlp_hpc.growth.relax import relax

    rows = []
    print("| N | width | p_bridge | bridge fraction | phi | admissible (mu 10) | mu_min | DEM delta phi | mean disp. (D) | stays put |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    runs = [(400, 16, p) for p in (0.0, 0.05, 0.1, 0.2, 0.5)] + [(n, max(10, round(n / 25)), 0.05) for n in (200, 800)]
    for n, w, p in runs:
        pk = grow(GrowthParams(n=n, width=w, seed=1, p_bridge=p))
        lo, hi = band_limits(pk.positions, w, Band())
        phi = band_phi(pk.positions, w, lo, hi)
        c = certify_statics(pk.positions, w, 10.0, with_margins=False)[0]
        r = relax(pk.positions, w, 10.0, (lo, hi), params=SettleParams(max_steps=100000), kind=pk.kind)
        put = abs(r.delta_phi) <= STAY_PUT_DPHI and r.mean_displacement <= STAY_PUT_DISP
        rows.append((n, pk.bridge_fraction, phi, c.mu_min, c.admissible, put))
        print(f"| {n} | {w} | {p} | {pk.bridge_fraction:.3f} | {phi:.4f} | {c.admissible} | {c.mu_min:.3g} | "
              f"{r.delta_phi:+.4f} | {r.mean_displacement:.3g} | {put} ({r.status}) |", flush=True)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    a = np.array([(n, f, ph, mu if math.isfinite(mu) else np.nan, ok, put) for n, f, ph, mu, ok, put in rows], float)
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8))
    for k, (col, lab) in enumerate(((2, "φ in the band"), (3, "μ_min (statics LP)"))):
        mix = a[:5]
        for put in (True, False):
            m = mix[:, 5] == put
            ax[k].plot(mix[m, 1], mix[m, col], "o" if put else "x", ms=8, color="tab:green" if put else "tab:red",
                       label="stays put at μ = 10 (|Δφ| ≤ 0.005, mean disp. ≤ 0.02 D)" if put
                       else "moves in the DEM at μ = 10")
        ax[k].set_xlabel("bridge fraction (N = 400, all admissible at μ = 10)")
        ax[k].set_ylabel(lab)
        ax[k].legend(fontsize=7)
    sz = a[[5, 1, 6]]                      # p_bridge 0.05 at N = 200, 400, 800
    ax[2].plot(sz[:, 0], sz[:, 2], "o-", label="φ")
    ax2 = ax[2].twinx()
    ax2.plot(sz[:, 0], sz[:, 3], "s--", color="tab:orange", label="μ_min")
    ax[2].set_xscale("log")
    ax[2].set_xlabel("N (p_bridge 0.05)")
    ax[2].set_ylabel("φ")
    ax2.set_ylabel("μ_min")
    ax[2].set_title("p_bridge 0.05 packs against N", fontsize=9)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    print(f"wrote {png}")


def main():
    import os
    args = sys.argv[1:]
    if args[:1] == ["--series"]:
        series(args[1])
        return
    opts = {"--p-bridge": 0.5, "--mu": 10.0, "--solver": "clarabel"}
    while args[:1] and args[0] in opts:
        opts[args[0]], args = type(opts[args[0]])(args[1]), args[2:]
    p_bridge, mu, solver = opts["--p-bridge"], opts["--mu"], opts["--solver"]
    sizes = [int(float(a)) for a in args] or [1000, 3000, 10000]
    grow(GrowthParams(n=50, width=5, seed=0))
    print(f"machine: {platform.node()} {platform.processor() or platform.machine()}; load {os.getloadavg()[0]:.1f}\n")
    print(f"p_bridge {p_bridge:g}, mu {mu:g}, LP solver {solver}\n")
    print("| N | width | contacts | growth (s) | certificate wall (s) | certificate CPU (s) | admissible | "
          "unbalanced disks | margin (mg) | mu_min | load |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for n in sizes:
        w = max(20, round(math.sqrt(n)))
        t0 = time.perf_counter()
        pk = grow(GrowthParams(n=n, width=w, seed=1, p_bridge=p_bridge))
        t1, c1 = time.perf_counter(), time.process_time()
        c = certify_statics(pk.positions, w, mu, solver=solver)[0]
        t2, c2 = time.perf_counter(), time.process_time()
        print(f"| {n} | {w} | {c.contacts} | {t1 - t0:.2f} | {t2 - t1:.1f} | {c2 - c1:.1f} | {c.admissible} | "
              f"{len(c.unbalanced)} | {c.normal_margin:.3g} | {c.mu_min:.4g} | {os.getloadavg()[0]:.1f} |", flush=True)


if __name__ == "__main__":
    main()
