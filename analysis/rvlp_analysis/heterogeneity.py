"""Unequal basins: the census-measured CV(phi) of the basin sizes and the correction it calibrates.

The design-aware estimate (omega.design_estimate) converges, at every coverage, to the Hill number
of order 2 of the basin sizes of a bin, (sum c)^2 / sum c^2 = D / (1 + CV^2), with CV the
coefficient of variation of the basin sizes over the bin's D states (population, ddof = 0). The
number of states is therefore D = Hill-2 x (1 + CV^2): exact, given CV. CV is not identified by a
campaign with ~1 hit per minimum, so it is calibrated on the exact censuses (N = 6, 8, ...; the
table `basin_cv.json` next to this module, written by benchmarks/census_validation.py --cv-json)
and carried as a systematic band: the central value and the range of the calibration.
"""
from __future__ import annotations

import json
import os

import numpy as np

CALIBRATION = os.path.join(os.path.dirname(__file__), "basin_cv.json")


def basin_cv(size, state_bin, nb):
    """CV (population) of the basin sizes of the states of every bin (0 for one state, nan if empty)."""
    size = np.asarray(size, float)
    n = np.bincount(state_bin, minlength=nb)[:nb].astype(float)
    s1 = np.bincount(state_bin, weights=size, minlength=nb)[:nb]
    s2 = np.bincount(state_bin, weights=size * size, minlength=nb)[:nb]
    with np.errstate(divide="ignore", invalid="ignore"):
        mean = s1 / n
        var = np.clip(s2 / n - mean * mean, 0, None)
        return np.where(n > 0, np.sqrt(var) / mean, np.nan)


def hill2(size, state_bin, nb):
    """(sum c)^2 / sum c^2 per bin: what the design-aware estimator converges to."""
    size = np.asarray(size, float)
    s1 = np.bincount(state_bin, weights=size, minlength=nb)[:nb]
    s2 = np.bincount(state_bin, weights=size * size, minlength=nb)[:nb]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(s2 > 0, s1 * s1 / s2, 0.0)


def pooled_cv(size, state_bin, nb, states, min_states=10):
    """sqrt of the state-weighted mean of CV^2 over the bins with >= min_states states."""
    cv = basin_cv(size, state_bin, nb)
    use = (np.asarray(states) >= min_states) & np.isfinite(cv)
    if not use.any():
        return float("nan")
    return float(np.sqrt(np.average(cv[use] ** 2, weights=np.asarray(states)[use])))


def update_table(path, key, entry):
    """Add (or replace) `key` of the json calibration table at `path` (created if missing)."""
    table = {}
    if os.path.exists(path):
        with open(path) as fh:
            table = json.load(fh)
    table[key] = entry
    with open(path, "w") as fh:
        json.dump(dict(sorted(table.items())), fh, indent=1)


def census_key(n, mu):
    return f"N={int(n)},mu={float(mu):g}"


def write_cv_table(path, n, mu, phi, states, cv):
    """Add (or replace) one census's CV(phi) in the json calibration table at `path`."""
    update_table(path, census_key(n, mu),
                 {"n": int(n), "mu": float(mu), "phi": [round(float(x), 6) for x in phi],
                  "states": [int(x) for x in states],
                  "cv": [None if not np.isfinite(x) else round(float(x), 4) for x in cv]})


def cv_band(path=CALIBRATION, min_states=10, tail=0.0):
    """(low, central, high) CV from the calibration table: over every census and every bin with
    >= min_states states, the tail, 50 % and 1 - tail points of CV weighted by states (default:
    the smallest, the median and the largest CV measured)."""
    with open(path) as fh:
        table = json.load(fh)
    cv, w = [], []
    for row in table.values():
        for c, d in zip(row["cv"], row["states"]):
            if c is not None and d >= min_states:
                cv.append(c)
                w.append(d)
    cv, w = np.asarray(cv), np.asarray(w, float)
    order = np.argsort(cv)
    cum = np.cumsum(w[order]) / w.sum()
    q = lambda p: float(cv[order][min(np.searchsorted(cum, p), len(cv) - 1)])
    return q(tail), q(0.50), q(1.0 - tail)


def corrected(est, band):
    """(value, lo, hi) per bin of the heterogeneity-corrected design estimate: D^ (1 + CV^2) at the
    central CV of the band; the interval runs from the statistical 95 % lower limit of the
    UNcorrected estimate (Hill-2 <= D for any basins: CV = 0 is the one value no calibration is
    needed for, and bins of single-configuration basins have it) to the statistical upper limit
    at the high CV of the band. Bins without a repeat keep their lower limit (the equal-basin
    one, which unequal basins only make more conservative) and no upper limit.
    With the abundance split (omega.design_estimate, abundant_hits) only the estimated rare part
    D^ - d_abundant is corrected: the abundant states are counted, not estimated."""
    _, mid_cv, hi_cv = band
    ab = getattr(est, "design_abundant", None)
    ab = np.zeros(len(est.design)) if ab is None else ab
    v = ab + (est.design - ab) * (1.0 + mid_cv ** 2)
    fin = np.isfinite(est.design)
    lo = np.where(fin, est.design_lo95, np.maximum(est.occ_lo95, est.n_obs))
    hi = np.where(fin, ab + (est.design_hi95 - ab) * (1.0 + hi_cv ** 2), np.inf)
    return v, lo, hi


def cv_trend(phi, states, cv, min_states=10):
    """(slope dCV/dphi, its standard error, bins used): states-weighted straight line through the
    CV of the bins with >= min_states states, residual-scaled errors."""
    phi, d = np.asarray(phi, float), np.asarray(states, float)
    cv = np.asarray([np.nan if c is None else c for c in cv], float)
    u = (d >= min_states) & np.isfinite(cv)
    if u.sum() < 3:
        return float("nan"), float("nan"), int(u.sum())
    a = np.vstack([np.ones(u.sum()), phi[u] - phi[u].mean()]).T
    w = np.sqrt(d[u])
    coef = np.linalg.lstsq(a * w[:, None], cv[u] * w, rcond=None)[0]
    r = cv[u] - a @ coef
    s2 = np.sum(d[u] * r * r) / (u.sum() - 2)
    cov = s2 * np.linalg.inv((a * w[:, None]).T @ (a * w[:, None]))
    return float(coef[1]), float(np.sqrt(cov[1, 1])), int(u.sum())
