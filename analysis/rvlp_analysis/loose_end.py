"""phi_rvlp measured: where S_mu(phi) = log Omega reaches zero on the loose flank (issue 13).

S = 0 means one state per phi bin of the stated width. The zero is found from the RESOLVED bins
only (the design estimate has a two-sided interval: some state of the bin was hit twice), below the
maximum of S (phi_rlp), by a smooth flank model chosen by the evidence:

* candidates: S linear or quadratic in phi, each with an intrinsic bin-to-bin scatter tau >= 0
  fitted by maximum likelihood beside the statistical errors sigma_S (floored like the peak
  locator's): residuals ~ N(0, sigma_S^2 + tau^2). tau = 0 when the bins scatter no more than
  their errors; tau > 0 carries structure a smooth flank does not follow into the interval instead
  of declaring the fit "good". The linear flank is used unless the quadratic improves -2 log L
  significantly (nested likelihood-ratio test, 1 dof, p < 0.05); a model needs degree + 3 bins
  (4 linear, 5 quadratic). AICc is reported beside.
* the zero: going down from the loosest flank bin, the first phi where the model reaches 0 (searched
  down to ZERO_SEARCH below it; none: "S does not reach zero").
* the 95 % interval: percentiles of the zero over the report's bootstrap replicates of Omega
  (`est.boot_design`), each with an independent N(0, tau^2) per bin added, model re-selected and
  refitted. If more than 2.5 % of the replicates never reach zero, the loose end of the interval
  is open and phi_rvlp is null.

Set beside it (never hidden): the loosest settled minimum; the unresolved bins looser than the
loosest resolved one with the lower bounds on S they give (log of the states seen: certain; log
of the equal-basin one-sided 95 % limit `occ_lo95`); whether the model falls below those bounds;
the power-law fit's phi_rvlp only if that fit is acceptable; the paper's 0.675.
An extrapolated zero ABOVE the bin of the loosest minimum (S is defined per bin) contradicts S >= 0
wherever a minimum was found: if the whole 95 % interval lies above that bin (significant),
phi_rvlp is null with the contradiction as the reason (the extrapolated value stays in
`zero_extrapolated` for diagnosis); if only the point does, it is quoted with the tension noted.
A zero more than MAX_EXTRAPOLATION (0.02) below the bin of the loosest minimum is an extrapolation
over bins without a single run: null, status `extrapolated` (the value stays in `zero_extrapolated`).
The other flank model's zero is the `systematic` offset (the model choice), beside the
statistical interval.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import entropy as ent

PAPER_PHI_RVLP = 0.675
SIGMA_FLOOR = ent.PEAK_SIGMA_FLOOR   # sigma_S below this is not believed (same as the peak locator)
ZERO_SEARCH = 0.3                    # the zero is looked for at most this far below the loosest flank bin
WIDTH_TARGET = 0.02                  # issue 13 acceptance: 95 % interval <= 0.02 wide at mu >= 1
MODELS = {"linear": 1, "quadratic": 2}
LRT_P = 0.05                         # the quadratic is used if it beats the linear flank at this level
MAX_EXTRAPOLATION = 0.02             # a zero further than this below the loosest minimum's bin is not measured
MAX_OPEN = 0.025                     # replicates allowed without a zero (else the interval is open)


@dataclass
class FlankFit:
    """One flank model fitted: S = polyval(coef, phi - x0), scatter tau, -2 log L, AICc."""
    model: str
    coef: np.ndarray
    x0: float
    tau: float
    m2logl: float
    aicc: float
    chi2: float          # sum of squared residuals / sigma_S^2 (without tau)
    dof: int
    zero: float = float("nan")    # its zero on the loose side (flank_zero)

    def S(self, phi):
        return np.polyval(self.coef, np.asarray(phi, float) - self.x0)

    def as_dict(self):
        from scipy.stats import chi2
        return {"coef": [float(c) for c in self.coef], "x0": self.x0, "tau": self.tau,
                "aicc": self.aicc, "chi2": self.chi2, "dof": self.dof,
                "zero": self.zero if math.isfinite(self.zero) else None,
                "p_without_tau": float(chi2.sf(self.chi2, self.dof)) if self.dof > 0 else None}


def _wls(x, s, var, deg):
    w = 1.0 / np.sqrt(var)
    a = np.vander(x, deg + 1) * w[:, None]
    coef = np.linalg.lstsq(a, s * w, rcond=None)[0]
    r = s - np.vander(x, deg + 1) @ coef
    return coef, float(np.sum(r * r / var) + np.sum(np.log(var)))


def fit_flank(phi, s, sig, model) -> FlankFit | None:
    """Maximum-likelihood fit of one flank model with intrinsic scatter (None: too few bins)."""
    from scipy.optimize import minimize_scalar
    deg = MODELS[model]
    n, k = len(phi), MODELS[model] + 2
    if n < deg + 3:          # the coefficients and tau, with at least one residual degree of freedom
        return None
    x0 = float(np.mean(phi))
    x = np.asarray(phi, float) - x0
    var0 = np.asarray(sig, float) ** 2
    best = (0.0, *_wls(x, s, var0, deg))
    opt = minimize_scalar(lambda lt: _wls(x, s, var0 + math.exp(2 * lt), deg)[1],
                          bounds=(math.log(1e-3), math.log(20.0)), method="bounded")
    tau = math.exp(opt.x)
    coef, m2 = _wls(x, s, var0 + tau * tau, deg)
    if m2 < best[2]:
        best = (tau, coef, m2)
    tau, coef, m2 = best
    r = s - np.vander(x, deg + 1) @ coef
    aicc = m2 + 2 * k + 2 * k * (k + 1) / (n - k - 1) if n > k + 1 else float("nan")
    return FlankFit(model, coef, x0, float(tau), float(m2), float(aicc), float(np.sum(r * r / var0)), n - deg - 1)


def choose(fits: dict) -> FlankFit | None:
    """The linear flank unless the quadratic improves the likelihood significantly (nested
    likelihood-ratio test, 1 dof, p < LRT_P); None without a fitted model."""
    from scipy.stats import chi2
    lin, quad = fits.get("linear"), fits.get("quadratic")
    if lin is None or quad is None:
        return lin or quad
    return quad if chi2.sf(max(lin.m2logl - quad.m2logl, 0.0), 1) < LRT_P else lin


def select_flank(phi, s, sig) -> FlankFit | None:
    return choose({m: f for m in MODELS if (f := fit_flank(phi, s, sig, m)) is not None})


def flank_zero(fit: FlankFit, phi_low, phi_high):
    """The first phi where the model reaches 0 going down from phi_high (the top of the flank) to
    phi_low - ZERO_SEARCH; nan if it never does (or is <= 0 already at the top)."""
    from scipy.optimize import brentq
    if not fit.S(phi_high) > 0:
        return float("nan")
    grid = np.linspace(phi_high, max(phi_low - ZERO_SEARCH, 1e-3), 2001)
    val = fit.S(grid)
    below = np.nonzero(val <= 0)[0]
    if len(below) == 0:
        return float("nan")
    j = int(below[0])
    if val[j] == 0:
        return float(grid[j])
    return float(brentq(lambda t: float(fit.S(t)), grid[j], grid[j - 1], xtol=1e-10))


@dataclass
class LooseEnd:
    mu: float
    phi_rvlp: float | None
    ci: list | None
    reason: str | None
    status: str                  # measured | contradiction | no_zero | open_interval | too_few_bins | no_peak
    model: str | None = None
    fit: FlankFit | None = None
    candidates: dict = field(default_factory=dict)
    flank_phi: list = field(default_factory=list)
    zero_extrapolated: float | None = None
    zero_ci: list | None = None             # the bootstrap interval of the zero, also when not quoted
    systematic: list | None = None          # [lo, hi] offsets: the other flank model's zero
    systematic_reason: str | None = None
    loosest_minimum: float | None = None
    loosest_resolved: float | None = None
    unresolved: list = field(default_factory=list)
    resolved_lower: dict | None = None      # lower bounds on S in the loosest resolved bin
    boot_no_zero: float | None = None
    n_boot: int = 0
    bin_width: float = 0.01

    @property
    def ci_width(self):
        return None if self.ci is None else float(self.ci[1] - self.ci[0])

    def as_dict(self, power_law=None):
        d = {"phi_rvlp": self.phi_rvlp, "ci": self.ci, "ci_width": self.ci_width,
             "reason": self.reason, "status": self.status, "model": self.model,
             "tau": None if self.fit is None else self.fit.tau,
             "candidates": {k: v.as_dict() for k, v in self.candidates.items()},
             "systematic": self.systematic, "systematic_reason": self.systematic_reason,
             "flank_bins": self.flank_phi, "zero_extrapolated": self.zero_extrapolated,
             "zero_extrapolated_ci": self.zero_ci,
             "loosest_minimum": self.loosest_minimum, "loosest_resolved_bin": self.loosest_resolved,
             "unresolved_loose_bins": self.unresolved,
             "loosest_resolved_lower": self.resolved_lower,
             "loose_end_bounds": _loosest_bounds(self),
             "boot_without_zero": self.boot_no_zero, "bootstrap": self.n_boot,
             "bin_width": self.bin_width, "within_width_target": (None if self.ci_width is None else
                                                                 bool(self.ci_width <= WIDTH_TARGET)),
             "paper": PAPER_PHI_RVLP}
        if power_law is not None:
            d["power_law"] = power_law
        return d


def _lower_bounds(est, fit, j):
    """Lower bounds on S in bin j (unresolved) and the model there."""
    seen = int(est.n_obs[j])
    lo95 = float(est.occ_lo95[j]) if est.occ_lo95 is not None else float(seen)
    s_seen = math.log(seen) if seen > 0 else None
    s95 = math.log(max(lo95, seen)) if seen > 0 else None
    row = {"phi": float(est.centers[j]), "n_runs": int(est.n_runs[j]), "states_seen": seen,
           "s_lower": s_seen, "s_lower95": s95}
    if fit is not None:
        sm = float(fit.S(est.centers[j]))
        row["s_model"] = sm
        row["model_below_bound"] = bool(s_seen is not None and sm < s_seen)
        row["model_below_bound95"] = bool(s95 is not None and sm < s95)
    return row


def measure_phi_rvlp(est, phi_peak, loosest_minimum, *, seed=0) -> LooseEnd:
    """phi_rvlp of one omega.OmegaEstimate (design estimate) given the located maximum of S and
    the loosest settled minimum (see the module docstring)."""
    phi = est.centers
    width = float(np.median(np.diff(est.edges)))
    lm = None if loosest_minimum is None or not math.isfinite(loosest_minimum) else float(loosest_minimum)
    out = LooseEnd(mu=float(est.mu), phi_rvlp=None, ci=None, reason=None, status="no_peak",
                   loosest_minimum=lm, bin_width=width)
    if phi_peak is None or not math.isfinite(phi_peak):
        out.reason = "no maximum of S located: no loose flank"
        return out
    s, sig, boot, _ = ent.estimate_series(est, "design")
    resolved = (np.isfinite(est.design) & np.isfinite(est.design_hi95) & (est.design > 0)
                & (est.n_runs > 0) & np.isfinite(s) & np.isfinite(sig))
    flank = np.nonzero(resolved & (phi < phi_peak))[0]
    looser_than = phi[flank[0]] if len(flank) else phi_peak       # the unresolved bins below the flank
    occupied_loose = [j for j in np.nonzero(est.n_runs > 0)[0] if not resolved[j] and phi[j] < looser_than]
    out.flank_phi = [float(phi[j]) for j in flank]
    if len(flank):
        out.loosest_resolved = float(phi[flank[0]])
    sg = np.maximum(sig, SIGMA_FLOOR)
    cands = {m: fit_flank(phi[flank], s[flank], sg[flank], m) for m in MODELS}
    out.candidates = {m: f for m, f in cands.items() if f is not None}
    fit = choose(out.candidates)
    out.unresolved = [_lower_bounds(est, fit, j) for j in occupied_loose]
    if resolved.any():      # the loosest resolved bin (on the flank, or the peak bin itself)
        j = int(np.flatnonzero(resolved)[0])
        lo = float(est.design_lo95[j])
        out.resolved_lower = {"phi": float(phi[j]), "resolved": True, "s": float(s[j]),
                              "s_lower": math.log(max(int(est.n_obs[j]), 1)),
                              "s_lower95": math.log(max(lo, 1.0))}
    if fit is None:
        out.status = "too_few_bins"
        out.reason = (f"{len(flank)} resolved bins below the maximum of S (a linear flank needs 4, "
                      f"a quadratic 5): " + _not_reached(out))
        return out
    out.model, out.fit = fit.model, fit
    lo_bin, hi_bin = float(phi[flank[0]]), float(phi[flank[-1]])
    for f in out.candidates.values():
        f.zero = flank_zero(f, lo_bin, hi_bin)
    z = fit.zero
    out.zero_extrapolated = None if not math.isfinite(z) else z
    # bootstrap: the report's replicates of Omega, plus the fitted scatter, model re-selected
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(7, int(round(est.mu * 1e6)))))
    zs = []
    for ob in ([] if boot is None else boot):
        with np.errstate(divide="ignore", invalid="ignore"):
            sb = np.log(np.where(ob[flank] > 0, ob[flank], np.nan))
        ok = np.isfinite(sb)
        sb = sb + fit.tau * rng.standard_normal(len(sb))
        fb = select_flank(phi[flank][ok], sb[ok], sg[flank][ok])
        zs.append(float("nan") if fb is None else flank_zero(fb, lo_bin, hi_bin))
    zs = np.asarray(zs, float)
    out.n_boot = len(zs)
    out.boot_no_zero = float(np.mean(~np.isfinite(zs))) if len(zs) else None
    scatter = (f"{fit.model} flank over {len(flank)} resolved bins {lo_bin:.3f}-{hi_bin:.3f}"
               + (f", bin-to-bin scatter tau = {fit.tau:.2f} in S beyond the statistical errors" if fit.tau > 0 else ""))
    if not math.isfinite(z):
        out.status = "no_zero"
        out.reason = f"the {scatter} does not fall to zero: " + _not_reached(out)
        return out
    if len(zs) < 20:
        out.status = "open_interval"
        out.reason = f"fewer than 20 bootstrap replicates: no interval for the zero at {z:.3f} ({scatter})"
        return out
    if out.boot_no_zero > MAX_OPEN:
        out.status = "open_interval"
        out.reason = (f"in {100 * out.boot_no_zero:.0f} % of the bootstrap replicates the {scatter} does not fall "
                      f"to zero (point fit: {z:.3f}; interval open at the loose end)")
        return out
    ci = [float(np.percentile(zs[np.isfinite(zs)], 2.5)), float(np.percentile(zs[np.isfinite(zs)], 97.5))]
    out.zero_ci = ci
    other = [f for f in out.candidates.values() if f is not fit]
    if not other:
        out.systematic_reason = "one flank model only (too few bins for the quadratic)"
    elif not math.isfinite(other[0].zero):
        out.systematic_reason = f"the {other[0].model} flank does not reach zero"
    else:
        d = other[0].zero - z
        out.systematic = [min(d, 0.0), max(d, 0.0)]
        out.systematic_reason = f"the {other[0].model} flank reaches zero at {other[0].zero:.3f}"
    # S is defined per bin: a zero inside the bin that holds the loosest minimum is consistent
    lm_top = None if lm is None else float(est.edges[min(np.searchsorted(est.edges, lm, side="right"), len(est.edges) - 1)])
    above = (f"the {scatter} reaches zero at {z:.3f} [{ci[0]:.3f}, {ci[1]:.3f}], above the bin of the "
             f"loosest minimum found ({lm:.3f}, bin top {lm_top:.3f})") if lm is not None and z > lm_top else None
    if above and ci[0] > lm_top:      # significant: the whole interval lies above it
        out.status = "contradiction"
        out.reason = f"contradiction: {above}, but S >= 0 wherever a minimum was found"
        return out
    # nor is a zero far below every minimum found: the bins in between hold no run at all, so the
    # flank is extrapolated over a range the data say nothing about (not a measurement)
    lm_bottom = None if lm_top is None else lm_top - width
    if lm_bottom is not None and z < lm_bottom - MAX_EXTRAPOLATION:
        out.status = "extrapolated"
        out.reason = (f"the {scatter} reaches zero at {z:.3f} [{ci[0]:.3f}, {ci[1]:.3f}], "
                      f"{lm_bottom - z:.3f} below the bin of the loosest minimum found ({lm:.3f}): an "
                      f"extrapolation over bins without a single run, not a measurement; " + _not_reached(out))
        return out
    below = [r for r in out.unresolved if r.get("model_below_bound")]
    out.status, out.phi_rvlp, out.ci = "measured", float(z), ci
    notes = ([f"tension (not significant): {above}"] if above else []) + (
        [f"the model falls below the states seen in unresolved bin(s) {', '.join('%.3f' % r['phi'] for r in below)}"]
        if below else [])
    out.reason = "; ".join(notes) or None
    return out


def _loosest_bounds(out: LooseEnd) -> str:
    """The lower bounds on S where the minima end: the largest over the unresolved loose bins
    (states seen; equal-basin 95 %) and the loosest resolved bin (its 95 % lower limit)."""
    lm = "" if out.loosest_minimum is None else f"loosest minimum {out.loosest_minimum:.3f}"
    rows = [r for r in out.unresolved if r["s_lower95"] is not None]
    if out.resolved_lower is not None:
        rows.append(out.resolved_lower)
    if not rows:
        return lm
    r = max(rows, key=lambda r: r["s_lower95"])
    kind = "equal-basin limit" if r.get("resolved") is None else "lower end of the design interval"
    return (f"S >= {r['s_lower']:.2f} (states seen) / >= {r['s_lower95']:.2f} (95 %, {kind}) in the bin at "
            f"{r['phi']:.3f}" + (f"; {lm}" if lm else ""))


def _not_reached(out: LooseEnd) -> str:
    return "S does not reach zero before the loosest minima: " + _loosest_bounds(out)


def _cell(x, nd=3):
    return "—" if x is None else f"{x:.{nd}f}"


def report_lines(summary) -> list:
    """The report.md section: one row per mu from summary.json's `loose_end`."""
    rows = summary.get("loose_end") or {}
    L = ["## φ_rvlp: where the measured S reaches zero on the loose flank\n",
         "S = 0 is one state per bin. From the resolved bins (two-sided interval of the design estimate) "
         "below the maximum of S, S linear or quadratic in φ (the quadratic only if a likelihood-ratio "
         "test prefers it, p < 0.05), with a fitted bin-to-bin scatter τ beside the statistical errors; "
         "zero: the first crossing below the flank; 95 % interval over the bootstrap replicates (τ "
         "included, model re-selected); systematic: the other model's zero. A zero above the bin of the "
         "loosest minimum found contradicts S ≥ 0 there. Lower bounds where the minima end: log of the "
         f"states seen (certain) / the 95 % limit. Paper: {PAPER_PHI_RVLP}; the power-law zero only if "
         "that fit is acceptable (docs/analysis.md).\n",
         "| μ | φ_rvlp | 95 % | width | flank (τ) | systematic | loosest minimum | S at the loose end | power law | note |",
         "|---|---|---|---|---|---|---|---|---|---|"]
    for key, r in rows.items():
        ci = "—" if r["ci"] is None else f"[{r['ci'][0]:.3f}, {r['ci'][1]:.3f}]"
        width = "—" if r["ci_width"] is None else f"{r['ci_width']:.3f}" + ("" if r["within_width_target"] else " (> 0.02)")
        flank = "—" if r["model"] is None else (f"{r['model']}, {len(r['flank_bins'])} bins "
                                                 f"{r['flank_bins'][0]:.3f}–{r['flank_bins'][-1]:.3f} (τ = {r['tau']:.2f})")
        sy = "—" if r["systematic"] is None else f"[{r['systematic'][0]:+.3f}, {r['systematic'][1]:+.3f}]"
        pl = r.get("power_law") or {}
        pls = _cell(pl.get("phi_rvlp")) if pl.get("phi_rvlp") is not None else f"— ({pl.get('reason', 'no fit')})"
        L.append(f"| {float(key):g} | {_cell(r['phi_rvlp'])} | {ci} | {width} | {flank} | {sy} | "
                 f"{_cell(r['loosest_minimum'])} | {r['loose_end_bounds'] or '—'} | {pls} | {r['reason'] or ''} |")
    L.append("")
    return L


def paper_row(r, mu) -> str:
    """The report's "Ours against the paper" row of the measured phi_rvlp at `mu`."""
    if r["phi_rvlp"] is not None:
        val = f"{r['phi_rvlp']:.3f} [{r['ci'][0]:.3f}, {r['ci'][1]:.3f}] (μ = {mu:g})"
    else:
        val = f"not determined at μ = {mu:g} ({r['status'].replace('_', ' ')}); {r['loose_end_bounds']}"
    return f"| φ_rvlp, zero of the measured S | {PAPER_PHI_RVLP} | {val} | table above |"
