"""The systematic band of phi_rlp (the maximum of S of the default, design-aware estimate).

Two sources, both measured elsewhere and kept in the small committed table `phi_rlp_systematic.json`
next to this module:

* **heterogeneity** (unequal basins): on the exact censuses (N = 6, 8, ...), subsampled under the
  campaign's design by benchmarks/census_validation.py --peak-json, the located maximum misses the
  true one by a bias that depends on the coverage (the estimate drifts from near the true maximum
  at low coverage to the maximum of the Hill-2 number D/(1 + CV^2) at full coverage). The band of
  truth - estimate is the range of {0, -(median error) of every allocation, -(Hill-2 maximum -
  true maximum)} over the censuses at the friction nearest the quoted one: where a campaign sits between those regimes is not known, so
  the band spans all of them.
* **phi convention**: the median phi of disordered packs under `band` and `surface` relative to
  `h2y` (docs/reproduction/phi_conventions.md, N = 20); the band maps the quoted phi_rlp to the
  range of every convention.

* **analysis choices** (optional, computed by the report on the store itself: rvlp_analysis.choices):
  phi_rlp re-located with half and twice the bin width and with single linkage.
The offsets add linearly: phi_rlp + [lo, hi] is the range the true maximum may lie in for any of
the calibrated regimes and conventions, beside the statistical interval `phi_rlp_ci`.
"""
from __future__ import annotations

import json
import math
import os

from . import heterogeneity as het

CALIBRATION = os.path.join(os.path.dirname(__file__), "phi_rlp_systematic.json")
# the design estimate of issue 11 (no abundance split): its entries carry no "estimator" key
UNSPLIT = "design"


def calibration_key(n, mu, estimator):
    """Table key of one census's calibration for one design estimate (omega.design_estimator_name)."""
    return het.census_key(n, mu) + ("" if estimator == UNSPLIT else f",{estimator}")


def write_calibration(path, n, mu, true_peak, hill2_peak, allocations, estimator=UNSPLIT):
    """Add (or replace) one census's argmax-error calibration (`allocations`: one dict per starts
    per stratum with the `new` and `old` locators' error statistics) of the design estimate
    `estimator` in the table at `path`; the other estimators' entries are kept."""
    het.update_table(path, calibration_key(n, mu, estimator),
                     {"n": int(n), "mu": float(mu), "estimator": estimator, "true_peak": round(float(true_peak), 5),
                      "hill2_peak": round(float(hill2_peak), 5), "allocations": allocations})


def _estimator_of(row):
    return row.get("estimator", UNSPLIT)


def nearest_censuses(table, mu, estimator=UNSPLIT):
    """Keys of the censuses calibrated for `estimator` whose friction is nearest to `mu` (in log
    mu): heterogeneity and the crystal bins depend on friction, so a low-mu phi_rlp is calibrated on
    the low-mu census."""
    cens = {k: r for k, r in table.items() if k.startswith("N=") and _estimator_of(r) == estimator}
    if not cens:
        return []
    dist = {k: abs(math.log(r["mu"] / mu)) for k, r in cens.items()}
    best = min(dist.values())
    return sorted(k for k, d in dist.items() if d <= best + 1e-9)


def heterogeneity_band(table, mu, locator="new", estimator=UNSPLIT):
    """(lo, hi, census keys used) of truth - estimate over the censuses nearest in mu. The Hill-2
    offset (the unsplit estimate's limit at full coverage) is included for the unsplit estimate
    only: with the abundance split every state of a census with >= A configurations is counted at
    full coverage, so that limit is the true count (offset 0, in the band anyway)."""
    offsets, used = [0.0], []
    for key in nearest_censuses(table, mu, estimator):
        row = table[key]
        used.append(key)
        if estimator == UNSPLIT:
            offsets.append(row["true_peak"] - row["hill2_peak"])
        offsets.extend(-a[locator]["median_error"] for a in row["allocations"]
                       if a[locator]["median_error"] is not None)
    return min(offsets), max(offsets), used


def convention_band(table, phi_rlp, convention):
    """(lo, hi) offsets taking phi_rlp in `convention` to the range over every convention."""
    shifts = table["conventions"]["relative_shift"]
    if convention not in shifts:
        raise KeyError(f"no convention shift for {convention!r}")
    own = shifts[convention]
    own = 0.5 * (own[0] + own[1])
    ends = [x for lo_hi in shifts.values() for x in lo_hi]
    return (phi_rlp * ((1 + min(ends)) / (1 + own) - 1), phi_rlp * ((1 + max(ends)) / (1 + own) - 1))


def load(path=CALIBRATION):
    with open(path) as fh:
        return json.load(fh)


def systematic(phi_rlp, mu, estimator, convention, table, analysis=None):
    """(offsets [lo, hi] or None, components dict or None, reason or None) for one quoted phi_rlp
    at friction mu. `analysis`: optional {"offsets": [lo, hi], "peaks": {...}} of the same store
    re-analysed with other bin widths and linkage (rvlp_analysis.choices), added as a third part."""
    if phi_rlp is None:
        return None, None, "no phi_rlp"
    if table is None:
        return None, None, "no calibration table"
    calibrated = sorted({_estimator_of(r) for k, r in table.items() if k.startswith("N=")})
    if estimator not in calibrated:
        return None, None, (f"the band is calibrated for the {', '.join(map(repr, calibrated))} estimate, "
                            f"phi_rlp is of {estimator!r}")
    try:
        h_lo, h_hi, used = heterogeneity_band(table, mu, estimator=estimator)
        c_lo, c_hi = convention_band(table, phi_rlp, convention)
    except (KeyError, TypeError, ValueError) as exc:
        return None, None, f"calibration table unusable ({exc.__class__.__name__}: {exc})"
    if len(used) == 0:
        return None, None, "no census in the calibration table"
    comp = {"heterogeneity": [h_lo, h_hi], "convention": [c_lo, c_hi], "censuses": used}
    lo, hi = h_lo + c_lo, h_hi + c_hi
    if analysis is not None:
        comp["analysis"] = list(analysis["offsets"])
        comp["analysis_peaks"] = dict(analysis["peaks"])
        lo, hi = lo + analysis["offsets"][0], hi + analysis["offsets"][1]
    return [lo, hi], comp, None


def source(table):
    """One line naming what the band is calibrated on."""
    if table is None:
        return None
    cens = ", ".join(k for k in table if k.startswith("N="))
    return (f"heterogeneity: census validation under the campaign design ({cens}; "
            f"benchmarks/census_validation.py --peak-json); convention: "
            f"{table['conventions']['source']}")
