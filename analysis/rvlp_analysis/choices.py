"""How far phi_rlp moves with the analysis choices a referee could make differently on the same
store: the phi bin width (half and twice the report's) and the linkage of the deduplication (single
instead of greedy). The tolerance delta = D/5 is the definition of a state (the paper's), not a
choice, and is not varied here (its effect is measured in docs/reproduction/robustness.md).

On the paper campaign at mu >= 1 the measured S has two nearly equal maxima (~0.71 and ~0.745) and
these choices pick one or the other (benchmarks/phi_rlp_robustness.py), a spread the bootstrap of a
single analysis does not show; peak_systematic adds it to the band as the `analysis` part.
"""
from __future__ import annotations

import math

from . import entropy as ent
from .dedup import deduplicate
from .errors import AnalysisError
from .omega import estimate_omega

ESTIMATOR = "design"           # the band is quoted for the default estimate


def _peak(est):
    s, e, _, _ = ent.estimate_series(est, ESTIMATOR)
    p = ent.peak_location(est.centers, s, e)
    return p if math.isfinite(p) else None


def alternative_peaks(store, est, bin_width, *, seed=0):
    """{choice: phi of the maximum of the default estimate's S} for the alternative choices (None
    where that analysis has no usable bin), re-using the deduplications of `est` (the report's
    estimate of these runs). Point estimates only (the closed-form sigma_S of the design estimate
    is what the locator weights with; no bootstrap)."""
    mu = est.mu
    out = {}
    for name, bw in (("bin_width_half", 0.5 * bin_width), ("bin_width_double", 2.0 * bin_width)):
        try:
            out[name] = _peak(estimate_omega(store, mu, bin_width=bw, n_boot=0, seed=seed, dedup=est.dedup,
                                             single_linkage_check=False, abundant_hits=est.abundant_hits))
        except AnalysisError:
            out[name] = None
    try:
        single = est.dedup_single
        if single is None:
            res = store.results[mu]
            single = deduplicate(res.positions[res.settled], store.width, linkage="single")
        out["single_linkage"] = _peak(estimate_omega(store, mu, bin_width=bin_width, n_boot=0, seed=seed,
                                                     dedup=single, linkage="single",
                                                     abundant_hits=est.abundant_hits))
    except AnalysisError:
        out["single_linkage"] = None
    return out


def offsets(phi_rlp, peaks):
    """[lo, hi] (lo <= 0 <= hi): the alternative analyses' phi of the maximum relative to phi_rlp."""
    d = [p - phi_rlp for p in peaks.values() if p is not None]
    return [min([0.0] + d), max([0.0] + d)]
