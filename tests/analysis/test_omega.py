"""Omega_mu estimators against synthetic populations with a KNOWN number of distinct states."""
import numpy as np
import pytest

from rvlp_analysis import omega, store, synthetic
from rvlp_analysis.errors import AnalysisError


def _campaign(tmp_path, **kw):
    path, pops, rows, strata = synthetic.synthetic_campaign(str(tmp_path / "store.h5"), **kw)
    return store.open_store(path), pops


def _census_sizes(pop, edges):
    """Exact first term, pair term and number of classes per bin, from the population itself."""
    size = np.bincount(pop.cls, minlength=pop.n_classes)
    b = np.digitize(pop.class_phi, edges) - 1
    nb = len(edges) - 1
    ok = (b >= 0) & (b < nb)
    t = np.bincount(b[ok], weights=size[ok], minlength=nb)
    p = np.bincount(b[ok], weights=(size * (size - 1) / 2)[ok], minlength=nb)
    d = np.bincount(b[ok], minlength=nb)
    return t, p, d


def test_census_is_exact(tmp_path):
    """Every configuration sampled: T^ and P^ are exact counts; T - P = sum (c - c(c-1)/2)."""
    counts = {s: 30 + (s % 7) for s in range(300, 330, 3)}
    strata = [(300, 306), (309, 318), (321, 327)]
    n_per = [sum(counts[s] for s in counts if lo <= s <= hi) for lo, hi in strata]
    st, pops = _campaign(tmp_path, counts_by_s=counts, strata=strata, n_per_stratum=n_per,
                         class_sizes=(1, 2, 3), seed=5)
    est = omega.estimate_omega(st, 0.5, n_boot=5)
    t, p, d = _census_sizes(pops[0.5], est.edges)
    assert np.allclose(est.first, t, rtol=1e-12)
    assert np.allclose(est.pair, p, rtol=1e-12)
    assert np.allclose(est.omega, t - p)
    assert np.array_equal(est.chao, d)                     # a census sees every state
    assert est.n_distinct == pops[0.5].n_classes
    # Eq. (1) is second-order inclusion-exclusion: a triple counts 3 - 3 = 0 (known limitation)
    size = np.bincount(pops[0.5].cls)
    assert np.isclose(est.omega.sum(), np.sum(size - size * (size - 1) / 2))
    assert est.flagged.any()


def _zscores(est, truth, err):
    good = (truth > 0) & (est.n_runs > 0) & (err > 0)
    return (est.omega[good] - truth[good]) / err[good]


def test_eq1_recovers_truth_under_stratified_design(tmp_path):
    """Class sizes 1 or 2 (Eq. 1 is exact in expectation), unequal sampling fractions per
    stratum, 10 % unsettled runs excluded: the truth is within the bootstrap error bars."""
    counts = {s: int(round(300 * np.exp(-0.5 * ((s - 300) / 16.0) ** 2))) + 20 for s in range(260, 341, 4)}
    svals = sorted(counts)
    strata = [(svals[i], svals[i + 2]) for i in range(0, len(svals) - 2, 3)]
    pops_k = [sum(counts[s] for s in svals if lo <= s <= hi) for lo, hi in strata]
    fracs = np.linspace(0.2, 0.6, len(strata))
    n_per = [int(f * p) for f, p in zip(fracs, pops_k)]
    st, pops = _campaign(tmp_path, counts_by_s=counts, strata=strata, n_per_stratum=n_per,
                         class_sizes=(1, 2), size_probs=(0.5, 0.5), unsettled=0.1, seed=7)
    est = omega.estimate_omega(st, 0.5, n_boot=300, seed=1)
    res = st.results[0.5]
    assert est.n_unsettled == int((res.status != 0).sum()) > 0
    assert est.n_settled + est.n_unsettled == res.n_rows
    _, _, truth = _census_sizes(pops[0.5], est.edges)
    total_err = est.boot_omega.sum(axis=1).std(ddof=1)
    assert abs(est.omega.sum() - truth.sum()) < 3 * total_err
    assert total_err < 0.2 * truth.sum()                   # and the error bar is informative
    z = _zscores(est, truth, est.omega_err)
    assert np.mean(np.abs(z) < 2.5) >= 0.85


