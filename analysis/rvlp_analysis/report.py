"""`rvlp-analyze report RUN_DIR`: everything, written to RUN_DIR/analysis/."""
from __future__ import annotations

import json
import math
import os
import warnings

import numpy as np

from . import entropy as ent
from . import figures
from . import tapping as tap
from .errors import AnalysisError, AnalysisWarning
from .omega import default_edges, estimate_omega, lattice_density
from .store import open_store

PAPER_NUMBERS = {
    "phi_rlp_high_mu": 0.772,   # phi_max at high friction (Fig. 1b)
    "phi_rvlp": 0.675,
    "phi_rcp_crystal": 0.82,    # where crystallisation stops Omega from vanishing
    "lattice_states": 1e9,      # "slightly more than 10^9"
    "runs_per_mu": 20000,
}


def _check_run_dir(run_dir, store, out, force):
    job = os.path.join(run_dir, "job.toml")
    if os.path.exists(job) and store.job_toml:
        with open(job, encoding="utf-8", errors="replace") as fh:
            text = fh.read()
        if text.strip() != store.job_toml.strip():
            raise AnalysisError(f"{job} differs from the job stored in store.h5: the store belongs "
                                f"to another campaign")
    old = os.path.join(out, "summary.json")
    if os.path.exists(old) and not force:
        try:
            with open(old) as fh:
                prev = json.load(fh).get("campaign_id")
        except (OSError, ValueError):
            prev = None
        if prev is not None and prev != store.campaign_id:
            raise AnalysisError(f"{old} is the analysis of another campaign ({prev!r}); "
                                f"refusing to overwrite it (use --force)")


def entropy_from_run(run_dir, mu=None, *, bin_width=0.01, n_boot=50, seed=0):
    """(store, mu, OmegaEstimate, EntropyFit or None) for one mu of a run directory."""
    store = open_store(run_dir)
    for w in store.warnings:
        warnings.warn(w, AnalysisWarning, stacklevel=2)
    if mu is None:
        have = [m for m in store.mus if store.results[m].settled.any()]
        if not have:
            raise AnalysisError("no mu of this store has settled runs")
        mu = max(have)
    est = estimate_omega(store, float(mu), bin_width=bin_width, n_boot=n_boot, seed=seed)
    try:
        fit = ent.fit_entropy_auto(est, n=store.lattice.n, width=store.width)
        if fit.message:
            warnings.warn(f"mu = {mu:g}: {fit.message}", AnalysisWarning, stacklevel=2)
    except AnalysisError as exc:
        warnings.warn(f"mu = {mu:g}: {exc}", AnalysisWarning, stacklevel=2)
        fit = None
    return store, float(mu), est, fit


def measured_entropy(est, n=20, width=4.0, estimator="eq1"):
    """The tabulated S(phi) of the estimate the entropy fit used (Eq. (1), or Chao-Lin where
    Eq. (1) broke down)."""
    if estimator == "chao":
        with np.errstate(divide="ignore"):
            s = np.where(est.chao > 0, np.log(np.where(est.chao > 0, est.chao, 1.0)), np.nan)
    else:
        s, _ = est.entropy
    return ent.TabulatedEntropy(est.centers, s, n=n, width=width)


