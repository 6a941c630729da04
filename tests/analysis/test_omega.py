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


def _gaussian_design(fraction, scale=1, floor=20):
    """Lattice counts Gaussian in S (peak 300 * scale + floor), strata of three S values, and
    `fraction` of every stratum sampled (a scalar, or one per stratum)."""
    counts = {s: scale * int(round(300 * np.exp(-0.5 * ((s - 300) / 16.0) ** 2))) + floor
              for s in range(260, 341, 4)}
    svals = sorted(counts)
    strata = [(svals[i], svals[i + 2]) for i in range(0, len(svals) - 2, 3)]
    pops_k = [sum(counts[s] for s in svals if lo <= s <= hi) for lo, hi in strata]
    fr = np.broadcast_to(np.asarray(fraction, float), (len(strata),))
    n_per = [int(f * p) for f, p in zip(fr, pops_k)]
    return dict(counts_by_s=counts, strata=strata, n_per_stratum=n_per)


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
    assert np.allclose(est.eq1, t - p)
    occupied = t > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = np.maximum(t - p, t * t / (t + 2 * p))
    assert np.allclose(est.omega[occupied], bound[occupied])
    assert np.all(est.omega[~occupied] == 0)
    assert np.array_equal(est.chao, d)                     # a census sees every state
    assert est.n_distinct == pops[0.5].n_classes
    # Eq. (1) is second-order inclusion-exclusion: a triple counts 3 - 3 = 0 (known limitation)
    size = np.bincount(pops[0.5].cls)
    assert np.isclose(est.eq1.sum(), np.sum(size - size * (size - 1) / 2))
    assert est.flagged.any()
    # both branches are rigorous lower bounds: never above the true number of states of the bin
    assert np.all(est.omega <= d + 1e-9)
    assert np.all(est.omega_lo95 <= est.omega + 1e-9)


def test_lower_bound_branches():
    """max(T - P, T^2/(T + 2P)): exact for basins <= 2 (Bonferroni branch) and for equal basins
    (Cauchy-Schwarz branch), continuous at P = T/2, 0 for an empty bin."""
    # 7 states of one configuration + 5 of two: D = 12, T = 17, P = 5
    assert omega.lower_bound(17.0, 5.0) == pytest.approx(12.0, rel=1e-15)
    # 40 states of basin 9: D = 40, T = 360, P = 40 * 36 = 1440 (Eq. (1): -1080)
    assert omega.lower_bound(360.0, 1440.0) == pytest.approx(40.0, rel=1e-15)
    assert 360.0 - 1440.0 < 0
    for t in (3.0, 10.0, 1e9):
        assert omega.lower_bound(t, 0.5 * t) == pytest.approx(0.5 * t, rel=1e-15)
    assert omega.lower_bound(0.0, 0.0) == 0.0
    # mixed basins (1 x 1000, 50 x 1): D = 51 > bound > 0
    t, p = 1050.0, 1000 * 999 / 2
    assert 0 < omega.lower_bound(t, p) < 51
    assert omega.poisson_upper(0) == pytest.approx(-np.log(0.05), rel=1e-12)   # 2.996


def test_hill_branch_recovers_truth_where_eq1_is_negative(tmp_path):
    """Every minimum has five lattice preimages, sampling fraction 0.3 (many coincidences, as in
    a paper-size campaign's crystal bins): Eq. (1) is negative in every bin, the default
    estimate recovers the known number of states within its bootstrap errors."""
    st, pops = _campaign(tmp_path, **_gaussian_design(0.3),
                         class_sizes=(5,), seed=11)
    est = omega.estimate_omega(st, 0.5, n_boot=300, seed=3)
    _, _, truth = _census_sizes(pops[0.5], est.edges)
    full = (est.n_runs >= 20) & (truth > 0)
    assert full.sum() >= 6
    assert np.all(est.eq1[full] < 0)                       # Eq. (1) useless here
    tot_err = est.boot_omega.sum(axis=1).std(ddof=1)
    assert abs(est.omega.sum() - truth.sum()) < 3 * tot_err
    assert tot_err < 0.1 * truth.sum()
    z = (est.omega[full] - truth[full]) / est.omega_err[full]
    assert np.mean(np.abs(z) < 2.5) >= 0.8
    assert np.all(est.omega_lo95[full] < est.omega[full])
    # the first term alone (the ansatz without duplicates) is 5x too large
    assert est.first.sum() == pytest.approx(5 * truth.sum(), rel=0.1)


