"""`rvlp-analyze report RUN_DIR`: everything, written to RUN_DIR/analysis/."""
from __future__ import annotations

import json
import math
import os
import tempfile
import warnings

import numpy as np

from . import entropy as ent
from . import figures
from . import tapping as tap
from . import heterogeneity as het
from . import choices
from . import peak_systematic as psys
from . import loose_end
from .errors import AnalysisError, AnalysisNote, AnalysisWarning
from .omega import DEFAULT_ABUNDANT_HITS, default_edges, design_estimator_name, estimate_omega, lattice_density
from .phi_convention import with_convention
from .reportlock import ReportLock
from .store import open_store

PAPER_NUMBERS = {
    "phi_rlp_high_mu": 0.772,   # phi_max at high friction (Fig. 1b)
    "phi_rvlp": 0.675,
    "phi_rcp_crystal": 0.82,    # where crystallisation stops Omega from vanishing
    "lattice_states": 1e9,      # "slightly more than 10^9"
    "runs_per_mu": 20000,
}


CRYSTAL_PHI = 0.87      # h2y phi_f of the triangular crystal of 20 disks and above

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


FIGURE_FILES = {"fig1a": "fig1a_omega.png", "fig1b": "fig1b_phi_rlp.png", "fig3a": "fig3a_transition.png",
                "fig3b": "fig3b_taps.png", "fig3c": "fig3c_steady.png", "fig3d": "fig3d_eos.png"}


REPORT_BYTES = 4 * 2**20     # six figures (30-300 KB each), summary.json and report.md, generously


def _check_writable(run_dir):
    """Refuse, before any work, a report that could not write RUN_DIR/analysis/."""
    out = os.path.join(run_dir, "analysis")
    if os.path.lexists(out) and not os.path.isdir(out):
        raise AnalysisError(f"{out} exists and is not a directory; move it away to write the report")
    where = out if os.path.isdir(out) else run_dir
    try:   # os.access says yes to root everywhere, also on a read-only mount: really create a file
        with tempfile.TemporaryFile(dir=where):
            pass
    except OSError as exc:
        raise AnalysisError(f"cannot write the report into {where} ({exc.strerror})") from None
    st = os.statvfs(where)
    if st.f_bavail * st.f_frsize < REPORT_BYTES:
        raise AnalysisError(f"the report needs about {REPORT_BYTES >> 20} MiB of disk space, {where} has "
                            f"{st.f_bavail * st.f_frsize >> 10} KiB free; free space first")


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


def measured_entropy(est, n=20, width=4.0, estimator="design"):
    """The tabulated S(phi) = log Omega of one estimator (default: the one the fits use)."""
    s, _, _, _ = ent.estimate_series(est, estimator)
    return ent.TabulatedEntropy(est.centers, s, n=n, width=width)


def _f(x, nd=4):
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


# a fit whose chi^2 has a p-value below this does not describe the data: its numbers are null
FIT_P_MIN = 0.01


def fit_verdict(fit, name):
    """None if the fitted parameter `name` is supported by the evidence, else the reason why not."""
    from scipy.stats import chi2
    if fit is None:
        return "no fit"
    dof = max(fit.n_bins - 5, 1)
    p = float(chi2.sf(fit.chi2_red * dof, dof))
    if p < FIT_P_MIN:
        return f"power-law fit rejected: chi2/dof = {fit.chi2_red:.2f} on {dof} dof (p = {p:.2g} < {FIT_P_MIN})"
    pinned = fit.errors.get("at_bound", [])
    if name == "phi_max" and pinned:      # the argmax depends on every parameter
        return f"power-law parameters at their bounds: {', '.join(pinned)}"
    if name in pinned:
        return f"{name} of the power-law fit is at its bound"
    return None


