"""Cost of every Omega_mu estimator against its error, on an exact census under the campaign design.

    .venv/bin/python benchmarks/bench_estimators.py RUN_DIR [--starts 40] [--repeats 30] [--n-boot 200]

For each replicate (campaign allocation: equal starts per stratum of make_strata(40), without
replacement) the subsample's minima are deduplicated (timed once per replicate, shared by all
estimators) and each estimator is timed on the same labels (CPU time, with its error bars as the
report computes them: `n_boot` bootstrap replicates where it has them). Error: the fraction of
replicates whose maximum of S is within 0.01 of the census truth and the median |log10(est/truth)|
per bin. Prints one markdown table (docs/benchmarks.md).
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from census_validation import campaign_design, census_truth, peak, subsample  # noqa: E402

from rvlp_analysis import omega as om  # noqa: E402
from rvlp_analysis.dedup import deduplicate  # noqa: E402
from runtools import machine_line, parse_and_open  # noqa: E402


def _states(sub, mu, edges):
    res = sub.results[mu]
    ok = res.settled
    dd = deduplicate(res.positions[ok], sub.width, linkage="greedy")
    size = np.bincount(dd.labels)
    sphi = np.bincount(dd.labels, weights=res.phi[ok]) / size
    nb = len(edges) - 1
    sb = np.clip(np.searchsorted(edges, sphi, side="right") - 1, 0, nb - 1)
    strat = sub.starts.stratum[res.start_id[ok]]
    return dd.labels, strat, size, sb


def estimators(labels, strat, size, sb, pop, nb, n_boot, rng):
    """{name: callable() -> per-bin estimate}, each doing the work the report does for it."""
    m = np.bincount(strat, minlength=len(pop)).astype(float)
    n_runs = np.bincount(sb[labels], minlength=nb)
    n_obs = np.bincount(sb, minlength=nb)
    inv_f = np.where(m > 0, pop / np.where(m > 0, m, 1), 0.0)
    inv_same = np.where(m > 1, pop * (pop - 1) / np.where(m > 1, m * (m - 1), 1), 0.0)
    n_cls = len(size)
    groups = [np.nonzero(strat == k)[0] for k in range(len(pop))]

    def terms(mult):
        t = np.bincount(sb[labels], weights=mult * inv_f[strat], minlength=nb)
        p = np.bincount(sb, weights=om._pair_sums(labels, strat, mult, n_cls, inv_same, inv_f), minlength=nb)
        return t, p

    def bootstrap(f):
        out = f(*terms(np.ones(len(labels))))
        for _ in range(n_boot):
            mult = np.zeros(len(labels))
            for g in groups:
                if len(g):
                    mult += np.bincount(g[rng.integers(0, len(g), len(g))], minlength=len(labels))
            f(*terms(mult))
        return out

    def design():
        return om.design_estimate(labels, strat, pop, m, sb, nb).est

    def occ():
        v = np.array([om.occupancy_mle(n, d)[0] for n, d in zip(n_runs, n_obs)])
        om.occupancy_bootstrap(n_runs, v, n_boot, rng)
        [om.occupancy_lower(n, d) for n, d in zip(n_runs, n_obs)]
        return v

    def chao():
        t, _ = terms(np.ones(len(labels)))
        out = np.zeros(nb)
        for j in range(nb):
            sz = size[sb == j]
            if len(sz):
                out[j] = om.chao_lin(np.bincount(sz)[1:], n_runs[j], n_runs[j] / t[j] if t[j] > 0 else 0)[0]
        return out

    return {"design": design, "occ": occ, "omega": lambda: bootstrap(om.lower_bound),
            "eq1": lambda: bootstrap(lambda t, p: t - p), "chao": chao,
            "first": lambda: bootstrap(lambda t, p: t)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--starts", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--n-boot", type=int, default=200)
    ap.add_argument("--mu", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=5)
    a, store = parse_and_open(ap, argv)
    design, start_stratum = campaign_design(store, 40)
    full = om.estimate_omega(store, a.mu, n_boot=2, single_linkage_check=False)     # the truth: greedy labels of the census
    edges, phi = full.edges, full.centers
    truth = full.n_obs.astype(float)
    true_peak = peak(phi, truth)
    nb = len(phi)
    rng = np.random.default_rng(a.seed)
    cost, hit, err = {}, {}, {}
    t_dedup = []
    for _ in range(a.repeats):
        sub = subsample(store, a.mu, design, start_stratum, a.starts, rng)
        t0 = time.process_time()
        labels, strat, size, sb = _states(sub, a.mu, edges)
        t_dedup.append(time.process_time() - t0)
        for name, f in estimators(labels, strat, size, sb, design.population, nb, a.n_boot, rng).items():
            t0 = time.process_time()
            v = f()
            cost.setdefault(name, []).append(time.process_time() - t0)
            use = (truth > 0) & np.isfinite(v) & (v > 0)
            hit.setdefault(name, []).append(abs(peak(phi, np.where(use, v, np.nan)) - true_peak) <= 0.01 + 1e-9)
            err.setdefault(name, []).extend(np.abs(np.log10(v[use] / truth[use])))
    runs = int(np.minimum(a.starts, design.population).sum())
    print(f"{machine_line()}; {a.run_dir} "
          f"(N = {store.lattice.n}, μ = {a.mu:g}), {a.starts} starts per stratum ({runs} runs), "
          f"{a.repeats} replicates, {a.n_boot} bootstrap replicates; deduplication "
          f"{1e3 * np.mean(t_dedup):.0f} ms CPU per subsample (shared by all)\n")
    print("| estimator | CPU ms per subsample (with its error bars) | max of S within 0.01 | median \\|log10(est/truth)\\| per bin |")
    print("|---|---|---|---|")
    for name in cost:
        print(f"| {name} | {1e3 * np.mean(cost[name]):.1f} | {100 * np.mean(hit[name]):.0f} % | "
              f"{np.median(err[name]):.2f} |")


if __name__ == "__main__":
    main()
