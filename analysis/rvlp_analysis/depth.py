"""How the intervals shrink with depth: the analysis of the first d draws of every stratum.

A campaign draws stratum k's starts from its own prefix-stable stream (the first n draws are the
same for every n: a uniform sample without replacement of size n, whatever n) and numbers them
layer by layer, draw-major within a layer (docs/store-format.md, "Start ids"), so within one
stratum the start ids increase with the draw index. The starts of draw index < d in every stratum
(its first min(d, n_k) ids) are therefore EXACTLY the starts of an equal-allocation campaign of d
starts per stratum (capped by the stratum's population, as the job file caps): `prefix_store`
returns that sub-campaign with its design (n_starts, allocation, inclusion probabilities)
rewritten to match, so every estimator weights a settled run by N_k/m_k of the subset.
`tests/analysis/test_depth.py` checks the draw order against rvlp_hpc.lattice.sampling.start_order.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import replace

import numpy as np

from . import entropy as ent
from . import loose_end
from .errors import AnalysisError, AnalysisWarning
from .omega import estimate_omega
from .report import CRYSTAL_PHI
from .store import Store


def draw_index(stratum) -> np.ndarray:
    """Draw index of every start id within its stratum (0 for its first start, ...): its rank
    among the ids of the stratum, which is the draw index under the layered, draw-major order."""
    stratum = np.asarray(stratum, np.int64)
    out = np.empty(len(stratum), np.int64)
    for k in np.unique(stratum):
        ids = np.flatnonzero(stratum == k)
        out[ids] = np.arange(len(ids))
    return out


def prefix_store(store: Store, draws: int) -> Store:
    """The sub-campaign of the first `draws` draws of every stratum (see the module docstring)."""
    draws = int(draws)
    if draws < 1:
        raise AnalysisError(f"draws per stratum must be >= 1, got {draws}")
    d = store.design
    keep = draw_index(store.starts.stratum) < draws
    n_sub = np.minimum(d.n_starts, draws).astype(np.int64)
    stored = np.bincount(store.starts.stratum[keep], minlength=len(d.n_starts))
    if not np.array_equal(stored, n_sub):
        raise AnalysisError(f"/starts holds {stored.sum()} of the {n_sub.sum()} starts of the first {draws} "
                            f"draws per stratum: the store's starts are incomplete")
    design = replace(d, n_starts=n_sub, allocation=n_sub[None, :].copy(),
                     inclusion_probability=n_sub / d.population)
    results, notes = {}, []
    for mu, r in store.results.items():
        rows = keep[r.start_id]
        results[mu] = replace(r, planned=int(keep.sum()), start_id=r.start_id[rows], status=r.status[rows],
                              phi=r.phi[rows], phi_lattice=r.phi_lattice[rows], positions=r.positions[rows],
                              extra={k: (v[rows] if np.ndim(v) and len(v) == r.n_rows else v)
                                     for k, v in r.extra.items()})
        if rows.sum() < keep.sum():
            notes.append(f"mu = {mu:g}: {int(rows.sum())} of the {int(keep.sum())} starts of the first "
                         f"{draws} draws per stratum have a result row (partial campaign)")
    return replace(store, design=design, results=results, warnings=list(store.warnings) + notes)


def depth_point(store: Store, mu: float, *, bin_width=0.01, n_boot=200, seed=0) -> dict:
    """The interval widths of one (sub-)campaign at one mu: phi_rlp and its 95 % interval (the
    report's locator on the design estimate), the bins with a two-sided interval, the occupied bins
    below the crystal without one, and phi_rvlp (loose_end.measure_phi_rvlp)."""
    est = estimate_omega(store, mu, bin_width=bin_width, n_boot=n_boot, seed=seed)
    try:
        fit = ent.fit_entropy_auto(est, n=store.lattice.n, width=store.width)
    except AnalysisError as exc:
        warnings.warn(f"mu = {mu:g}: {exc}", AnalysisWarning, stacklevel=2)
        fit = None
    design = fit is not None and fit.estimator == "design"
    peak = fit.phi_peak if design else float("nan")
    ci = list(fit.phi_peak_ci) if design else [float("nan")] * 2
    r = store.results[mu]
    phi = r.phi[r.settled]
    two_sided = np.isfinite(est.design) & np.isfinite(est.design_hi95) & (est.n_runs > 0)
    occupied = est.n_runs > 0
    below = est.centers < CRYSTAL_PHI
    rv = loose_end.measure_phi_rvlp(est, peak, float(phi.min()), seed=seed)
    fin = lambda x: None if x is None or not math.isfinite(x) else float(x)
    return {"mu": float(mu), "runs": int(est.n_rows), "settled": int(est.n_settled),
            "phi_rlp": fin(peak), "phi_rlp_ci": [fin(c) for c in ci],
            "phi_rlp_width": fin(ci[1] - ci[0]),
            "phi_rlp_reason": None if design else "the design estimate has too few bins with a repeat",
            "bins_two_sided": int(two_sided.sum()), "bins_occupied": int(occupied.sum()),
            "unresolved_below_crystal": int((occupied & ~two_sided & below).sum()),
            "loosest_minimum": float(phi.min()),
            "phi_rvlp": rv.phi_rvlp, "phi_rvlp_ci": rv.ci, "phi_rvlp_width": rv.ci_width,
            "phi_rvlp_status": rv.status, "phi_rvlp_reason": rv.reason,
            "phi_rvlp_zero_extrapolated": rv.zero_extrapolated}


def depth_table(rows) -> list:
    """Markdown lines of `depth_point` rows (with a `draws` key)."""
    f = lambda x, nd=3: "—" if x is None else f"{x:.{nd}f}"
    L = ["| draws per stratum | μ | settled runs | φ_rlp [95 %] | width | bins two-sided / occupied | "
         "occupied below the crystal without | φ_rvlp [95 %] | width | φ_rvlp status |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        rlp = "—" if r["phi_rlp"] is None else f"{r['phi_rlp']:.3f} [{f(r['phi_rlp_ci'][0])}, {f(r['phi_rlp_ci'][1])}]"
        rv = "—" if r["phi_rvlp"] is None else f"{r['phi_rvlp']:.3f} [{r['phi_rvlp_ci'][0]:.3f}, {r['phi_rvlp_ci'][1]:.3f}]"
        z = r["phi_rvlp_zero_extrapolated"]
        status = r["phi_rvlp_status"] + ("" if r["phi_rvlp"] is not None or z is None else f" (point fit {z:.3f})")
        L.append(f"| {r['draws']} | {r['mu']:g} | {r['settled']} | {rlp} | {f(r['phi_rlp_width'])} | "
                 f"{r['bins_two_sided']} / {r['bins_occupied']} | {r['unresolved_below_crystal']} | {rv} | "
                 f"{f(r['phi_rvlp_width'])} | {status} |")
    return L


def depth_figure(path, rows, targets=(0.01, loose_end.WIDTH_TARGET)):
    """Three panels against settled runs per mu (log x), one line per mu: the width of the phi_rlp
    95 % interval (dashed: issue 13's 0.01), the bins with a two-sided interval (dotted: occupied
    bins), and phi_rvlp with its 95 % interval (open markers: the extrapolated zero where no value is
    quoted; dashed: the paper's 0.675)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    mus = sorted({r["mu"] for r in rows})
    colors = plt.cm.viridis(np.linspace(0, 0.9, max(len(mus), 1)))
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.6))
    off = []
    for c, mu in zip(colors, mus):
        rs = sorted((r for r in rows if r["mu"] == mu), key=lambda r: r["settled"])
        x = np.array([r["settled"] for r in rs], float)
        w = np.array([np.nan if r["phi_rlp_width"] is None else r["phi_rlp_width"] for r in rs])
        axes[0].plot(x, w, "o-", color=c, label=f"μ = {mu:g}")
        axes[1].plot(x, [r["bins_two_sided"] for r in rs], "o-", color=c)
        axes[1].plot(x, [r["bins_occupied"] for r in rs], ":", color=c, lw=1)
        jit = 1.0 + 0.03 * (mus.index(mu) - 0.5 * (len(mus) - 1))     # side by side, not on top
        for r, xx in zip(rs, x * jit):
            if r["phi_rvlp"] is not None:
                lo, hi = r["phi_rvlp_ci"]
                axes[2].errorbar([xx], [r["phi_rvlp"]], yerr=[[r["phi_rvlp"] - lo], [hi - r["phi_rvlp"]]],
                                 fmt="o", color=c, capsize=3)
            elif r["phi_rvlp_zero_extrapolated"] is not None:
                off.append((xx, r["phi_rvlp_zero_extrapolated"], c))
            axes[2].plot([xx], [r["loosest_minimum"]], "v", color=c, ms=4)
    # the y range of the loosest minima and the quoted values; extrapolated zeros beyond it are
    # drawn at its lower edge (arrow), so one far extrapolation does not flatten the panel
    near = [r["loosest_minimum"] for r in rows] + [r["phi_rvlp_ci"][0] for r in rows if r["phi_rvlp"] is not None]
    lowest = min(r["loosest_minimum"] for r in rows)
    y0, y1 = max(min(near) - 0.03, lowest - 0.08), max(r["loosest_minimum"] for r in rows) + 0.03
    for xx, z, c in off:
        axes[2].plot([xx], [max(z, y0 + 0.004)], ls="none", marker=r"$\downarrow$" if z < y0 else "o",
                     mfc="none", color=c, ms=9)
    axes[2].set_ylim(y0, max(y1, loose_end.PAPER_PHI_RVLP + 0.01))
    axes[0].axhline(targets[0], color="gray", ls="--", lw=1, label="0.01 (issue 13)")
    axes[0].set_ylabel(r"width of the 95 % interval of $\phi_{rlp}$")
    axes[1].set_ylabel("bins with a two-sided interval (dotted: occupied)")
    axes[2].axhline(loose_end.PAPER_PHI_RVLP, color="gray", ls="--", lw=1)
    axes[2].set_ylabel(r"$\phi_{rvlp}$ (95 %); open: zero not quoted (arrow: below); ▼ loosest minimum", fontsize=8)
    titles = (r"$\phi_{rlp}$ interval", "resolved bins", r"$\phi_{rvlp}$ (paper 0.675 dashed)")
    for ax, t in zip(axes, titles):
        ax.set_xscale("log")
        ax.set_xlabel("settled runs per μ")
        ax.set_title(t, fontsize=10)
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=7, ncol=2)
    fig.suptitle("Depth: the first d draws of every stratum (exact equal-allocation sub-campaigns)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
