"""Validate the Omega_mu estimators on REAL sedimentation data with a known answer.

    .venv/bin/python benchmarks/census_validation.py RUN_DIR [--fractions 0.01 0.03 0.1] [--repeats 20]

RUN_DIR is a census campaign (every lattice-stable configuration sedimented, e.g. N = 6:
jobs/census_n6.toml): its deduplicated minima give the exact number of distinct states per phi bin
and the exact basin size of every state. Stratified subsamples (fraction q of every stratum,
without replacement) are then analysed as a campaign would be, and each estimator is compared with
the census truth bin by bin, and in the phi of the maximum of S. Prints markdown tables.
Uses only rvlp_analysis (no simulation imports)."""
from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import time
import warnings

import numpy as np

from rvlp_analysis import entropy as ent
from rvlp_analysis.omega import estimate_omega
from rvlp_analysis.store import open_store


def subsample(store, mu, q, rng):
    res = store.results[mu]
    strat = store.starts.stratum[res.start_id]
    keep = np.zeros(res.n_rows, bool)
    for k in np.unique(strat):
        rows = np.nonzero(strat == k)[0]
        m = max(2, int(round(q * len(rows))))
        keep[rng.choice(rows, size=min(m, len(rows)), replace=False)] = True
    sub = dataclasses.replace(res, start_id=res.start_id[keep], status=res.status[keep], phi=res.phi[keep],
                              phi_lattice=res.phi_lattice[keep], positions=res.positions[keep],
                              extra={k: v[keep] for k, v in res.extra.items()})
    return dataclasses.replace(store, results={mu: sub})


def peak(phi, val):
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(np.isfinite(val) & (val > 0), np.log(np.where(val > 0, val, 1.0)), np.nan)
    return ent.peak_location(phi, s, np.ones_like(s))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--fractions", type=float, nargs="+", default=[0.01, 0.03, 0.1])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--bin-width", type=float, default=0.01)
    a = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    store = open_store(a.run_dir)
    print(f"Machine: {platform.node()}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}; "
          f"census {a.run_dir}: N = {store.lattice.n}, {store.lattice.total:,} lattice configurations")
    for mu in store.mus:
        t0 = time.process_time()
        full = estimate_omega(store, mu, bin_width=a.bin_width, n_boot=2)
        if full.n_settled < 0.99 * store.lattice.total:
            print(f"mu = {mu:g}: not a census ({full.n_settled} settled of {store.lattice.total}), skipped")
            continue
        truth = full.n_obs.astype(float)              # distinct states per bin (greedy, delta = D/5)
        edges = full.edges
        phi = full.centers
        print(f"\n## mu = {mu:g}: {full.n_settled:,} settled runs, {full.n_distinct:,} distinct minima "
              f"(single linkage {full.n_distinct_single:,}); census T / D = {full.first.sum() / truth.sum():.1f} "
              f"configurations per minimum; truth: max of S at phi = {peak(phi, truth):.3f}\n")
        # basin sizes per bin (the equal-basin assumption)
        print("| phi bin | states | configurations | mean basin | CV of basin size | largest basin | states with basin 1 |")
        print("|---|---|---|---|---|---|---|")
        # reconstruct basins: runs per state in the census (every configuration is one run)
        from rvlp_analysis.dedup import deduplicate
        res = store.results[mu]
        ok = res.settled
        lab = deduplicate(res.positions[ok], store.width, linkage="greedy").labels
        size = np.bincount(lab)
        sphi = np.bincount(lab, weights=res.phi[ok]) / size
        sb = np.clip(np.searchsorted(edges, sphi, side="right") - 1, 0, len(edges) - 2)
        for j in range(len(phi)):
            c = size[sb == j]
            if len(c) == 0:
                continue
            print(f"| {phi[j]:.3f} | {len(c)} | {c.sum()} | {c.mean():.1f} | {c.std() / c.mean():.2f} | {c.max()} | "
                  f"{np.mean(c == 1):.2f} |")
        print()
        print("| q | estimator | bins compared (of occupied) | median log10(est/truth) | 16–84 % range | "
              "Σ est / Σ truth (same bins) | φ of max S: mean ± s.d. | bins negative |")
        print("|---|---|---|---|---|---|---|---|")
        rng = np.random.default_rng(a.seed)
        for q in a.fractions:
            rows = {k: {"lr": [], "ratio": [], "peak": [], "neg": [], "n": []} for k in ("occ", "omega", "eq1", "chao", "first")}
            for _ in range(a.repeats):
                sub = subsample(store, mu, q, rng)
                est = estimate_omega(sub, mu, edges=edges, n_boot=2)
                vals = {"occ": est.occ, "omega": est.omega, "eq1": est.eq1, "chao": est.chao, "first": est.first}
                for k, v in vals.items():
                    use = (truth > 0) & np.isfinite(v) & (v > 0) & (est.n_runs > 0)
                    rows[k]["lr"].extend(np.log10(v[use] / truth[use]))
                    rows[k]["ratio"].append(v[use].sum() / truth[use].sum() if use.any() else np.nan)
                    rows[k]["peak"].append(peak(phi, np.where(use, v, np.nan)))
                    rows[k]["neg"].append(int(((v < 0) & (est.n_runs > 0)).sum()))
                    rows[k]["n"].append((int(use.sum()), int(((truth > 0) & (est.n_runs > 0)).sum())))
            for k, r in rows.items():
                lr = np.asarray(r["lr"])
                n_used = np.mean([u for u, _ in r["n"]])
                n_occ = np.mean([o for _, o in r["n"]])
                pk = np.asarray(r["peak"], float)
                pk = pk[np.isfinite(pk)]
                med = f"{np.median(lr):+.2f}" if len(lr) else "—"
                rng_ = f"[{np.percentile(lr, 16):+.2f}, {np.percentile(lr, 84):+.2f}]" if len(lr) else "—"
                ratio = np.nanmedian(r["ratio"]) if np.isfinite(r["ratio"]).any() else np.nan
                pks = f"{pk.mean():.3f} ± {pk.std():.3f}" if len(pk) else "—"
                print(f"| {q:g} | {k} | {n_used:.1f} of {n_occ:.1f} | {med} | {rng_} | {ratio:.2f} | {pks} | "
                      f"{np.mean(r['neg']):.1f} |", flush=True)
        print(f"\n(mu = {mu:g}: {time.process_time() - t0:.0f} CPU s)")


if __name__ == "__main__":
    main()
