"""The per-mu run table of docs/reproduction (status counts, phi_f, crystal fraction, steps, cost,
mu_min, coordination) from a campaign store, read with the analysis package's reader.

    .venv/bin/python benchmarks/store_runs_table.py runs/paper [--crystal 0.87]
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from rvlp_analysis import store as st
from rvlp_analysis.report import CRYSTAL_PHI
from rvlp_hpc.storeformat import STATUS_CODE as STATUS


def table(path, crystal=CRYSTAL_PHI):
    store = st.open_store(path)
    lines = ["| μ | runs | settled | step_limit | unstable | mean φ_f ± s.d. | φ_f ≥ %.2f (crystal) | mean steps "
             "| median steps | mean wall s/sed | mean μ_min | mean z |" % crystal,
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for mu in store.mus:
        r = store.results[mu]
        status, ok, x = np.asarray(r.status), r.settled, r.extra
        phi, steps = np.asarray(r.phi)[ok], x["steps"]
        lines.append(
            f"| {mu:g} | {len(status)} | {int(ok.sum())} | {int((status == STATUS['step_limit']).sum())} "
            f"| {int((status == STATUS['unstable']).sum())} | {phi.mean():.4f} ± {phi.std(ddof=1):.4f} "
            f"| {np.mean(phi >= crystal):.3f} | {steps.mean():.0f} | {np.median(steps):.0f} "
            f"| {np.mean(x['wall_time']):.4f} | {np.mean(x['mu_min'][ok]):.3f} "
            f"| {np.mean(x['coordination'][ok]):.2f} |")
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("store")
    p.add_argument("--crystal", type=float, default=CRYSTAL_PHI)
    a = p.parse_args(argv)
    print(table(a.store, a.crystal))
    return 0


if __name__ == "__main__":
    sys.exit(main())
