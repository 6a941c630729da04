"""phi_rlp, the loosest packs, the crystal's phi and the tapping curve under each phi convention
(rvlp_analysis.phi_convention: h2y, band, surface), from the stored positions of a run directory.

    .venv/bin/python benchmarks/phi_conventions.py RUN_DIR [--bootstrap 50]

Prints markdown (docs/reproduction/phi_conventions.md). Uses only rvlp_analysis.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from rvlp_analysis import entropy as ent
from rvlp_analysis import tapping as tap
from rvlp_analysis.errors import AnalysisError
from rvlp_analysis.omega import estimate_omega
from rvlp_analysis.phi_convention import CONVENTIONS, with_convention
from rvlp_analysis.report import measured_entropy
from runtools import machine_line, parse_and_open

DPHI = (0.01, 0.03, 0.05, 0.1)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--bootstrap", type=int, default=50)
    a, raw = parse_and_open(ap, argv)
    print(f"{machine_line()}; {a.run_dir}: N = {raw.lattice.n}, μ = {', '.join(f'{m:g}' for m in raw.mus)}\n")
    print("| convention | μ | φ_rlp (max of S, design) [95 %] | min φ_f | 0.1 % | median | crystal φ (h2y ≥ 0.87) | "
          "starts: mean φ' | tapping φ(δφ) at " + ", ".join(f"{d:g}" for d in DPHI) + " (measured S, largest μ) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for conv in CONVENTIONS:
        t0 = time.process_time()
        store = with_convention(raw, conv)
        starts = store.starts.phi_lattice
        tapping = "—"
        for mu in store.mus:
            r, r0 = store.results[mu], raw.results[mu]
            ok = r.settled
            if not ok.any():
                continue
            est = estimate_omega(store, mu, n_boot=a.bootstrap)
            try:
                fit = ent.fit_entropy_auto(est, n=store.lattice.n, width=store.width)
                pk = f"{fit.phi_peak:.3f} [{fit.phi_peak_ci[0]:.3f}, {fit.phi_peak_ci[1]:.3f}]"
                if fit.estimator != "design":
                    pk += f" ({fit.estimator})"
            except AnalysisError as exc:
                fit, pk = None, f"— ({exc})"
            if mu == max(store.mus) and fit is not None:
                try:
                    model = measured_entropy(est, store.lattice.n, store.width, fit.estimator)
                    tapping = ", ".join(f"{tap.steady_state(model, d):.3f}" for d in DPHI)
                except AnalysisError as exc:
                    tapping = f"— ({exc})"
            phi = r.phi[ok]
            cryst = r0.phi[ok] >= 0.87
            cphi = f"{np.median(phi[cryst]):.3f} ({100 * cryst.mean():.0f} %)" if cryst.any() else "—"
            tp = tapping if mu == max(store.mus) else ""
            print(f"| {conv} | {mu:g} | {pk} | {phi.min():.3f} | {np.quantile(phi, 0.001):.3f} | "
                  f"{np.median(phi):.3f} | {cphi} | {starts.mean():.4f} | {tp} |", flush=True)
        print(f"<!-- {conv}: {time.process_time() - t0:.0f} CPU s -->")


if __name__ == "__main__":
    main()
