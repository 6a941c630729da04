"""Checked growth against growth-then-pruning (issue 14, docs/growth.md "seventh pass").

For each (mu_g, p_bridge): the same seed grown twice at mu_max = admissible_mu = mu_g, once with
GrowthParams.check_moves, once without; both end with the pruning of grow(), so both packs are
admissible at mu_g.  Prints disks kept, pruned, moves taken back / positions deferred, phi in the
band and CPU seconds of grow().

    NUMBA_NUM_THREADS=1 nice -n 3 .venv/bin/python benchmarks/bench_checked_growth.py \
        --n 2000 --width 40.5 --mu 0.5 1 --p-bridge 0.1 0.3
"""
from __future__ import annotations

import argparse
import os
import time

from rvlp_hpc.errors import UserError
from rvlp_hpc.growth import Band, GrowthParams, band_limits, band_phi, grow


def one(n, width, seed, mu, pb, checked, radius):
    c0 = time.process_time()
    try:
        pk = grow(GrowthParams(n=n, width=width, seed=seed, p_bridge=pb, mu_max=mu, admissible_mu=mu,
                               check_moves=checked, check_radius=radius))
    except (UserError, RuntimeError) as e:
        return f"| {mu:g} | {pb:g} | {'checked' if checked else 'pruned'} | {str(e)[:60]} | | | | | {time.process_time() - c0:.1f} |"
    cpu = time.process_time() - c0
    try:
        band = band_limits(pk.positions, width, Band())
        phi = f"{band_phi(pk.positions, width, *band):.4f}"
    except UserError:
        phi = "no band"
    s = pk.stats
    back = (f"{s['moves_rejected_by_check']} / {s['positions_deferred']} / "
            f"{s['moves_kept_over_an_earlier_imbalance']}") if checked else ""
    return (f"| {mu:g} | {pb:g} | {'checked' if checked else 'pruned'} | {pk.n} | {s.get('pruned_disks', 0)} | {back} | "
            f"{pk.bridge_fraction:.3f} | {phi} | {cpu:.1f} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--width", type=float, default=40.5)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--mu", type=float, nargs="+", default=[0.5, 1.0])
    ap.add_argument("--p-bridge", type=float, nargs="+", default=[0.1, 0.3])
    ap.add_argument("--radius", type=float, default=8.0)
    ap.add_argument("--only-checked", action="store_true")
    a = ap.parse_args()
    print(f"load {os.getloadavg()[0]:.1f}; N {a.n}, W {a.width:g}, seed {a.seed}, check radius {a.radius:g} D")
    print("| μ_g | p_bridge | growth | disks kept | pruned | taken back / deferred / kept over an imbalance | bridge fraction | φ | CPU s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for mu in a.mu:
        for pb in a.p_bridge:
            for checked in ((True,) if a.only_checked else (True, False)):
                print(one(a.n, a.width, a.seed, mu, pb, checked, a.radius), flush=True)


if __name__ == "__main__":
    main()
