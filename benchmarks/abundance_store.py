"""φ_rlp of a campaign store under the unsplit design estimate and the abundance split at several
thresholds A, located as the report locates it (one deduplication per μ; the split re-analyses
re-use it through omega.with_design). Prints markdown.

    NUMBA_NUM_THREADS=1 nice -n 3 .venv/bin/python benchmarks/abundance_store.py RUN_DIR [--abundant 3 5 10 20]
        [--bootstrap 200] [--mu 1 ...] [--bins]

Per μ and estimator: φ_rlp with its 95 % bootstrap interval, the bins with a two-sided interval
among the occupied ones, and the states counted as abundant; --bins adds S per bin around the
maximum (φ 0.69-0.78) for every estimator.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from rvlp_analysis import entropy as ent
from rvlp_analysis.omega import estimate_omega, with_design
from runtools import machine_line, parse_and_open


def located(est):
    s, e, boot, bad = ent.estimate_series(est, "design")
    pk, (lo, hi) = ent.peak_interval(est.centers, s, e, boot, bad)
    return pk, lo, hi, s


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--abundant", type=int, nargs="+", default=[3, 5, 10, 20])
    ap.add_argument("--bootstrap", type=int, default=200)
    ap.add_argument("--mu", type=float, action="append")
    ap.add_argument("--bins", action="store_true", help="S per bin near the maximum")
    a, store = parse_and_open(ap, argv)
    print(f"{machine_line()}; store {a.run_dir}: campaign {store.campaign_id}\n")
    names = ["design"] + [f"abund{x}" for x in a.abundant]
    print("| μ | runs | " + " | ".join(f"{n}: φ_rlp [95 %]" for n in names) + " | two-sided bins (of occupied): "
          + " / ".join(names) + " | abundant states: " + " / ".join(names[1:]) + " | CPU s |")
    print("|---|---|" + "---|" * len(names) + "---|---|---|")
    bins = []
    for mu in (a.mu or store.mus):
        t0 = time.process_time()
        base = estimate_omega(store, mu, n_boot=a.bootstrap, abundant_hits=None, single_linkage_check=False)
        ests = [base] + [with_design(base, store, x) for x in a.abundant]
        res = [located(e) for e in ests]
        occupied = int((base.n_runs > 0).sum())
        two = [int((np.isfinite(e.design) & np.isfinite(e.design_hi95) & (e.n_runs > 0)).sum()) for e in ests]
        ab = [int(e.design_abundant.sum()) for e in ests[1:]]
        cells = [f"{pk:.4f} [{lo:.4f}, {hi:.4f}]" for pk, lo, hi, _ in res]
        print(f"| {mu:g} | {base.n_settled} | " + " | ".join(cells) + f" | {' / '.join(map(str, two))} of {occupied} | "
              f"{' / '.join(map(str, ab))} | {time.process_time() - t0:.0f} |", flush=True)
        if a.bins:
            sel = (base.centers > 0.69) & (base.centers < 0.78)
            for j in np.nonzero(sel)[0]:
                bins.append(f"| {mu:g} | {base.centers[j]:.3f} | {base.n_runs[j]} | {base.n_obs[j]} | "
                            + " | ".join(f"{r[3][j]:.2f}" if np.isfinite(r[3][j]) else "—" for r in res)
                            + f" | {' / '.join(str(int(e.design_abundant[j])) for e in ests[1:])} |")
    if a.bins:
        print("\nS = log D^ per bin (— : no two-sided estimate)\n")
        print("| μ | φ bin | runs | states seen | " + " | ".join(names) + " | abundant: " + " / ".join(names[1:]) + " |")
        print("|---|---|---|---|" + "---|" * len(names) + "---|")
        print("\n".join(bins))


if __name__ == "__main__":
    main()
