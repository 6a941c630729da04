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
    ap.add_argument("--figure", default=None, help="also write a PNG of phi against N and the mix")
    ap.add_argument("--relax", action="store_true", help="only the small DEM relaxation table")
    ap.add_argument("--rules", action="store_true", help="only the exact-vs-paper bridge rule comparison")
    args = ap.parse_args()
    if args.rules:
        rules_table()
        return
    if args.relax:
        relax_table()
        return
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
    fig_n, fig_p = [], []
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
        fig_n.append((n, np.mean(phis), se))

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
        fig_p.append((p, np.mean(bf), np.mean(phis), se))

    print("\n### phi against the friction the moves may use (N = 10^4, width 100, p_bridge 0.5)\n")
    print("| mu_max | bridge fraction | phi (band) | rejected as unstable / bridge attempts |")
    print("|---|---|---|---|")
    for mu in (0.1, 0.3, 0.5, 1.0, 2.0, math.inf):
        pk, phi, _, _ = phi_of(GrowthParams(n=10**4, width=100, mu_max=mu, seed=1))
        print(f"| {mu} | {pk.bridge_fraction:.3f} | {phi:.4f} | "
              f"{pk.stats['rejected_unstable']} / {pk.stats['bridge_attempts']} |")

    print("\n### phi with the supplement's geometric bridge rule (N = 10^4, width 100, 5 seeds)\n")
    print("| bridge_rule | p_bridge | bridge fraction | phi (band) mean | std. error |")
    print("|---|---|---|---|---|")
    for rule in ("exact", "paper"):
        for p in (0.5, 1.0):
            phis, bf = [], []
            for s in range(2 if args.quick else 5):
                pk, phi, _, _ = phi_of(GrowthParams(n=10**4, width=100, p_bridge=p, seed=s + 1, bridge_rule=rule))
                phis.append(phi)
                bf.append(pk.bridge_fraction)
            se = np.std(phis, ddof=1) / math.sqrt(len(phis))
            print(f"| {rule} | {p} | {np.mean(bf):.3f} | {np.mean(phis):.4f} | {se:.4f} |")

    if args.figure:
        plot(args.figure, np.array(fig_n), np.array(fig_p))


def rules_table(samples=3000):
    """Random bridges on the rough bed of the DEM tests: how often the exact statics and the
    supplement's geometric rule agree."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests" / "growth"))
    from bridges_dem import random_bridge, rough_bed

    from rvlp_hpc.growth.statics import paper_bridge_rule

    rng = np.random.default_rng(0)
    w = 8
    bed = rough_bed(w, rng)

    def touching(p):
        dx = bed[:, 0] - p[0]
        dx -= w * np.round(dx / w)
        i = np.argmin(np.abs(np.hypot(dx, bed[:, 1] - p[1]) - 1))
        return np.array([p[0] + dx[i], bed[i, 1]])

    ex = np.zeros(samples, bool)
    pa = np.zeros(samples, bool)
    for k in range(samples):
        al, be, f, mu = random_bridge(bed, w, rng)
        ex[k] = mu < math.inf
        pa[k] = paper_bridge_rule(touching(al), al, be, touching(be))
    print(f"### Exact statics vs the supplement's geometric rule ({samples} random bridges)\n")
    print("| stable by exact statics | stable by the paper's rule | both | agree | paper-stable but exact-unstable |")
    print("|---|---|---|---|---|")
    print(f"| {ex.mean():.3f} | {pa.mean():.3f} | {(ex & pa).mean():.3f} | {(ex == pa).mean():.3f} | {(pa & ~ex).sum()} |")


def relax_table():
    """Grown packs of 300 disks relaxed with the DEM: compaction, mu_min, what moved."""
    from rvlp_hpc.dem import ContactModel, SettleParams
    from rvlp_hpc.growth.relax import relax

    print("### DEM relaxation of small grown packs (N 300, width 10, seed 4, band margins 2 D)\n")
    print("| bridge rule | p_bridge | mu | gamma_n / gamma_t | status | phi grown -> relaxed | delta phi | mu_min | "
          "moved > 0.1 D | bridges intact | wall (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    band = Band(floor_margin=2, top_margin=2)
    for p, w, mu, gn, gt, rule in [(0.0, 10.3, 10.0, 50, 50, "exact"), (0.5, 10.0, 2.0, 50, 50, "exact"),
                                   (0.5, 10.0, 10.0, 50, 50, "exact"), (0.5, 10.0, 10.0, 500, 500, "exact"),
                                   (0.5, 10.0, 10.0, 50, 50, "paper"), (1.0, 10.0, 10.0, 50, 50, "paper")]:
        pk = grow(GrowthParams(n=300, width=w, p_bridge=p, seed=4, bridge_rule=rule))
        lo, hi = band_limits(pk.positions, w, band)
        r = relax(pk.positions, w, mu, (lo, hi), model=ContactModel(mu=mu, gamma_n=gn, gamma_t=gt),
                  params=SettleParams(max_steps=300000), kind=pk.kind, top_margin=2.0)
        print(f"| {rule} | {p} | {mu:g} | {gn:g} / {gt:g} | {r.status} | {r.phi_before:.4f} -> {r.phi_after:.4f} | "
              f"{r.delta_phi:+.4f} | {r.mu_min:.3f} | {100 * r.moved_fraction:.0f} % | "
              f"{100 * r.bridges_intact:.0f} % | {r.wall_time:.0f} |")


def plot(path, fig_n, fig_p):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    a.errorbar(fig_n[:, 0], fig_n[:, 1], yerr=fig_n[:, 2], fmt="o-", capsize=3, label="grown, p_bridge = 0.5")
    for y, lab, st in ((0.772, "φ_rlp ≈ 0.772 (paper)", "--"), (0.746, "paper's pack, 0.746", ":")):
        a.axhline(y, color="0.4", ls=st, lw=1, label=lab)
    a.set_xscale("log")
    a.set_xlabel("N (width = max(8, √N / 2) D)")
    a.set_ylabel("φ in the band")
    a.set_title("φ against N", fontsize=10)
    a.legend(fontsize=8)
    b.errorbar(fig_p[:, 1], fig_p[:, 2], yerr=fig_p[:, 3], fmt="s-", capsize=3, color="tab:red", label="N = 10^4, width 100")
    for p_, f_, y_ in zip(fig_p[:, 0], fig_p[:, 1], fig_p[:, 2]):
        b.annotate(f"p={p_:g}", (f_, y_), textcoords="offset points", xytext=(4, 4), fontsize=7)
    b.axhline(np.pi / (2 * np.sqrt(3)), color="0.4", ls="-.", lw=1, label="triangular crystal π/(2√3)")
    b.axhline(0.772, color="0.4", ls="--", lw=1, label="φ_rlp ≈ 0.772 (paper)")
    b.set_xlabel("fraction of disks placed in bridges (n = 2)")
    b.set_ylabel("φ in the band")
    b.set_title("φ against the n = 1 / n = 2 mix", fontsize=10)
    b.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


if __name__ == "__main__":
    main()