def _zscores(est, truth, err):
    good = (truth > 0) & (est.n_runs > 0) & (err > 0)
    return (est.omega[good] - truth[good]) / err[good]


def test_eq1_recovers_truth_under_stratified_design(tmp_path):
    """Class sizes 1 or 2 (Eq. 1 is exact in expectation), unequal sampling fractions per
    stratum, 10 % unsettled runs excluded: the truth is within the bootstrap error bars."""
    st, pops = _campaign(tmp_path, **_gaussian_design(np.linspace(0.2, 0.6, 7)),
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
    st, pops = _campaign(tmp_path, **_gaussian_design(0.3),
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


def test_entropy_fit_falls_back_to_chao_lin_where_the_default_is_unusable(tmp_path):
    """Where the default estimate leaves too few bins with Omega > 1, the fit uses the Chao-Lin
    estimate and says so; it fits log(chao) exactly. Eq. (1) alone fails where its pair term
    dominates."""
    from rvlp_analysis import entropy as ent
    st, _ = _campaign(tmp_path, **_gaussian_design(0.3),
                      class_sizes=(2,), seed=8)
    est = omega.estimate_omega(st, 0.5, n_boot=20, seed=2)
    assert ent.fit_entropy_auto(est).estimator == "design"     # the default estimate works here
    assert ent.fit_entropy(est, estimator="eq1").n_bins >= 6
    direct = ent.fit_entropy(est, estimator="chao")
    good = est.chao > 1                                        # S = log(chao) > 0 is fitted
    assert direct.estimator == "chao" and direct.n_bins == int(good.sum())
    est.pair = est.first * 2.0                                 # inclusion-exclusion broken everywhere
    est.eq1 = est.first - est.pair
    with pytest.raises(AnalysisError, match="at least 6 bins"):
        ent.fit_entropy(est, estimator="eq1")
    est.design = np.full_like(est.design, np.inf)              # no repeated state anywhere
    est.boot_design = np.full_like(est.boot_design, np.inf)
    with pytest.raises(AnalysisError, match="at least 6 bins"):
        ent.fit_entropy(est)
    assert ent.fit_entropy_auto(est).estimator == "omega"      # first fallback
    est.omega = np.minimum(est.omega, 0.5)                     # < 1 state everywhere
    fb = ent.fit_entropy_auto(est)
    assert fb.estimator == "chao" and "Chao-Lin" in fb.message
    assert fb.phi_rlp == pytest.approx(direct.phi_rlp, abs=1e-12)
    lo, hi = fb.phi_rlp_ci
    assert lo <= fb.phi_rlp <= hi
    with pytest.raises(AnalysisError, match="unknown estimator"):
        ent.fit_entropy(est, estimator="bogus")


def test_occupancy_mle_maximises_the_likelihood_and_is_consistent():
    """The root of the score is the argmax of log L; Monte Carlo: D = 500 states, 300 uniform
    runs -> the MLE is unbiased to 2 % and its Fisher error matches the spread to 20 %; the
    edge cases (no coincidence, every state seen, one run) are what the formulas say."""
    D, err = omega.occupancy_mle(100, 50)
    grid = np.linspace(0.9 * D, 1.1 * D, 4001)
    assert grid[np.argmax(omega.occupancy_loglik(grid, 100, 50))] == pytest.approx(D, rel=1e-4)
    rng = np.random.default_rng(0)
    est = [omega.occupancy_mle(300, len(np.unique(rng.integers(0, 500, 300))))[0] for _ in range(1500)]
    assert np.mean(est) == pytest.approx(500, rel=0.02)
    assert np.std(est) == pytest.approx(omega.occupancy_mle(300, 226)[1], rel=0.2)
    assert omega.occupancy_mle(79, 79) == (float("inf"), float("inf"))
    assert omega.occupancy_mle(4548, 5) == (5.0, 0.0)          # thousands of runs on 5 crystals
    assert omega.occupancy_mle(1, 1) == (float("inf"), float("inf"))


def test_occupancy_lower_limit_covers():
    """The one-sided 95 % lower limit is below the truth in 95 % of repeated samples, and for no
    coincidence in n runs it is ~ n(n-1)/(2 * 3.0)."""
    rng = np.random.default_rng(1)
    cover = [omega.occupancy_lower(100, len(np.unique(rng.integers(0, 300, 100)))) <= 300 for _ in range(400)]
    assert 0.92 <= np.mean(cover) <= 0.98
    assert omega.occupancy_lower(79, 79) == pytest.approx(79 * 78 / (2 * 2.996), rel=0.05)


def test_occupancy_estimate_recovers_equal_basins_and_bootstrap_is_calibrated(tmp_path):
    """Every minimum has 40 lattice preimages (equal basins, the estimator's assumption) and the
    sampling fraction is 1/40 (about one run per state, many coincidences; a paper-size campaign
    samples 2e-5 of the lattice, so basins are never exhausted): the per-bin occupancy MLE
    recovers the known number of states within its errors, and the parametric bootstrap spread
    agrees with the Fisher error. (With a sampling fraction comparable to 1/basin, sampling
    without replacement makes coincidences rarer than the estimator assumes: not this regime.)"""
    st, pops = _campaign(tmp_path, **_gaussian_design(1 / 40, scale=10, floor=200),
                         class_sizes=(40,), seed=11)
    est = omega.estimate_omega(st, 0.5, n_boot=200, seed=3)
    _, _, truth = _census_sizes(pops[0.5], est.edges)
    full = (est.n_runs >= 20) & (truth > 0) & np.isfinite(est.occ)
    assert full.sum() >= 6
    z = (est.occ[full] - truth[full]) / est.occ_err[full]
    assert np.mean(np.abs(z) < 2.5) >= 0.8
    assert abs(np.sum(est.occ[full]) - truth[full].sum()) < 3 * np.sqrt(np.sum(est.occ_err[full] ** 2))
    boot_sd = est.boot_occ[:, full].std(axis=0, ddof=1)
    assert np.median(boot_sd / est.occ_err[full]) == pytest.approx(1.0, abs=0.3)
    assert np.all(est.occ_lo95[full] <= est.occ[full])
    # Eq. (1) is useless here and the first term is 40x too large
    assert np.all(est.eq1[full] < 0)
    assert est.first[full].sum() == pytest.approx(40 * truth[full].sum(), rel=0.15)


@pytest.mark.parametrize("n,d", [(3000, 3000), (3000, 2999), (3000, 2900), (3000, 2700), (3000, 2600), (3000, 1500), (3000, 60)])
def test_occupancy_lower_normal_approximation_matches_exact(n, d):
    """Above exact_max_runs the lower limit uses the normal approximation of the occupancy
    distribution (Poisson repeats when few): within 2 % of the exact recursion; bins with tens of
    thousands of runs (a crystal) are handled."""
    exact = omega.occupancy_lower(n, d)
    approx = omega.occupancy_lower(n, d, exact_max_runs=0)
    assert approx == pytest.approx(exact, rel=0.02)
    assert omega.occupancy_lower(40000, 25) == pytest.approx(25.0)
    assert omega.occupancy_lower(40000, 39000) > omega.occupancy_mle(40000, 39000)[0] * 0.8


def test_single_linkage_check_can_be_skipped_without_changing_the_estimates(tmp_path):
    """The connected-components count is a comparison only: skipping it (census validation at
    N = 10, where its 2-delta search needs ~21 GB) leaves every estimate bitwise as it was."""
    st, _ = _campaign(tmp_path, **_gaussian_design(0.3), class_sizes=(1, 2, 3), seed=11)
    full = omega.estimate_omega(st, 0.5, n_boot=5)
    lean = omega.estimate_omega(st, 0.5, n_boot=5, single_linkage_check=False)
    assert full.n_distinct_single >= 1 and lean.n_distinct_single is None
    assert lean.n_distinct == full.n_distinct
    for name in ("design", "occ", "omega", "first", "pair", "n_obs", "n_runs", "design_err"):
        a, b = getattr(full, name), getattr(lean, name)
        assert np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True), name


def _dense_pair_sums(cls, strat, mult, n_cls, inv_same, inv_f):
    """The dense (states x strata) formula of omega._pair_sums (its form before issue 12)."""
    k = len(inv_f)
    key = cls * k + strat
    m1 = np.bincount(key, weights=mult, minlength=n_cls * k).reshape(n_cls, k)
    m2 = np.bincount(key, weights=mult * mult, minlength=n_cls * k).reshape(n_cls, k)
    same = (0.5 * (m1 * m1 - m2) * inv_same[None, :]).sum(axis=1)
    u = m1 * inv_f[None, :]
    return same + 0.5 * (u.sum(axis=1) ** 2 - (u * u).sum(axis=1))


def test_pair_sums_equal_the_dense_formula_bit_for_bit():
    """The cell-wise pair sums (states in one stratum in closed form, the others row by row) are
    the dense formula's values exactly, for bootstrap multiplicities, states spanning 1 to 9 of 9
    strata and states without runs."""
    rng = np.random.default_rng(31)
    k, n_cls, n = 9, 400, 3000
    cls = rng.integers(0, n_cls, n)
    strat = np.where(rng.uniform(size=n) < 0.7, cls % k, rng.integers(0, k, n))
    inv_same = rng.uniform(0, 50, k) * (rng.uniform(size=k) < 0.8)
    inv_f = rng.uniform(1, 30, k)
    cells = omega._PairCells(cls, strat, n_cls, k)
    assert 0 < len(cells.multi) < n_cls
    for mult in (np.ones(n), rng.poisson(1.0, n).astype(float), np.zeros(n)):
        want = _dense_pair_sums(cls, strat, mult, n_cls, inv_same, inv_f)
        assert np.array_equal(omega._pair_sums(cls, strat, mult, n_cls, inv_same, inv_f, cells), want)
        assert np.array_equal(omega._pair_sums(cls, strat, mult, n_cls, inv_same, inv_f), want)


def test_exact_occupancy_chain_equals_the_numpy_form_bit_for_bit():
    """omega._p_at_least_exact (Numba) = the Markov chain in numpy array form, exactly."""
    def numpy_chain(n, d, D):
        p = np.zeros(d + 1)
        p[0] = 1.0
        k = np.arange(d + 1)
        for _ in range(n):
            move = p * (1.0 - k / D)
            p = p * k / D
            p[1:] += move[:-1]
            p[d] += move[d]
        return p[d]
    for n, d, D in ((1, 1, 1.0), (10, 3, 3.5), (200, 150, 400.25), (1000, 30, 31.0), (50, 50, 1e4)):
        assert omega._p_at_least_exact(n, d, D) == numpy_chain(n, d, D)


def test_chao_lin_variance_needs_no_dense_matrix():
    """The delta-method variance equals grad' (diag(f) - f f'/D) grad (the dense form, small f),
    and a bin with one state hit 10^6 times (f of length 10^6) costs O(len f), not a 10^6 x 10^6 matrix."""
    from rvlp_analysis.omega import chao_lin
    f = np.array([7.0, 3.0, 2.0, 0.0, 1.0])
    est, err = chao_lin(f, 30, 0.2)
    a, b = 30 / 29, 0.2 / 0.8
    den = 2 * a * f[1] + b * f[0]
    grad = np.ones(5)
    grad[0] += (2 * f[0] * den - f[0] ** 2 * b) / den ** 2
    grad[1] += -f[0] ** 2 * 2 * a / den ** 2
    dense = grad @ (np.diag(f) - np.outer(f, f) / est) @ grad
    assert est == pytest.approx(f.sum() + f[0] ** 2 / den, rel=1e-12)
    assert err == pytest.approx(np.sqrt(dense), rel=1e-12)
    big = np.zeros(10 ** 6)
    big[[0, 1, -1]] = [5.0, 2.0, 1.0]
    est_b, err_b = chao_lin(big, 10 ** 6 + 9, 0.3)
    assert np.isfinite(est_b) and np.isfinite(err_b) and est_b > 8
