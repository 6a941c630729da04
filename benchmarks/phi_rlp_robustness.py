"""How phi_rlp (maximum of the measured S) depends on the analysis choices: dedup tolerance delta,
phi bin width, and linkage. Prints a markdown table (docs/reproduction/README.md).

    .venv/bin/python benchmarks/phi_rlp_robustness.py RUN_DIR [--deltas 0.1 0.2 0.3]
        [--bin-widths 0.005 0.01 0.02] [--bootstrap 100]

The paper's footnote: a larger delta multiplies Omega by a constant factor < 1 and moves neither the
maximum nor the zeros of Omega. Uses only rvlp_analysis (no simulation imports)."""
from __future__ import annotations

import argparse
import time

import numpy as np

from rvlp_analysis import entropy as ent
from rvlp_analysis.dedup import deduplicate
from rvlp_analysis.errors import AnalysisError
from rvlp_analysis.omega import estimate_omega
from runtools import machine_line, parse_and_open


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--deltas", type=float, nargs="+", default=[0.1, 0.2, 0.3])
    ap.add_argument("--bin-widths", type=float, nargs="+", default=[0.005, 0.01, 0.02])
    ap.add_argument("--linkages", nargs="+", default=["greedy", "single"])
    ap.add_argument("--bootstrap", type=int, default=100)
    a, store = parse_and_open(ap, argv)
    print(f"{machine_line()}; store {a.run_dir}")
    print()
    print("| μ | δ (D) | linkage | bin width | distinct states | Σ Ω̂ (design, finite bins) | φ_rlp (max of S, default estimate) | 95 % interval | CPU s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for mu in store.mus:
        res = store.results[mu]
        ok = res.settled
        for delta in a.deltas:
            for linkage in a.linkages:
                t0 = time.process_time()
                dd = deduplicate(res.positions[ok], store.width, delta, linkage=linkage)
                t_dedup = time.process_time() - t0
                for bw in a.bin_widths:
                    if linkage != "greedy" and bw != 0.01:
                        continue
                    t1 = time.process_time()
                    est = estimate_omega(store, mu, bin_width=bw, n_boot=a.bootstrap, delta=delta,
                                         dedup=dd, linkage=linkage, single_linkage_check=False)
                    try:
                        f = ent.fit_entropy(est, n=store.lattice.n, width=store.width)
                        peak, ci = f"{f.phi_peak:.3f}", f"[{f.phi_peak_ci[0]:.3f}, {f.phi_peak_ci[1]:.3f}]"
                    except AnalysisError as exc:
                        peak, ci = "—", str(exc)
                    tot = est.design[np.isfinite(est.design)].sum()      # the default estimate
                    dt = t_dedup + time.process_time() - t1
                    print(f"| {mu:g} | {delta:g} | {linkage} | {bw:g} | {dd.n_states} | {tot:.3g} | {peak} | {ci} | {dt:.1f} |",
                          flush=True)


if __name__ == "__main__":
    main()