def _f(x, nd=4):
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def run_report(run_dir, *, bin_width=0.01, n_boot=200, seed=0, mus=None, force=False):
    run_dir = os.fspath(run_dir)
    if not os.path.isdir(run_dir):
        raise AnalysisError(f"{run_dir}: not a run directory")
    store = open_store(run_dir)
    out = os.path.join(run_dir, "analysis")
    _check_run_dir(run_dir, store, out, force)
    notes = list(store.warnings)
    for w in store.warnings:
        warnings.warn(w, AnalysisWarning, stacklevel=2)
    chosen = store.mus if mus is None else [float(m) for m in mus]
    for m in chosen:
        if m not in store.results:
            raise AnalysisError(f"store has no results for mu = {m:g}")
    estimates, fits = [], {}
    for m in chosen:
        r = store.results[m]
        if r.n_rows == 0:
            msg = f"mu = {m:g}: no runs stored yet, skipped"
            notes.append(msg)
            warnings.warn(msg, AnalysisWarning, stacklevel=2)
            continue
        est = estimate_omega(store, m, bin_width=bin_width, n_boot=n_boot, seed=seed)
        notes.extend(est.notes)
        estimates.append(est)
        try:
            fits[m] = ent.fit_entropy_auto(est, n=store.lattice.n, width=store.width)
            if fits[m].message:
                msg = f"mu = {m:g}: {fits[m].message}"
                notes.append(msg)
                warnings.warn(msg, AnalysisWarning, stacklevel=2)
        except AnalysisError as exc:
            msg = f"mu = {m:g}: {exc}"
            notes.append(msg)
            warnings.warn(msg, AnalysisWarning, stacklevel=2)
    if not estimates:
        raise AnalysisError("no mu has stored runs: nothing to analyse")
    os.makedirs(out, exist_ok=True)

    # ---- figures
    lat_edges = default_edges(store.lattice.phi, bin_width)
    lat_c = 0.5 * (lat_edges[1:] + lat_edges[:-1])
    lat_counts = lattice_density(store, lat_edges)
    figs = {"fig1a": figures.fig1a(os.path.join(out, "fig1a_omega.png"), lat_c, lat_counts, estimates, fits)}
    fitted_mu = [m for m in fits]
    if fitted_mu:
        figs["fig1b"] = figures.fig1b(os.path.join(out, "fig1b_phi_rlp.png"), fitted_mu,
                                      [fits[m].phi_rlp for m in fitted_mu],
                                      [fits[m].phi_rlp_ci for m in fitted_mu],
                                      [fits[m].phi_rlp_raw for m in fitted_mu])
    models = {"supplement fit": ent.PAPER}
    eos_models = {"supplement fit": ent.PAPER}
    best = max(estimates, key=lambda e: e.mu)
    try:
        used = fits[best.mu].estimator if best.mu in fits else "eq1"
        models[f"measured S, mu = {best.mu:g}"] = measured_entropy(best, store.lattice.n, store.width, used)
    except AnalysisError as exc:
        notes.append(f"measured entropy unusable for tapping: {exc}")
    if best.mu in fits:
        eos_models[f"fit, mu = {best.mu:g}"] = fits[best.mu].model
    figs["fig3a"] = figures.fig3a(os.path.join(out, "fig3a_transition.png"), models)
    figs["fig3b"] = figures.fig3b(os.path.join(out, "fig3b_taps.png"), models)
    figs["fig3c"] = figures.fig3c(os.path.join(out, "fig3c_steady.png"), models)
    figs["fig3d"] = figures.fig3d(os.path.join(out, "fig3d_eos.png"), eos_models)

    # ---- summary
    def fnum(x):
        return None if x is None or not math.isfinite(float(x)) else float(x)

    mus_done = [e.mu for e in estimates]
    summary = {
        "campaign_id": store.campaign_id,
        "complete": store.complete,
        "store": os.path.abspath(store.path),
        "mu": mus_done,
        "phi_rlp": [fnum(fits[m].phi_rlp) if m in fits else None for m in mus_done],
        "phi_rlp_ci": [list(map(fnum, fits[m].phi_rlp_ci)) if m in fits else None for m in mus_done],
        "phi_rlp_raw": [fnum(fits[m].phi_rlp_raw) if m in fits else None for m in mus_done],
        "phi_rvlp": None,
        "phi_rvlp_error": None,
        "fit": {repr(m): (fits[m].as_dict() if m in fits else None) for m in mus_done},
        "n_starts": [e.n_planned for e in estimates],
        "n_runs": [e.n_rows for e in estimates],
        "n_settled": [e.n_settled for e in estimates],
        "n_unsettled": [e.n_unsettled for e in estimates],
        "n_distinct": [e.n_distinct for e in estimates],
        "n_distinct_single_linkage": [e.n_distinct_single for e in estimates],
        "omega_total": [fnum(e.omega.sum()) for e in estimates],
        "chao_total": [fnum(e.chao.sum()) for e in estimates],
        "flagged_bins": [int(e.flagged.sum()) for e in estimates],
        "lattice_total": str(store.lattice.total),
        "bin_width": bin_width,
        "bootstrap": n_boot,
        "tapping_paper_dphi_0.05": fnum(tap.steady_state(ent.PAPER, 0.05)),
        "beta_zero_paper": fnum(ent.beta_zero(ent.PAPER)),
        "figures": {k: os.path.basename(v) for k, v in figs.items()},
        "warnings": notes,
        "omega": {repr(e.mu): {"phi": e.centers.tolist(), "omega": e.omega.tolist(),
                                "omega_err": e.omega_err.tolist(), "first": e.first.tolist(),
                                "pair": e.pair.tolist(), "chao": e.chao.tolist(),
                                "chao_err": e.chao_err.tolist(), "n_runs": e.n_runs.tolist(),
                                "flagged": e.flagged.tolist()} for e in estimates},
    }
    if fits:
        m = max(fits)
        summary["phi_rvlp"] = fnum(fits[m].model.phi_rvlp)
        summary["phi_rvlp_error"] = fnum(fits[m].errors["phi_rvlp"])
        summary["phi_rvlp_from_mu"] = m
    with open(os.path.join(out, "summary.json"), "w") as fh:
        json.dump(summary, fh, indent=1)
    with open(os.path.join(out, "report.md"), "w") as fh:
        fh.write(_report_md(store, estimates, fits, summary))
    return summary


