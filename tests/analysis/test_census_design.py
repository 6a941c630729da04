"""The default estimator under the campaign's own design, on the committed N = 6 census subset.

tests/analysis/data/census_n6_mu1.npz (33 kB, written by `benchmarks/census_validation.py
runs/census_n6 --subset ...`): for each of the 18,160 lattice configurations of N = 6 (every one
sedimented at mu = 1, jobs/census_n6.toml) its stratum of the campaign design (make_strata with
40 strata -> 19 for N = 6) and the label of its minimum (458 states, greedy, delta = D/5), and the
phi of every minimum. A campaign is emulated exactly: equal starts per stratum, drawn without
replacement; states keep their census labels and phi (the campaign's deduplication of a
subsample is exercised in the benchmark, not here)."""
import os
from types import SimpleNamespace

import numpy as np

from rvlp_analysis import entropy as ent
from rvlp_analysis import heterogeneity as het
from rvlp_analysis import omega

DATA = os.path.join(os.path.dirname(__file__), "data", "census_n6_mu1.npz")


def _peak(phi, val, err=None):
    """The report's phi_rlp estimator: peak_location of log(val), weighted by sigma_S = err/val;
    without errors (the census truth) the pre-issue-11 definition top_bin_peak, unit weights, as
    benchmarks/census_validation.py scores it."""
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(np.isfinite(val) & (val > 0), np.log(np.where(val > 0, val, 1.0)), np.nan)
        if err is None:
            return ent.top_bin_peak(phi, s, np.ones_like(s))
        return ent.peak_location(phi, s, err / val)


def _replicates(m, repeats, seed=11, abundant_hits=omega.DEFAULT_ABUNDANT_HITS):
    z = np.load(DATA)
    stratum, label, sphi, pop, edges = z["stratum"], z["label"], z["state_phi"], z["population"], z["edges"]
    nb = len(edges) - 1
    phi = 0.5 * (edges[1:] + edges[:-1])
    sb = np.clip(np.searchsorted(edges, sphi, side="right") - 1, 0, nb - 1)
    truth = np.bincount(sb, minlength=nb).astype(float)
    rows_of = [np.nonzero(stratum == k)[0] for k in range(len(pop))]
    band = het.cv_band()
    rng = np.random.default_rng(seed)
    for _ in range(repeats):
        rows = np.concatenate([rng.choice(r, min(m, len(r)), replace=False) for r in rows_of])
        mk = np.bincount(stratum[rows], minlength=len(pop))
        u, cls = np.unique(label[rows], return_inverse=True)
        des = omega.design_estimate(cls, stratum[rows], pop, mk, sb[u], nb, abundant_hits=abundant_hits)
        n_obs = np.bincount(sb[u], minlength=nb)
        n_runs = np.bincount(sb[label[rows]], minlength=nb)
        occ_lo = np.array([omega.occupancy_lower(n, d) if not np.isfinite(e) else d
                           for n, d, e in zip(n_runs, n_obs, des.est)])
        v, lo, hi = het.corrected(SimpleNamespace(design=des.est, design_lo95=des.lo95, design_hi95=des.hi95,
                                                  design_abundant=des.abundant, occ_lo95=occ_lo, n_obs=n_obs), band)
        yield phi, truth, des, n_runs, v, lo, hi


def test_design_estimator_finds_the_maximum_and_covers_under_equal_allocation():
    """40 starts per stratum (740 runs; expected hits per minimum: median 0.2, 10-90 % 0.02-14,
    ~10 coincident pairs per bin, the N = 20 campaign's regime), 50 replicates."""
    errs, cover = [], []
    for phi, truth, des, n_runs, v, lo, hi in _replicates(40, 50):
        true_peak = _peak(phi, truth)
        errs.append(abs(_peak(phi, np.where(np.isfinite(des.est), des.est, np.nan), des.err) - true_peak))
        occupied = (truth > 0) & (n_runs > 0)
        cover.extend(((lo <= truth) & (truth <= hi))[occupied])
    errs = np.asarray(errs)
    assert true_peak == np.float64(true_peak) and abs(true_peak - 0.637) < 0.002
    # measured with the default abundance split (A = 5): 1.00 and 0.94; unsplit (abundant_hits=None):
    # 0.98 (0.92 with the pre-issue-11 top_bin_peak) and 0.98
    assert np.mean(errs <= 0.01) >= 0.90
    assert np.mean(cover) >= 0.88                 # 95 % intervals with the systematic band