def run_report(run_dir, *, bin_width=0.01, n_boot=200, seed=0, mus=None, force=False, phi_convention="h2y",
               abundant_hits=DEFAULT_ABUNDANT_HITS):
    run_dir = os.fspath(run_dir)
    if not os.path.isdir(run_dir):
        raise AnalysisError(f"{run_dir}: not a run directory")
    _check_writable(run_dir)
    with ReportLock(run_dir):        # one report writes analysis/ at a time
        return _run_report(run_dir, bin_width=bin_width, n_boot=n_boot, seed=seed, mus=mus, force=force,
                           phi_convention=phi_convention, abundant_hits=abundant_hits)


def _run_report(run_dir, *, bin_width, n_boot, seed, mus, force, phi_convention, abundant_hits):
    raw = open_store(run_dir)
    store = with_convention(raw, phi_convention)
    out = os.path.join(run_dir, "analysis")
    _check_run_dir(run_dir, store, out, force)
    notes = list(store.warnings)
    for w in store.warnings:
        warnings.warn(w, AnalysisWarning, stacklevel=2)
    chosen = store.mus if mus is None else [float(m) for m in mus]
    for m in chosen:
        if m not in store.results:
            raise AnalysisError(f"store has no results for mu = {m:g}")
    estimates, fits, fallbacks = [], {}, []
    for m in chosen:
        r = store.results[m]
        if r.n_rows == 0:
            msg = f"mu = {m:g}: no runs stored yet, skipped"
            notes.append(msg)
            warnings.warn(msg, AnalysisWarning, stacklevel=2)
            continue
        est = estimate_omega(store, m, bin_width=bin_width, n_boot=n_boot, seed=seed, abundant_hits=abundant_hits)
        notes.extend(est.notes)
        estimates.append(est)
        try:
            fits[m] = ent.fit_entropy_auto(est, n=store.lattice.n, width=store.width)
            if fits[m].message:
                msg = f"mu = {m:g}: {fits[m].message}"
                notes.append(msg)
                fallbacks.append(msg)
        except AnalysisError as exc:
            msg = f"mu = {m:g}: {exc}"
            notes.append(msg)
            warnings.warn(msg, AnalysisWarning, stacklevel=2)
    if not estimates:
        raise AnalysisError("no mu has stored runs: nothing to analyse")
    _warn_fallbacks(fallbacks, fits, estimates, notes)
    os.makedirs(out, exist_ok=True)

    # ---- figures
    lat_edges = default_edges(store.lattice.phi, bin_width)
    lat_c = 0.5 * (lat_edges[1:] + lat_edges[:-1])
    lat_counts = lattice_density(store, lat_edges)
    figs = {"fig1a": figures.fig1a(os.path.join(out, FIGURE_FILES["fig1a"]), lat_c, lat_counts, estimates, fits)}
    fitted_mu = [m for m in fits]     # fig1b is drawn with the systematic band, below
    models = {"supplement fit": ent.PAPER}
    eos_models = {"supplement fit": ent.PAPER}
    best = max(estimates, key=lambda e: e.mu)
    try:
        used = fits[best.mu].estimator if best.mu in fits else "design"
        models[f"measured S, mu = {best.mu:g}"] = measured_entropy(best, store.lattice.n, store.width, used)
    except AnalysisError as exc:
        notes.append(f"measured entropy unusable for tapping: {exc}")
    if best.mu in fits:
        eos_models[f"power-law fit to measured S, mu = {best.mu:g}"] = fits[best.mu].model
    if f"measured S, mu = {best.mu:g}" in models:
        eos_models[f"measured S (bin differences), mu = {best.mu:g}"] = models[f"measured S, mu = {best.mu:g}"]
    figs["fig3a"] = figures.fig3a(os.path.join(out, FIGURE_FILES["fig3a"]), models)
    figs["fig3b"] = figures.fig3b(os.path.join(out, FIGURE_FILES["fig3b"]), models)
    figs["fig3c"] = figures.fig3c(os.path.join(out, FIGURE_FILES["fig3c"]), models)
    figs["fig3d"] = figures.fig3d(os.path.join(out, FIGURE_FILES["fig3d"]), eos_models)
    for key, name in FIGURE_FILES.items():   # a figure this report could not draw: no stale one of an earlier report
        if key not in figs and key != "fig1b" and os.path.isfile(os.path.join(out, name)):
            os.remove(os.path.join(out, name))

    # ---- robustness of phi_rlp to the estimator, and the loosest packs found
    robust = {}
    for e in estimates:
        row = {}
        for name in ent.ESTIMATORS:
            try:
                done = fits.get(e.mu)
                f = done if done is not None and done.estimator == name else \
                    ent.fit_entropy(e, n=store.lattice.n, width=store.width, estimator=name)
                row[name] = (f.phi_peak, f.phi_peak_ci, f.phi_rlp)
            except AnalysisError:
                row[name] = None
        robust[e.mu] = row
    loose = {}
    for e in estimates:
        r = store.results[e.mu]
        phi = r.phi[r.settled]
        # crystalline = h2y phi >= CRYSTAL_PHI, whatever convention is reported
        crystal = raw.results[e.mu].phi[r.settled] >= CRYSTAL_PHI
        loose[e.mu] = {"q001": float(np.quantile(phi, 0.001)), "q01": float(np.quantile(phi, 0.01)),
                       "q05": float(np.quantile(phi, 0.05)), "median": float(np.median(phi)),
                       "min": float(phi.min()), "crystal_fraction": float(np.mean(crystal)),
                       "crystal_phi": float(np.median(phi[crystal])) if crystal.any() else None,
                       "unsettled_fraction": e.n_unsettled / max(e.n_rows, 1)}
    try:
        band = het.cv_band()
    except (OSError, ValueError, KeyError) as exc:
        band = None
        notes.append(f"no basin-size calibration ({exc.__class__.__name__}): no heterogeneity correction")

    try:
        peak_table = psys.load()
    except (OSError, ValueError) as exc:
        peak_table = None
        notes.append(f"no phi_rlp systematic calibration ({exc.__class__.__name__}): phi_rlp_systematic null")

    # ---- summary
    def fnum(x):
        return None if x is None or not math.isfinite(float(x)) else float(x)

    mus_done = [e.mu for e in estimates]

    def peak_or_null(m):
        f = fits.get(m)
        if f is None or not math.isfinite(f.phi_peak):
            return None, None, "no estimate with enough bins to locate a maximum"
        return fnum(f.phi_peak), list(map(fnum, f.phi_peak_ci)), None

    def fitted(m, name):
        """(value, error, reason): null with the reason where the fit does not support it."""
        f = fits.get(m)
        why = fit_verdict(f, name)
        if why is not None:
            return None, None, why
        if name == "phi_max":
            return fnum(f.phi_rlp), list(map(fnum, f.phi_rlp_ci)), None
        return fnum(f.model.params()[name]), fnum(f.errors[name]), None

    def corrected_series(e):
        if band is None:
            return None
        v, lo, hi = het.corrected(e, band)
        return {"cv_band": list(band), "omega": [fnum(x) for x in v], "lo95": [fnum(x) for x in lo],
                "hi95": [fnum(x) for x in hi]}

    peaks = {m: peak_or_null(m) for m in mus_done}
    by_mu = {e.mu: e for e in estimates}

    def choice_spread(m):
        """The same phi_rlp under the other analysis choices (bin width x0.5, x2; single linkage)."""
        if peaks[m][0] is None or m not in fits or fits[m].estimator != choices.ESTIMATOR:
            return None
        alt = choices.alternative_peaks(store, by_mu[m], bin_width, seed=seed)
        return {"offsets": choices.offsets(peaks[m][0], alt), "peaks": alt}

    def calibrated_name(m):       # the design fit is of the estimate's own design estimator
        f = fits[m].estimator if m in fits else None
        return by_mu[m].design_estimator if f == "design" else f
    syst = {m: psys.systematic(peaks[m][0], m, calibrated_name(m), phi_convention,
                               peak_table, choice_spread(m)) for m in mus_done}
    if fitted_mu:
        figs["fig1b"] = figures.fig1b(os.path.join(out, FIGURE_FILES["fig1b"]), fitted_mu,
                                      [fits[m].phi_peak for m in fitted_mu],
                                      [fits[m].phi_peak_ci for m in fitted_mu],
                                      [fits[m].phi_rlp for m in fitted_mu],
                                      systematic=[syst[m][0] for m in fitted_mu])
    elif os.path.isfile(os.path.join(out, FIGURE_FILES["fig1b"])):
        os.remove(os.path.join(out, FIGURE_FILES["fig1b"]))
    rvlp = {e.mu: loose_end.measure_phi_rvlp(
        e, peaks[e.mu][0] if fits.get(e.mu) is not None and fits[e.mu].estimator == "design" else None,
        loose[e.mu]["min"], seed=seed) for e in estimates}
    summary = {
        "campaign_id": store.campaign_id,
        "complete": store.complete,
        "store": os.path.abspath(store.path),
        "phi_convention": phi_convention,
        "mu": mus_done,
        "phi_rlp": [peaks[m][0] for m in mus_done],
        "phi_rlp_ci": [peaks[m][1] for m in mus_done],
        "phi_rlp_reason": [peaks[m][2] for m in mus_done],
        "phi_rlp_systematic": [syst[m][0] for m in mus_done],
        "phi_rlp_systematic_components": [syst[m][1] for m in mus_done],
        "phi_rlp_systematic_reason": [syst[m][2] for m in mus_done],
        "phi_rlp_systematic_source": psys.source(peak_table),
        "estimator": [fits[m].estimator if m in fits else None for m in mus_done],
        "design_estimator": design_estimator_name(abundant_hits),
        "abundant_hits": abundant_hits,
        "phi_peak_by_estimator": {repr(m): {k: (None if v is None else {"peak": fnum(v[0]), "ci": list(map(fnum, v[1]))})
                                            for k, v in robust[m].items()} for m in mus_done},
        "power_law": {repr(m): (None if m not in fits else
                                {"fit": fits[m].as_dict(),
                                 "chi2_red": fnum(fits[m].chi2_red),
                                 "phi_max": fitted(m, "phi_max")[0], "phi_max_ci": fitted(m, "phi_max")[1],
                                 "reason": fit_verdict(fits[m], "phi_max")}) for m in mus_done},
        "loosest_packs": {repr(m): loose[m] for m in mus_done},
        "phi_rvlp": None,
        "phi_rvlp_error": None,
        "phi_rvlp_reason": "no fit",
        "phi_rvlp_measured": [rvlp[m].phi_rvlp for m in mus_done],
        "phi_rvlp_measured_ci": [rvlp[m].ci for m in mus_done],
        "phi_rvlp_measured_reason": [None if rvlp[m].status == "measured" else rvlp[m].reason for m in mus_done],
        "loose_end": {repr(m): rvlp[m].as_dict(power_law=dict(zip(("phi_rvlp", "error", "reason"),
                                                                  fitted(m, "phi_rvlp")))) for m in mus_done},
        "n_starts": [e.n_planned for e in estimates],
        "n_runs": [e.n_rows for e in estimates],
        "n_settled": [e.n_settled for e in estimates],
        "n_unsettled": [e.n_unsettled for e in estimates],
        "n_distinct": [e.n_distinct for e in estimates],
        "n_distinct_single_linkage": [e.n_distinct_single for e in estimates],
        "design_total": [fnum(e.design[np.isfinite(e.design)].sum()) for e in estimates],
        "omega_total": [fnum(e.omega.sum()) for e in estimates],
        "occupancy_total": [fnum(e.occ[np.isfinite(e.occ)].sum()) for e in estimates],
        "first_total": [fnum(e.first.sum()) for e in estimates],
        "chao_total": [fnum(e.chao.sum()) for e in estimates],
        "flagged_bins": [int(e.flagged.sum()) for e in estimates],
        "lattice_total": str(store.lattice.total),
        "bin_width": bin_width,
        "bootstrap": n_boot,
        "tapping_paper_dphi_0.05": fnum(tap.steady_state(ent.PAPER, 0.05)),
        "beta_zero_paper": fnum(ent.beta_zero(ent.PAPER)),
        "figures": {k: os.path.basename(figs[k]) for k in FIGURE_FILES if k in figs},
        "warnings": notes,
        "omega": {repr(e.mu): {"phi": e.centers.tolist(),
                                "design": [fnum(v) for v in e.design], "design_err": [fnum(v) for v in e.design_err],
                                "design_lo95": [fnum(v) for v in e.design_lo95],
                                "design_hi95": [fnum(v) for v in e.design_hi95],
                                "design_basin": [fnum(v) for v in e.design_basin],
                                "design_abundant": [int(v) for v in e.design_abundant],
                                "design_equal": [fnum(v) for v in e.design_equal],
                                "heterogeneity_corrected": corrected_series(e),
                                "omega": e.omega.tolist(),
                                "omega_err": e.omega_err.tolist(), "first": e.first.tolist(),
                                "pair": e.pair.tolist(), "chao": e.chao.tolist(),
                                "eq1": e.eq1.tolist(), "omega_lo95": e.omega_lo95.tolist(),
                                "occupancy": [fnum(v) for v in e.occ], "occupancy_err": [fnum(v) for v in e.occ_err],
                                "occupancy_lo95": e.occ_lo95.tolist(), "n_obs": e.n_obs.tolist(),
                                "n_pairs": e.n_pairs.tolist(),
                                "chao_err": e.chao_err.tolist(), "n_runs": e.n_runs.tolist(),
                                "flagged": e.flagged.tolist()} for e in estimates},
    }
    if fits:
        m = max(fits)
        v, err, why = fitted(m, "phi_rvlp")
        summary["phi_rvlp"], summary["phi_rvlp_error"], summary["phi_rvlp_reason"] = v, err, why
        summary["phi_rvlp_from_mu"] = m
    with open(os.path.join(out, "summary.json"), "w") as fh:
        json.dump(_finite_or_null(summary), fh, indent=1, allow_nan=False)   # strict JSON for pipelines
    with open(os.path.join(out, "report.md"), "w") as fh:
        fh.write(_report_md(store, estimates, fits, summary, robust, loose))
    return summary