def test_both_estimators_recover_truth_homogeneous_classes(tmp_path):
    """Every minimum has exactly two lattice preimages, uniform sampling fraction 0.3:
    Eq. (1) and Chao-Lin both recover the known number of distinct states."""
    counts = {s: int(round(300 * np.exp(-0.5 * ((s - 300) / 16.0) ** 2))) + 20 for s in range(260, 341, 4)}
    svals = sorted(counts)
    strata = [(svals[i], svals[i + 2]) for i in range(0, len(svals) - 2, 3)]
    n_per = [int(0.3 * sum(counts[s] for s in svals if lo <= s <= hi)) for lo, hi in strata]
    st, pops = _campaign(tmp_path, counts_by_s=counts, strata=strata, n_per_stratum=n_per,
                         class_sizes=(2,), seed=8)
    est = omega.estimate_omega(st, 0.5, n_boot=300, seed=2)
    _, _, truth = _census_sizes(pops[0.5], est.edges)
    eq1_err = est.boot_omega.sum(axis=1).std(ddof=1)
    chao_err = np.sqrt(np.sum(est.chao_err ** 2))
    assert abs(est.omega.sum() - truth.sum()) < 3 * eq1_err
    assert abs(est.chao.sum() - truth.sum()) < 3 * chao_err
    assert chao_err < 0.1 * truth.sum()
    good = (truth > 0) & (est.chao_err > 0)
    zc = (est.chao[good] - truth[good]) / est.chao_err[good]
    assert np.mean(np.abs(zc) < 2.5) >= 0.8
    # the observed number of distinct states is a strict lower bound, well below the truth here
    assert est.n_obs.sum() < 0.8 * truth.sum()


@pytest.mark.parametrize("c,q", [(1, 0.1), (2, 0.3), (2, 0.05)])
def test_chao_lin_is_exact_on_expected_frequencies(c, q):
    """Binomial(c, q) detection of D states of size c: E f_k = D C(c,k) q^k (1-q)^(c-k);
    for c <= 2 the Chao-Lin formula returns D exactly (n large)."""
    from math import comb
    d = 1e6
    f = np.array([d * comb(c, k) * q ** k * (1 - q) ** (c - k) for k in range(1, c + 1)])
    n = float(np.sum(np.arange(1, c + 1) * f))
    est, err = omega.chao_lin(f, n, q)
    assert est == pytest.approx(d, rel=1e-5)
    assert err > 0


def test_no_settled_runs_is_an_error(tmp_path):
    st, _ = _campaign(tmp_path, unsettled=1.0, seed=9)
    with pytest.raises(AnalysisError, match="no settled runs for mu = 0.5"):
        omega.estimate_omega(st, 0.5, n_boot=2)
    with pytest.raises(AnalysisError, match="no results for mu = 3"):
        omega.estimate_omega(st, 3.0, n_boot=2)


def test_entropy_fit_falls_back_to_chao_lin_where_eq1_breaks_down(tmp_path):
    """Where Eq. (1) leaves too few positive bins (its pair term dominates, as in a paper-size
    campaign), the fit uses the Chao-Lin estimate and says so; it fits log(chao) exactly."""
    from rvlp_analysis import entropy as ent
    counts = {s: int(round(300 * np.exp(-0.5 * ((s - 300) / 16.0) ** 2))) + 20 for s in range(260, 341, 4)}
    svals = sorted(counts)
    strata = [(svals[i], svals[i + 2]) for i in range(0, len(svals) - 2, 3)]
    n_per = [int(0.3 * sum(counts[s] for s in svals if lo <= s <= hi)) for lo, hi in strata]
    st, _ = _campaign(tmp_path, counts_by_s=counts, strata=strata, n_per_stratum=n_per,
                      class_sizes=(2,), seed=8)
    est = omega.estimate_omega(st, 0.5, n_boot=20, seed=2)
    assert ent.fit_entropy_auto(est).estimator == "eq1"       # Eq. (1) works here
    direct = ent.fit_entropy(est, estimator="chao")
    good = est.chao > 1                                        # S = log(chao) > 0 is fitted
    assert direct.estimator == "chao" and direct.n_bins == int(good.sum())
    est.pair = est.first * 2.0                                 # inclusion-exclusion broken everywhere
    est.omega = est.first - est.pair
    with pytest.raises(AnalysisError, match="at least 6 bins"):
        ent.fit_entropy(est)
    fb = ent.fit_entropy_auto(est)
    assert fb.estimator == "chao" and "Chao-Lin" in fb.message
    assert fb.phi_rlp == pytest.approx(direct.phi_rlp, abs=1e-12)
    lo, hi = fb.phi_rlp_ci
    assert lo <= fb.phi_rlp <= hi
    with pytest.raises(AnalysisError, match="unknown estimator"):
        ent.fit_entropy(est, estimator="bogus")
