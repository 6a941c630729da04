"""Compare two campaign stores that sedimented the same lattice starts with different DEM settings.

Used by docs/reproduction for the accuracy check of the paper campaign: the subset store
(jobs/paper_accurate_subset.toml: dt = 0.5e-4 tau, strict rest criterion) against the paper store
(defaults). Starts are matched by their exact lattice rank, so the two designs need not number
them alike. Prints a markdown table per mu: starts compared, mean and max |Δφ_f|, the fraction that
end in the same state (every disk within δ = D/5, periodic), a paired Wilcoxon signed-rank test of
the φ_f shift and (unpaired) two-sample KS tests of φ_f: raw, rounded to 1e-3, and below the crystal.

    .venv/bin/python benchmarks/compare_stores.py runs/paper runs/paper_accurate [--json out.json]
"""
from __future__ import annotations

import argparse
import json
import os
import sys

import h5py
import numpy as np
from scipy import stats

from rvlp_analysis import store as st
from rvlp_analysis.dedup import DELTA, same_state
from rvlp_analysis.report import CRYSTAL_PHI as CRYSTAL


def ranks(path):
    with h5py.File(os.path.join(path, "store.h5") if os.path.isdir(path) else path, "r") as f:
        return f["starts/lattice_rank"].asstr()[()]


def compare(ref_path, test_path):
    ref, test = st.open_store(ref_path), st.open_store(test_path)
    rank_ref, rank_test = ranks(ref_path), ranks(test_path)
    width = ref.lattice.width
    rows = []
    for mu in test.mus:
        if mu not in ref.results:
            continue
        a, b = ref.results[mu], test.results[mu]
        index_a = {rank_ref[s]: k for k, s in enumerate(a.start_id)}
        pairs = [(index_a[rank_test[s]], k) for k, s in enumerate(b.start_id) if rank_test[s] in index_a]
        ia = np.array([p[0] for p in pairs], int)
        ib = np.array([p[1] for p in pairs], int)
        ok = a.settled[ia] & b.settled[ib]
        ia, ib = ia[ok], ib[ok]
        dphi = np.abs(a.phi[ia] - b.phi[ib])
        same = np.array([same_state(a.positions[i], b.positions[j], width, DELTA) for i, j in zip(ia, ib)])
        ks = stats.ks_2samp(a.phi[ia], b.phi[ib])
        # The crystal is one φ_f to 1e-7 (thousands of ties), and the two settings compress it by
        # amounts ~1e-7 apart: the raw KS test then "detects" a shift 10^5 times smaller than a
        # φ bin. Also reported: KS on φ_f rounded to 1e-3 (a tenth of a bin) and on the non-crystal runs.
        ks_rounded = stats.ks_2samp(np.round(a.phi[ia], 3), np.round(b.phi[ib], 3))
        glassy_a, glassy_b = a.phi[ia][a.phi[ia] < CRYSTAL], b.phi[ib][b.phi[ib] < CRYSTAL]
        ks_glassy = stats.ks_2samp(glassy_a, glassy_b)
        diff = b.phi[ib] - a.phi[ia]
        # Paired test of a shift (the same starts in both stores); identical pairs carry no information.
        moved = diff[np.abs(diff) > 1e-9]
        wilcoxon_p = float(stats.wilcoxon(moved).pvalue) if len(moved) >= 10 else float("nan")
        rows.append(dict(mu=mu, compared=int(len(ia)), unsettled_excluded=int((~ok).sum()),
                         mean_abs_dphi=float(dphi.mean()), max_abs_dphi=float(dphi.max()),
                         mean_phi_ref=float(a.phi[ia].mean()), mean_phi_test=float(b.phi[ib].mean()),
                         sem_dphi=float((a.phi[ia] - b.phi[ib]).std(ddof=1) / np.sqrt(len(ia))),
                         same_state_fraction=float(same.mean()), ks_p=float(ks.pvalue),
                         ks_p_rounded=float(ks_rounded.pvalue), ks_p_noncrystal=float(ks_glassy.pvalue),
                         wilcoxon_p=wilcoxon_p))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("reference")
    ap.add_argument("test")
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    try:
        rows = compare(args.reference, args.test)
    except st.AnalysisError as exc:
        print(f"compare_stores: error: {exc}", file=sys.stderr)
        return 2
    print("| μ | starts compared | mean φ_f (defaults) | mean φ_f (accurate) | mean Δφ_f ± s.e. | mean \\|Δφ_f\\| | max \\|Δφ_f\\| | same state (δ = D/5) | paired Wilcoxon p | KS p (unpaired) | KS p, φ_f to 1e-3 | KS p, φ_f < 0.87 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['mu']:g} | {r['compared']} | {r['mean_phi_ref']:.4f} | {r['mean_phi_test']:.4f} | "
              f"{r['mean_phi_test'] - r['mean_phi_ref']:+.4f} ± {r['sem_dphi']:.4f} | {r['mean_abs_dphi']:.4f} | "
              f"{r['max_abs_dphi']:.4f} | {r['same_state_fraction']:.2f} | {r['wilcoxon_p']:.2f} | {r['ks_p']:.3f} | "
              f"{r['ks_p_rounded']:.2f} | {r['ks_p_noncrystal']:.2f} |")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