def _warn_fallbacks(fallbacks, fits, estimates, notes):
    """The fits that fell back from the default estimate: one line, not one per mu, when the
    campaign is simply too small for it (the demo); the per-mu details stay in report.md."""
    small = bool(fallbacks) and len(fallbacks) == len(fits) and all("needs at least" in m for m in fallbacks)
    if not small:
        for msg in fallbacks:
            warnings.warn(msg, AnalysisWarning, stacklevel=3)
        return
    runs = sorted(e.n_settled for e in estimates)
    sizes = f"{runs[0]}" if runs[0] == runs[-1] else f"{runs[0]}-{runs[-1]}"
    line = (f"a campaign this small ({sizes} settled runs per mu) shows the exact Omega_L, the "
            f"phi_f distributions and lower bounds on Omega_mu, not where S peaks: too few phi bins hold two runs "
            f"of one state for the default estimate (~10^4 runs per mu do, jobs/paper.toml), so the "
            f"{' / '.join(sorted({ent.ESTIMATORS[f.estimator] for f in fits.values()}))} estimate was fitted; "
            f"per-mu details in report.md")
    notes.append(line)
    warnings.warn(line, AnalysisNote, stacklevel=3)


def _finite_or_null(obj):
    """The summary with every NaN/inf (a missing estimate) as null: strict JSON."""
    if isinstance(obj, dict):
        return {k: _finite_or_null(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_or_null(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _ci(ci, nd=3):
    lo, hi = ci
    return "—" if not (math.isfinite(lo) and math.isfinite(hi)) else f"[{lo:.{nd}f}, {hi:.{nd}f}]"


def _report_md(store, estimates, fits, summary, robust, loose):
    P = PAPER_NUMBERS
    L = []
    L.append(f"# Analysis of campaign `{store.campaign_id}`\n")
    L.append(f"Store: `{store.path}` — {'complete' if store.complete else '**partial** (campaign not complete)'}; "
             f"lattice: N = {store.lattice.n}, K = {store.lattice.resolution}, width = {store.width:g} D, "
             f"{store.lattice.total:,} lattice-stable configurations. φ convention `{summary['phi_convention']}` "
             f"(docs/analysis.md), φ bins of width {summary['bin_width']}, "
             f"{summary['bootstrap']} bootstrap replicates.\n")
    if summary["warnings"]:
        L.append("## Warnings\n")
        L.extend(f"- {w}" for w in summary["warnings"])
        L.append("")
    L.append("## Runs and states per μ\n")
    L.append("Distinct states: greedy (leader) clusters at δ = D/5 in start order; single linkage "
             "(chains merged) in brackets. Σ over bins: T = first term (lattice configurations, an upper "
             "bound on the number of states), Ω̂ = design-aware equal-basin estimate (bins where a "
             "state was hit twice), Ω_lb = max(Eq. (1), Hill-2 bound) (equal to T in bins without a "
             f"coincidence, which dominate its sum). Crystal: φ_f ≥ {CRYSTAL_PHI}.\n")
    L.append("| μ | planned | settled | unsettled | distinct (single) | coincident pairs | abundant | Σ T | Σ Ω̂ | Σ Ω_lb | Σ Chao–Lin | bins with Eq. (1) < 0 | crystal | φ_f: min, 0.1 %, 1 %, median |")
    L.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for e in estimates:
        lz = loose[e.mu]
        L.append(f"| {e.mu:g} | {e.n_planned} | {e.n_settled} | {e.n_unsettled} ({100 * lz['unsettled_fraction']:.2f} %) | "
                 f"{e.n_distinct} ({e.n_distinct_single}) | {int(e.n_pairs.sum()):,} | {int(e.design_abundant.sum())} | "
                 f"{e.first.sum():.3g} | "
                 f"{e.design[np.isfinite(e.design)].sum():.3g} | {e.omega.sum():.3g} | {e.chao.sum():.3g} | "
                 f"{int(((e.eq1 < 0) & (e.n_runs > 0)).sum())} of {int((e.n_runs > 0).sum())} | "
                 f"{100 * lz['crystal_fraction']:.1f} % | {lz['min']:.3f}, {lz['q001']:.3f}, {lz['q01']:.3f}, {lz['median']:.3f} |")
    L.append("")
    L.append("## φ_rlp(μ): where the measured entropy is maximal\n")
    L.append("φ_rlp = the maximum of S = log Ω̂ of the default estimate: vertex of the parabola fitted "
             f"(weights 1/σ_S²) to the bins within ±{ent.PEAK_HALF_WIDTH} of the bin with the largest "
             f"S − {ent.PEAK_Z}σ_S, so that a bin with few coincidences and a huge error bar cannot "
             "capture it. Statistical: 95 % interval over the parametric bootstrap replicates of the "
             "per-bin estimates. Systematic: offsets calibrated on the exact censuses under the "
             "campaign design (unequal basins: from the coverage-dependent bias of the located "
             "maximum to the maximum of the Hill-2 number) plus the spread of the φ conventions and of "
             "the analysis choices (bin width, linkage) on this store; "
             "the true maximum may lie anywhere in φ_rlp + [lo, hi] (docs/analysis.md). The paper's "
             "value at high friction is 0.772.\n")
    L.append("| μ | φ_rlp | statistical 95 % | systematic [lo, hi] | of which heterogeneity | of which φ convention | "
             "of which analysis choices (bin width ×½, ×2; single linkage) | φ_rlp + systematic |")
    L.append("|---|---|---|---|---|---|---|---|")
    for i, m in enumerate(summary["mu"]):
        v, ci = summary["phi_rlp"][i], summary["phi_rlp_ci"][i]
        band, comp = summary["phi_rlp_systematic"][i], summary["phi_rlp_systematic_components"][i]
        stat = "—" if ci is None or None in ci else _ci(ci)
        if band is None:
            why = summary["phi_rlp_systematic_reason"][i] or summary["phi_rlp_reason"][i]
            L.append(f"| {m:g} | {_f(v, 3)} | {stat} | — ({why}) | | | | |")
            continue
        off = lambda b: f"[{b[0]:+.3f}, {b[1]:+.3f}]"

        def choice_cell(c):
            if "analysis" not in c:
                return "—"
            pk = ", ".join("—" if x is None else f"{x:.3f}" for x in c["analysis_peaks"].values())
            return f"{off(c['analysis'])} ({pk})"
        L.append(f"| {m:g} | {_f(v, 3)} | {stat} | {off(band)} | {off(comp['heterogeneity'])} "
                 f"({', '.join(comp['censuses'])}) | "
                 f"{off(comp['convention'])} | {choice_cell(comp)} | [{v + band[0]:.3f}, {v + band[1]:.3f}] |")
    if summary["phi_rlp_systematic_source"]:
        L.append(f"\nSystematic band: {summary['phi_rlp_systematic_source']}.")
    L.append("\nThe same locator on every estimator (95 % bootstrap interval where it has replicates):\n")
    names = list(ent.ESTIMATORS)
    L.append("| μ | " + " | ".join(ent.ESTIMATORS[k] for k in names) + " |")
    L.append("|---|" + "---|" * len(names))
    for e in estimates:
        cells = []
        for k in names:
            v = robust[e.mu].get(k)
            cells.append("—" if v is None else f"{v[0]:.3f} {_ci(v[1])}")
        L.append(f"| {e.mu:g} | " + " | ".join(cells) + " |")
    L.append("")
    L.extend(loose_end.report_lines(summary))
    L.append("## Fits S(φ) = A (φ − φ_rvlp)^α (φ_rcp − φ)^β (the supplement's form)\n")
    L.append("Weighted least squares on log Ω̂ of the bins with a coincidence (errors floored at 2 % of "
             "max S). χ²/dof ≫ 1 or parameters at a bound mean the form does not describe the data.\n")
    L.append("| μ | estimate | A | φ_rvlp | φ_rcp | α | β | χ²/dof | argmax of fit | 95% CI |")
    L.append("|---|---|---|---|---|---|---|---|---|---|")
    for e in estimates:
        f = fits.get(e.mu)
        if f is None:
            L.append(f"| {e.mu:g} | fit failed | | | | | | | | |")
            continue
        p, er = f.model.params(), f.errors
        pinned = er.get("at_bound", [])
        cell = lambda k, nd=3: f"{p[k]:.{nd}f} ± {er[k]:.{nd}f}" + (" (at bound)" if k in pinned else "")
        L.append(f"| {e.mu:g} | {ent.ESTIMATORS[f.estimator]} | {cell('A', 2)} | {cell('phi_rvlp')} | {cell('phi_rcp')} | "
                 f"{cell('alpha')} | {cell('beta')} | {f.chi2_red:.2f} | {f.phi_rlp:.4f}" + (
                     "" if fit_verdict(f, "phi_max") is None else f" (not quoted: {fit_verdict(f, 'phi_max')})")
                 + f" | {_ci(f.phi_rlp_ci, 4)} |")
    L.append("")
    L.append("## Ours against the paper\n")
    hi = max(fits) if fits else None
    L.append("| quantity | paper | this campaign | note |")
    L.append("|---|---|---|---|")
    if hi is not None:
        f = fits[hi]
        k = summary["mu"].index(hi)
        band = summary["phi_rlp_systematic"][k]
        sy = "" if band is None else f", systematic [{band[0]:+.3f}, {band[1]:+.3f}]"
        L.append(f"| φ_rlp(μ → large) | {P['phi_rlp_high_mu']} | {_f(f.phi_peak, 3)} {_ci(f.phi_peak_ci)}{sy} (μ = {hi:g}) | max of the measured S (statistical 95 %, systematic offsets) |")
        rv = summary["phi_rvlp"]
        rvs = f"fit: {rv:.3f}" if rv is not None else f"not determined ({summary['phi_rvlp_reason']})"
        L.append(f"| φ_rvlp | {P['phi_rvlp']} | {rvs}; loosest 0.1 % of packs: {loose[hi]['q001']:.3f} | lower zero of the fitted S; see the notes |")
        L.append(loose_end.paper_row(summary["loose_end"][repr(hi)], hi))
        cphi = loose[hi]["crystal_phi"]
        L.append(f"| crystallisation | ≈ {P['phi_rcp_crystal']} | crystal (h2y φ_f ≥ {CRYSTAL_PHI}) in {100 * loose[hi]['crystal_fraction']:.0f} % of runs at μ = {hi:g}"
                 + (f", its φ = {cphi:.3f} ({summary['phi_convention']})" if cphi is not None else "") + " | |")
    L.append(f"| lattice states | slightly more than 10^9 | {store.lattice.total:.4g} | exact count in /lattice |")
    L.append(f"| runs per μ | 2·10^4 | {', '.join(str(e.n_rows) for e in estimates)} | |")
    L.append(f"| φ where β_conf = 0 (supplement fit) | {P['phi_rlp_high_mu']} (quoted φ_rlp) | {ent.beta_zero(ent.PAPER):.4f} | "
             "the supplement's own parameters put the maximum of S at (αφ_rcp + βφ_rvlp)/(α+β) = 0.802 |")
    L.append("")
    L.append("### Notes\n")
    L.append("- Eq. (1) is second-order inclusion–exclusion. Its terms are Horvitz–Thompson estimators of "
             "T = Σc_s and P = Σc_s(c_s − 1)/2 (c_s: configurations ending in minimum s), so E[Eq. (1)] = "
             "Σc_s(3 − c_s)/2, negative whenever basins hold more than three configurations, even for a "
             "census; a sampled coincidence carries the pair weight 1/π_ij ≈ (N_k/m_k)², which makes it "
             "negative in the sample too (column *bins with Eq. (1) < 0*). The estimates used instead are "
             "defined in docs/analysis.md.")
    L.append("- Ω̂ (design-aware) assumes that all minima of a bin have equally large basins of lattice "
             "configurations (the paper's uniform-sampling ansatz) and weights every run by the design "
             "(strata of unequal sampling fractions); with unequal basins it estimates the Hill number "
             "D/(1 + CV²), below the true count D. summary.json's `heterogeneity_corrected` multiplies by "
             "(1 + CV²) with CV calibrated on exact censuses (band in `cv_band`). Bins where no state was "
             "hit twice only bound Ω from below (triangles in Fig. 1a).")
    A = summary.get("abundant_hits")
    L.append(f"- Default estimate of this report: `{summary['design_estimator']}`. " + (
        "No abundance split (the unsplit equal-basin estimate)." if A is None else
        f"Abundance split at A = {A} hits: the states of a bin hit by ≥ {A} runs are counted (one each, "
        "no variance) and taken out; the equal-basin estimate is applied to the remaining, rare states "
        "only, so a few huge basins (ordered structures) no longer set the basin size of the many "
        f"small ones (column *abundant* above; `rvlp-analyze report --abundant-hits none` gives the "
        "unsplit estimate).") + " docs/analysis.md, Estimator 0.")
    L.append("- The zeros φ_rvlp and φ_rcp of the fitted form are extrapolations where log Ω → 0 (one state "
             "per bin), sensitive to the bin width and to the few runs of the edge bins.")
    L.append("- Our DEM is a re-implementation (Silbert et al. 2001 contact model; parameters in /dem); "
             "the paper does not give its stiffness, damping or rest criterion.")
    L.append("")
    L.append("## Figures\n")
    for k, v in summary["figures"].items():
        L.append(f"- {k}: ![{k}]({v})")
    L.append("")
    L.append("Estimators, formulas and their validation: docs/analysis.md.\n")
    return "\n".join(L)
