"""The granular entropy S(phi) = log Omega(phi): models, the supplement's fit, phi_rlp.

Two interchangeable entropy models (both give log Omega, its support and exact-enough integrals):
* `PowerLawEntropy`: S = A (phi - phi_rvlp)^alpha (phi_rcp - phi)^beta on (phi_rvlp, phi_rcp), the
  supplement's form; PAPER = A 7, phi_rvlp 0.675, phi_rcp 0.87, alpha 0.28, beta 0.15.
* `TabulatedEntropy`: a measured S on bin centres, linear between nodes (empty bins are bridged),
  Omega = 0 outside the first and last node; its integrals of exp(S) are exact piecewise.

Integrals of Omega (for Eq. 2) are done in log space: exp(S - S_max), then the constant is added
back in logs. The power law has infinite derivatives at phi_rvlp and phi_rcp (alpha, beta < 1):
its integrals use tanh-sinh (double-exponential) quadrature, whose nodes cluster doubly
exponentially at the endpoints and whose distances to the endpoints are computed without
cancellation; validated against a Beta-function series and against adaptive QUADPACK.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq, curve_fit

from .errors import AnalysisError


# ----------------------------------------------------------------------------------- quadrature
def _tanh_sinh_rule(level=7, t_max=3.6):
    h = 2.0 ** -level * 4.0
    t = np.arange(-t_max, t_max + 0.5 * h, h)
    s = 0.5 * np.pi * np.sinh(t)
    # distances of the node to the left / right end of [0, 1], computed without cancellation
    left = 1.0 / (np.exp(-2.0 * s) + 1.0)
    right = 1.0 / (np.exp(2.0 * s) + 1.0)
    w = h * 0.5 * np.pi * np.cosh(t) / np.cosh(s) ** 2 * 0.5
    keep = (left > 0) & (right > 0) & (w > 0)
    return left[keep], right[keep], w[keep]


_RULE = _tanh_sinh_rule()


# -------------------------------------------------------------------------------- models
@dataclass(frozen=True)
class PowerLawEntropy:
    A: float = 7.0
    phi_rvlp: float = 0.675
    phi_rcp: float = 0.87
    alpha: float = 0.28
    beta: float = 0.15
    n: int = 20               # disks (for the equation of state)
    width: float = 4.0        # box width in D

    def __post_init__(self):
        for name in ("A", "alpha", "beta"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise AnalysisError(f"entropy model: {name} must be positive, got {v}")
        if not (0 < self.phi_rvlp < self.phi_rcp < 1):
            raise AnalysisError(f"entropy model: need 0 < phi_rvlp < phi_rcp < 1, got "
                                f"{self.phi_rvlp}, {self.phi_rcp}")

    @property
    def support(self):
        return self.phi_rvlp, self.phi_rcp

    def S(self, phi):
        phi = np.asarray(phi, float)
        a, b = self.support
        inside = (phi > a) & (phi < b)
        da = np.where(inside, phi - a, 1.0)
        db = np.where(inside, b - phi, 1.0)
        return np.where(inside, self.A * da ** self.alpha * db ** self.beta, -np.inf)

    def dS(self, phi):
        phi = np.asarray(phi, float)
        a, b = self.support
        da, db = phi - a, b - phi
        return self.A * (self.alpha * da ** (self.alpha - 1) * db ** self.beta
                         - self.beta * da ** self.alpha * db ** (self.beta - 1))

    @property
    def phi_max(self):
        """argmax S: alpha/(phi-a) = beta/(b-phi)."""
        a, b = self.support
        return (self.alpha * b + self.beta * a) / (self.alpha + self.beta)

    @property
    def s_max(self):
        return float(self.S(self.phi_max))

    def log_integrals(self, lo):
        """For each lower limit lo: log Z, <phi> with Z = int_{max(lo,a)}^{b} Omega dphi."""
        lo = np.atleast_1d(np.asarray(lo, float))
        a, b = self.support
        start = np.clip(lo, a, b)
        length = b - start                                   # (L,)
        left, right, w = _RULE
        da = (start - a)[:, None] + length[:, None] * left[None, :]   # phi - a, no cancellation
        db = length[:, None] * right[None, :]                         # b - phi
        phi = start[:, None] + length[:, None] * left[None, :]
        s = self.A * da ** self.alpha * db ** self.beta
        smax = self.s_max
        e = np.exp(s - smax)
        z = (e * w).sum(axis=1) * length
        m1 = (e * phi * w).sum(axis=1) * length
        with np.errstate(divide="ignore", invalid="ignore"):
            logz = np.where(z > 0, np.log(np.where(z > 0, z, 1.0)) + smax, -np.inf)
            mean = np.where(z > 0, m1 / np.where(z > 0, z, 1.0), np.nan)
        return logz, mean

    def params(self):
        return dict(A=self.A, phi_rvlp=self.phi_rvlp, phi_rcp=self.phi_rcp, alpha=self.alpha,
                    beta=self.beta)


PAPER = PowerLawEntropy()


@dataclass(frozen=True)
class TabulatedEntropy:
    phi: np.ndarray            # increasing nodes
    s: np.ndarray              # S at the nodes (finite)
    n: int = 20
    width: float = 4.0

    def __post_init__(self):
        phi = np.asarray(self.phi, float)
        s = np.asarray(self.s, float)
        good = np.isfinite(phi) & np.isfinite(s)
        phi, s = phi[good], s[good]
        if len(phi) < 2:
            raise AnalysisError("measured entropy has fewer than two finite bins")
        if np.any(np.diff(phi) <= 0):
            raise AnalysisError("measured entropy: phi nodes must increase")
        object.__setattr__(self, "phi", phi)
        object.__setattr__(self, "s", s)

    @property
    def support(self):
        return float(self.phi[0]), float(self.phi[-1])

    def S(self, phi):
        phi = np.asarray(phi, float)
        inside = (phi >= self.phi[0]) & (phi <= self.phi[-1])
        return np.where(inside, np.interp(phi, self.phi, self.s), -np.inf)

    @property
    def phi_max(self):
        return float(self.phi[np.argmax(self.s)])

    def dS(self, phi):
        """Derivative of the piecewise-linear S (slope of the segment; central at the nodes)."""
        phi = np.asarray(phi, float)
        g = np.gradient(self.s, self.phi)
        return np.interp(phi, self.phi, g)

    @property
    def s_max(self):
        return float(self.s.max())

    def _segments(self, u, v, s_u, k):
        """int_u^v exp(s_u + k (phi-u) - smax) dphi and the first moment, exact."""
        L = v - u
        x = k * L
        small = np.abs(x) < 1e-6
        xs = np.where(small, 1.0, x)
        ks = np.where(small, 1.0, k)
        e0 = np.exp(s_u - self.s_max)
        i0 = np.where(small, L * (1 + x / 2 + x * x / 6), np.expm1(xs) / ks)
        # int_0^L t e^{k t} dt
        i1 = np.where(small, L * L * (0.5 + x / 3 + x * x / 8),
                      (np.exp(xs) * (xs - 1) + 1) / (ks * ks))
        return e0 * i0, e0 * (u * i0 + i1)

    def log_integrals(self, lo):
        lo = np.atleast_1d(np.asarray(lo, float))
        p, s = self.phi, self.s
        k = np.diff(s) / np.diff(p)
        logz = np.empty(len(lo))
        mean = np.empty(len(lo))
        for t, x in enumerate(lo):
            x = min(max(x, p[0]), p[-1])
            j = int(np.clip(np.searchsorted(p, x, side="right") - 1, 0, len(p) - 2))
            u = np.concatenate([[x], p[j + 1:-1]])
            v = p[j + 1:]
            su = np.interp(u, p, s)
            z, m1 = self._segments(u, v, su, k[j:])
            zt, mt = z.sum(), m1.sum()
            if zt > 0:
                logz[t] = math.log(zt) + self.s_max
                mean[t] = mt / zt
            else:
                logz[t], mean[t] = -np.inf, np.nan
        return logz, mean


# ----------------------------------------------------------------------------------- fitting
@dataclass
class EntropyFit:
    model: PowerLawEntropy
    errors: dict               # standard errors of A, phi_rvlp, phi_rcp, alpha, beta
    chi2_red: float
    n_bins: int
    phi_rlp: float             # argmax of the fitted S
    phi_rlp_ci: tuple          # 95 % bootstrap percentile interval (or delta method)
    phi_rlp_raw: float         # argmax of the measured S (parabola through the top bins)
    ok: bool = True
    message: str = ""
    estimator: str = "design"      # which Omega estimate was fitted (a key of ESTIMATORS)
    phi_peak: float = float("nan")          # max of the measured S: vertex of a local parabola
    phi_peak_ci: tuple = (float("nan"), float("nan"))   # 95 % bootstrap interval

    def as_dict(self):
        p = self.model.params()
        return {k: {"value": p[k], "error": self.errors.get(k, float("nan"))} for k in p} | {
            "chi2_red": self.chi2_red, "n_bins": self.n_bins, "estimator": self.estimator,
            "phi_peak": self.phi_peak, "phi_peak_ci": list(self.phi_peak_ci),
            "at_bound": list(self.errors.get("at_bound", []))}


def _model(phi, A, a, b, alpha, beta):
    return A * np.clip(phi - a, 1e-300, None) ** alpha * np.clip(b - phi, 1e-300, None) ** beta


def fit_power_law(phi, s, s_err, *, p0=None, n=20, width=4.0, rel_floor=0.02):
    """Weighted least-squares fit of S = A (phi-a)^alpha (b-phi)^beta; returns (model, errors, chi2_red)."""
    phi, s, s_err = (np.asarray(v, float) for v in (phi, s, s_err))
    good = np.isfinite(phi) & np.isfinite(s) & np.isfinite(s_err) & (s > 0)
    phi, s, s_err = phi[good], s[good], s_err[good]
    if len(phi) < 6:
        raise AnalysisError(f"entropy fit needs at least 6 bins with Omega > 1, got {len(phi)}")
    # floor on the errors: bins whose bootstrap spread is tiny (e.g. one huge-weight run) do not dominate
    sig = np.maximum(s_err, rel_floor * s.max()) if rel_floor > 0 else s_err
    lo_a, hi_b = phi.min(), phi.max()
    span = hi_b - lo_a
    if p0 is None:
        p0 = [s.max() / (0.5 * span) ** 0.4, lo_a - 0.05 * span, hi_b + 0.05 * span, 0.3, 0.2]
    lower = [1e-6, max(0.01, lo_a - 3 * span), hi_b + 1e-6, 0.01, 0.01]
    upper = [1e6, lo_a - 1e-6, min(0.999, hi_b + 3 * span), 5.0, 5.0]
    p0 = np.clip(p0, np.array(lower) + 1e-9, np.array(upper) - 1e-9)
    try:
        popt, pcov = curve_fit(_model, phi, s, p0=p0, sigma=sig, absolute_sigma=True,
                               bounds=(lower, upper), maxfev=20000)
    except (RuntimeError, ValueError) as exc:
        raise AnalysisError(f"entropy fit did not converge: {exc}") from None
    resid = (s - _model(phi, *popt)) / sig
    dof = max(len(phi) - 5, 1)
    chi2 = float(resid @ resid / dof)
    err = np.sqrt(np.clip(np.diag(pcov), 0, None)) if np.all(np.isfinite(pcov)) else np.full(5, np.nan)
    names = ["A", "phi_rvlp", "phi_rcp", "alpha", "beta"]
    model = PowerLawEntropy(*popt, n=n, width=width)
    at_bound = [nm for nm, v, lo, hi in zip(names, popt, lower, upper)
                if abs(v - lo) < 1e-6 * max(1, abs(lo)) or abs(v - hi) < 1e-6 * max(1, abs(hi))]
    errors = dict(zip(names, map(float, err)))
    errors["at_bound"] = at_bound       # parameters pinned at a bound: their errors mean little
    return model, errors, chi2, len(phi)


def raw_argmax(phi, s):
    """phi of the largest measured S, refined by a parabola through it and its neighbours."""
    phi, s = np.asarray(phi, float), np.asarray(s, float)
    good = np.isfinite(s)
    phi, s = phi[good], s[good]
    j = int(np.argmax(s))
    if 0 < j < len(s) - 1:
        c = np.polyfit(phi[j - 1:j + 2] - phi[j], s[j - 1:j + 2], 2)
        if c[0] < 0:
            x = -c[1] / (2 * c[0])
            if abs(x) <= phi[j + 1] - phi[j]:
                return float(phi[j] + x)
    return float(phi[j])


ESTIMATORS = {
    "design": "design-aware equal-basin",
    "occupancy": "equal-basin likelihood (pooled)",
    "omega": "max(Eq. (1), Hill-2 bound)",
    "eq1": "Eq. (1)",
    "first": "first term T (upper bound)",
    "chao": "Chao-Lin",
}


def fit_entropy_auto(est, *, n=20, width=4.0) -> EntropyFit:
    """Fit the default estimate (`design`); if too few bins have a repeated state, fit `omega`
    (Eq. (1) / Hill-2 bound), then Chao-Lin, and say so in `message`."""
    errors = []
    for estimator in ("design", "omega", "chao"):
        try:
            fit = fit_entropy(est, n=n, width=width, estimator=estimator)
        except AnalysisError as exc:
            errors.append(f"{estimator}: {exc}")
            continue
        if errors:
            fit.message = f"fitted the {ESTIMATORS[estimator]} estimate ({'; '.join(errors)})"
        return fit
    raise AnalysisError("no estimate can be fitted (" + "; ".join(errors) + ")")


def top_bin_peak(phi, s, s_err, half_width=0.035):
    """The locator before issue 11 (kept to define the census truth and for comparison): vertex of
    a weighted parabola through the bins within `half_width` of the single largest S (at least 3
    bins); the bin centre if the parabola opens upwards or its vertex leaves the window. On a noisy
    S the largest bin is often the one with the fewest coincidences, so the window sits on noise."""
    phi, s, s_err = (np.asarray(v, float) for v in (phi, s, s_err))
    good = np.isfinite(s)
    if good.sum() < 1:
        return float("nan")
    j = int(np.nanargmax(np.where(good, s, -np.inf)))
    win = good & (np.abs(phi - phi[j]) <= half_width + 1e-12)
    if win.sum() < 3:
        return float(phi[j])
    w = 1.0 / np.where(np.isfinite(s_err[win]) & (s_err[win] > 0), s_err[win], np.nanmax(s_err[win]) if
                       np.isfinite(np.nanmax(s_err[win])) else 1.0)
    c = np.polyfit(phi[win] - phi[j], s[win], 2, w=w)
    if c[0] >= 0:
        return float(phi[j])
    x = -c[1] / (2 * c[0])
    return float(phi[j] + x) if abs(x) <= half_width else float(phi[j])


PEAK_Z = 1.5              # the window is centred on the bin of the largest S - 1.5 sigma_S
PEAK_HALF_WIDTH = 0.02    # the parabola uses the bins within +-0.02 of that centre (5 bins of 0.01)
PEAK_SIGMA_FLOOR = 0.05   # sigma_S below this is not believed (a bin's error from few coincidences)


def peak_location(phi, s, s_err, z=PEAK_Z, half_width=PEAK_HALF_WIDTH, floor=PEAK_SIGMA_FLOOR):
    """phi of the maximum of a measured S, every bin weighted by its error sigma_S (floored at
    `floor`; bins without an error are not used): the window is centred on the bin with the largest
    lower confidence bound S - z sigma_S (not on the largest S, which on a noisy S is often a bin
    with few coincidences and a huge error bar), and the maximum is the vertex of the parabola
    fitted to the bins within `half_width` of it with weights 1/sigma_S^2, clipped to the window;
    the centre itself if fewer than 3 bins or the parabola opens upwards. z, half_width chosen on
    the census validation (docs/analysis.md); nan without a usable bin."""
    phi, s, s_err = (np.asarray(v, float) for v in (phi, s, s_err))
    good = np.isfinite(phi) & np.isfinite(s) & np.isfinite(s_err)
    if not good.any():
        return float("nan")
    sig = np.maximum(np.where(good, s_err, np.inf), floor)
    j = int(np.argmax(np.where(good, s - z * sig, -np.inf)))
    win = good & (np.abs(phi - phi[j]) <= half_width + 1e-12)
    if win.sum() < 3:
        return float(phi[j])
    c = np.polyfit(phi[win] - phi[j], s[win], 2, w=1.0 / sig[win])    # polyfit's w multiplies residuals
    if c[0] >= 0:
        return float(phi[j])
    return float(phi[j] + np.clip(-c[1] / (2 * c[0]), -half_width, half_width))


def _log_positive(x):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(x > 0, np.log(np.where(x > 0, x, 1.0)), np.nan)


def estimate_series(est, estimator="design"):
    """(S per bin, sigma_S per bin, bootstrap replicates of Omega or None, bins excluded) of one
    estimator of an omega.OmegaEstimate; S = log Omega (nan where Omega <= 0)."""
    phi = est.centers
    bad = np.zeros(len(phi), bool)
    if estimator == "omega":
        val, err, boot = est.omega, est.omega_err, est.boot_omega
    elif estimator == "eq1":
        val, err, boot = est.eq1, est.eq1_err, est.boot_eq1
        # bins where the pair term is at least half the first term: inclusion-exclusion has broken
        # down (higher orders not small), so they are not fitted
        bad = (est.first > 0) & (est.pair >= 0.5 * est.first)
    elif estimator == "first":
        val, err, boot = est.first, est.first_err, None
    elif estimator == "chao":
        val, err, boot = est.chao, est.chao_err, None
    elif estimator == "design":
        # bins without a repeated state (D^ = inf: only bounded from below) are not fitted
        val = np.where(np.isfinite(est.design), est.design, 0.0)
        err = np.where(np.isfinite(est.design_err), est.design_err, np.nan)
        boot = np.where(np.isfinite(est.boot_design), est.boot_design, 0.0)
    elif estimator == "occupancy":
        # per-bin maximum likelihood; bins without a coincidence (D^ = inf: only bounded from
        # below) are not fitted
        val = np.where(np.isfinite(est.occ), est.occ, 0.0)
        err = np.where(np.isfinite(est.occ_err), est.occ_err, np.nan)
        boot = None if est.boot_occ is None else np.where(np.isfinite(est.boot_occ), est.boot_occ, 0.0)
    else:
        raise AnalysisError(f"unknown estimator {estimator!r} (use {', '.join(map(repr, ESTIMATORS))})")
    s = np.where(bad, np.nan, _log_positive(val))
    with np.errstate(divide="ignore", invalid="ignore"):
        e = np.where(val > 0, err / np.where(val > 0, val, 1.0), np.nan)
    return s, e, boot, bad


def peak_interval(phi, s, s_err, boot=None, bad=None, locator=None):
    """(phi of the maximum of S, its 95 % percentile interval over the bootstrap replicates `boot`
    of Omega (B, bins), each located the same way, bandwidth re-chosen, with the per-bin sigma_S of
    the estimate; (nan, nan) with fewer than 20 replicates located). `locator` defaults to
    `peak_location`; `bad` bins are left out of every replicate."""
    locator = peak_location if locator is None else locator
    peak = locator(phi, s, s_err)
    peaks = []
    for ob in ([] if boot is None else boot):
        with np.errstate(divide="ignore", invalid="ignore"):
            sb = np.where(ob > 0, np.log(np.where(ob > 0, ob, 1.0)), np.nan)
        if bad is not None:
            sb = np.where(bad, np.nan, sb)
        peaks.append(locator(phi, sb, s_err))
    peaks = np.asarray(peaks, float)
    peaks = peaks[np.isfinite(peaks)]
    ci = (float(np.percentile(peaks, 2.5)), float(np.percentile(peaks, 97.5))) if len(peaks) >= 20 \
        else (float("nan"), float("nan"))
    return peak, ci


def fit_entropy(est, *, n=20, width=4.0, n_boot_fit=100, estimator="design") -> EntropyFit:
    """Fit S = log Omega of one estimator of `est` (omega.OmegaEstimate); phi_rlp CI from refits
    of its bootstrap replicates, or by the delta method where the estimator has none (first, chao:
    analytic per-bin errors)."""
    phi = est.centers
    s, e, boot, bad = estimate_series(est, estimator)
    if boot is None:
        n_boot_fit = 0
    model, err, chi2, nb = fit_power_law(phi, s, e, n=n, width=width)
    p0 = [model.A, model.phi_rvlp, model.phi_rcp, model.alpha, model.beta]
    reps = []
    for b in range(min(n_boot_fit, len(boot) if boot is not None else 0)):
        ob = boot[b]
        with np.errstate(divide="ignore", invalid="ignore"):
            sb = np.where((ob > 0) & ~bad, np.log(np.where(ob > 0, ob, 1.0)), np.nan)
        try:
            mb, *_ = fit_power_law(phi, sb, e, p0=p0, n=n, width=width)
            reps.append(mb.phi_max)
        except AnalysisError:
            continue
    if len(reps) >= 20:
        ci = (float(np.percentile(reps, 2.5)), float(np.percentile(reps, 97.5)))
    else:   # delta method on phi_max = (alpha b + beta a)/(alpha + beta), errors uncorrelated
        a, b_, al, be = model.phi_rvlp, model.phi_rcp, model.alpha, model.beta
        grads = {"phi_rvlp": be / (al + be), "phi_rcp": al / (al + be),
                 "alpha": be * (b_ - a) / (al + be) ** 2, "beta": -al * (b_ - a) / (al + be) ** 2}
        sd = math.sqrt(sum((g * err[k]) ** 2 for k, g in grads.items() if np.isfinite(err[k])))
        if not np.isfinite(sd):
            sd = float("nan")
        ci = (model.phi_max - 1.96 * sd, model.phi_max + 1.96 * sd)
    peak, peak_ci = peak_interval(phi, s, e, boot, bad)
    return EntropyFit(model, err, chi2, nb, float(model.phi_max), ci, raw_argmax(phi, s),
                      estimator=estimator, phi_peak=peak, phi_peak_ci=peak_ci)


def dphi_dE(phi, n=20, width=4.0, convention="paper"):
    """dphi/dE in 1/(m g D).

    convention "paper": -16 phi^2 / (N^2 pi m g D), the supplement's final expression (the issue's
    prescription; it fixes the scale of Fig. 3d). convention "derived": -2 l_x phi^2 / (N^2 v m g),
    the supplement's own intermediate expression with E = N m g h / 2, phi = N v / (l_x h),
    v = pi D^2/4, which for l_x = 4 D is -32 phi^2 / (N^2 pi m g D): the final expression has
    lost a factor 2. The factor only rescales beta_conf; the phi where beta_conf = 0 is the same."""
    phi = np.asarray(phi, float)
    if convention == "paper":
        return -16.0 * phi ** 2 / (n ** 2 * np.pi) * (width / 4.0)
    if convention == "derived":
        return -2.0 * width * phi ** 2 / (n ** 2 * (np.pi / 4.0))
    raise AnalysisError(f"unknown dphi/dE convention {convention!r} (use 'paper' or 'derived')")


def beta_conf(model, phi, convention="paper"):
    """beta_conf(phi) = dS/dphi * dphi/dE, in 1/(m g D)."""
    return model.dS(phi) * dphi_dE(phi, model.n, model.width, convention)


def beta_zero(model):
    """phi where beta_conf = 0 (= argmax S), by root finding on dS/dphi (a measured S: its argmax)."""
    if isinstance(model, TabulatedEntropy):
        return model.phi_max
    a, b = model.support
    eps = 1e-12 * (b - a)
    return brentq(lambda x: float(model.dS(x)), a + eps, b - eps, xtol=1e-14)