def _report_md(store, estimates, fits, summary):
    P = PAPER_NUMBERS
    L = []
    L.append(f"# Analysis of campaign `{store.campaign_id}`\n")
    L.append(f"Store: `{store.path}` — {'complete' if store.complete else '**partial** (campaign not complete)'}; "
             f"lattice: N = {store.lattice.n}, K = {store.lattice.resolution}, width = {store.width:g} D, "
             f"{store.lattice.total:,} lattice-stable configurations.\n")
    if summary["warnings"]:
        L.append("## Warnings\n")
        L.extend(f"- {w}" for w in summary["warnings"])
        L.append("")
    L.append("## Runs and states per μ\n")
    L.append("| μ | planned | stored | settled | unsettled (excluded) | distinct states (greedy; single linkage) | Σ Ω_μ (Eq. 1) | Σ Chao-Lin | bins flagged |")
    L.append("|---|---|---|---|---|---|---|---|---|")
    for e in estimates:
        L.append(f"| {e.mu:g} | {e.n_planned} | {e.n_rows} | {e.n_settled} | {e.n_unsettled} | {e.n_distinct}; {e.n_distinct_single} | "
                 f"{e.omega.sum():.4g} | {e.chao.sum():.4g} | {int(e.flagged.sum())} |")
    L.append("")
    L.append("## Fits S(φ) = A (φ − φ_rvlp)^α (φ_rcp − φ)^β\n")
    L.append("Fitted estimate: Eq. (1) where it leaves at least 6 bins with Ω > 1, else Chao–Lin "
             "(column *Ω fitted*; see the notes).\n")
    L.append("| μ | Ω fitted | A | φ_rvlp | φ_rcp | α | β | χ²/dof | φ_rlp (fit) | 95% CI | φ_rlp (raw argmax) |")
    L.append("|---|---|---|---|---|---|---|---|---|---|---|")
    for e in estimates:
        f = fits.get(e.mu)
        if f is None:
            L.append(f"| {e.mu:g} | fit failed | | | | | | | | | |")
            continue
        p, er = f.model.params(), f.errors
        pinned = er.get("at_bound", [])
        cell = lambda k, nd=3: f"{p[k]:.{nd}f} ± {er[k]:.{nd}f}" + (" (at bound)" if k in pinned else "")
        label = {"eq1": "Eq. (1)", "chao": "Chao–Lin"}[f.estimator]
        L.append(f"| {e.mu:g} | {label} | {cell('A', 2)} | {cell('phi_rvlp')} | {cell('phi_rcp')} | {cell('alpha')} | "
                 f"{cell('beta')} | {f.chi2_red:.2f} | {f.phi_rlp:.4f} | [{f.phi_rlp_ci[0]:.4f}, {f.phi_rlp_ci[1]:.4f}] | "
                 f"{f.phi_rlp_raw:.4f} |")
    L.append("")
    L.append("## Ours against the paper\n")
    hi = max(fits) if fits else None
    ours_rlp = fits[hi].phi_rlp if hi is not None else float("nan")
    ours_rvlp = fits[hi].model.phi_rvlp if hi is not None else float("nan")
    ours_rcp = fits[hi].model.phi_rcp if hi is not None else float("nan")
    L.append("| quantity | paper | this campaign | note |")
    L.append("|---|---|---|---|")
    L.append(f"| φ_rlp(μ → large) | {P['phi_rlp_high_mu']} | {_f(ours_rlp)} (μ = {hi}) | argmax of the fitted S at the largest μ |")
    L.append(f"| φ_rvlp | {P['phi_rvlp']} | {_f(ours_rvlp)} | lower zero of the fitted S |")
    L.append(f"| φ_rcp | ≈ {P['phi_rcp_crystal']} (crystallisation; supplement fit 0.87) | {_f(ours_rcp)} | upper zero of the fitted S |")
    L.append(f"| lattice states | slightly more than 10^9 | {store.lattice.total:.4g} | exact count in /lattice |")
    L.append(f"| runs per μ | 2·10^4 | {', '.join(str(e.n_rows) for e in estimates)} | |")
    L.append(f"| φ where β_conf = 0 (supplement fit) | {P['phi_rlp_high_mu']} (quoted φ_rlp) | {ent.beta_zero(ent.PAPER):.4f} | "
             "the supplement's own parameters put the maximum of S at (αφ_rcp + βφ_rvlp)/(α+β) = 0.802, not 0.772 |")
    L.append("")
    L.append("### Where and why the numbers may differ\n")
    diffs = []
    if hi is not None:
        if abs(ours_rlp - P["phi_rlp_high_mu"]) > 0.01:
            lo_ci, hi_ci = fits[hi].phi_rlp_ci
            inside = "includes" if lo_ci <= P["phi_rlp_high_mu"] <= hi_ci else "excludes"
            diffs.append(f"φ_rlp = {ours_rlp:.3f} (μ = {hi}) differs from 0.772 by {ours_rlp - 0.772:+.3f}; "
                         f"its 95% interval [{lo_ci:.3f}, {hi_ci:.3f}] {inside} 0.772.")
        if abs(ours_rvlp - P["phi_rvlp"]) > 0.01:
            diffs.append(f"φ_rvlp = {ours_rvlp:.3f} differs from 0.675 by {ours_rvlp - 0.675:+.3f}.")
    L.extend(f"- {d}" for d in diffs)
    L.append("- The zeros φ_rvlp and φ_rcp of the fit are extrapolations where log Ω → 0 (one state per "
             f"bin of width {summary['bin_width']}); they shift with the bin width and with the sample size "
             "(edge bins hold a few runs with design weights ≫ 1), so they are less robust than φ_rlp.")
    L.append("- The paper's A = 7 normalisation makes S vanish at the ends; its Ω is known only up to a "
             "constant factor, while ours is an absolute count estimate (Horvitz–Thompson).")
    if any(e.n_rows < P["runs_per_mu"] for e in estimates):
        L.append("- Fewer runs per μ than the paper's 2·10^4: wider error bars, and the pair term "
                 "(coincidences) is estimated from few pairs.")
    if store.lattice.total < 1e8:
        L.append("- This campaign's lattice is much smaller than the paper's (~10^9 states): a demo or "
                 "reduced model, so the numbers are not expected to match.")
    L.append("- Our DEM is a re-implementation (Silbert et al. 2001 contact model; parameters in /dem); "
             "the paper does not give its stiffness, damping or rest criterion.")
    L.append("")
    L.append("## Figures\n")
    for k, v in summary["figures"].items():
        L.append(f"- {k}: ![{k}]({v})")
    L.append("")
    L.append("Estimators, formulas and their validation: docs/analysis.md.\n")
    return "\n".join(L)
