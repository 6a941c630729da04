"""The abundance split of the design estimate (omega.design_estimate(abundant_hits=A)): a bin with a
few huge basins and many equal small ones, where the unsplit equal-basin estimate is biased low."""
import numpy as np
import pytest

from rvlp_analysis import omega

HUGE, N_HUGE = 200, 3          # three basins of 200 configurations (ordered structures)
SMALL, N_SMALL = 2, 400        # 400 basins of 2
D_TRUE = N_HUGE + N_SMALL


def _population():
    """Every configuration of the bin enumerated: (state, stratum). Three strata of 733, 333 and
    334 configurations; each huge basin straddles two strata, half of the small basins straddle
    two (s mod 3, s + 1 mod 3), the other half lie in stratum 0."""
    state, stratum = [], []
    for s in range(N_HUGE):
        state += [s] * HUGE
        stratum += [s] * (HUGE // 2) + [(s + 1) % 3] * (HUGE // 2)
    for s in range(N_SMALL):
        state += [N_HUGE + s] * SMALL
        stratum += [s % 3, (s + 1) % 3] if s < N_SMALL // 2 else [0, 0]
    return np.array(state), np.array(stratum)


def _estimate(sample, state, stratum, pop, m, abundant_hits):
    u, cls = np.unique(state[sample], return_inverse=True)
    return omega.design_estimate(cls, stratum[sample], pop, m, np.zeros(len(u), int), 1,
                                 abundant_hits=abundant_hits)


def _draw(stratum, m, rng):
    """The campaign's allocation: m[k] configurations of stratum k, without replacement."""
    return np.concatenate([rng.choice(np.nonzero(stratum == k)[0], size=mk, replace=False)
                           for k, mk in enumerate(m)])


def test_census_of_the_bin_gives_the_hill_number_unsplit_and_the_count_split():
    """Every configuration sampled: the unsplit estimate is exactly the Hill-2 number
    (sum c)^2 / sum c^2 = 16.1 of 403 states; split at A = 10 the three huge basins are counted and
    the rare part (equal basins of 2) is exact: 403."""
    state, stratum = _population()
    pop = np.bincount(stratum).astype(float)
    everything = np.arange(len(state))
    c = np.bincount(state).astype(float)
    plain = _estimate(everything, state, stratum, pop, pop, None)
    assert plain.est[0] == pytest.approx(c.sum() ** 2 / np.sum(c * c), rel=1e-12)
    assert plain.est[0] < 0.05 * D_TRUE
    split = _estimate(everything, state, stratum, pop, pop, 10)
    assert split.abundant[0] == N_HUGE
    assert split.basin[0] == pytest.approx(SMALL, rel=1e-12)
    assert split.est[0] == pytest.approx(D_TRUE, rel=1e-12)
    assert split.first[0] == pytest.approx(len(state), rel=1e-12)     # T^ of the whole bin


def test_split_is_unbiased_where_the_unsplit_estimate_is_biased_low():
    """Campaign-like samples (equal allocation of 60 starts per stratum, fractions 0.08 / 0.18 /
    0.18: huge basins hit ~26-36 times, small ones ~0.27): 400 replicates. Unsplit: mean D^/D
    below 0.1 (measured 0.036). Split at A = 10: mean within 5 % of D (measured +3.4 %, the ratio
    bias of T^/c^), the spread matches the linearised error within 30 % (measured 1.08x), the 95 %
    intervals cover D in >= 88 % of the replicates (measured 93 %). (At 2x the coverage the
    linearised error is 26 % low and the intervals cover 89 %: docs/analysis.md.)"""
    state, stratum = _population()
    pop = np.bincount(stratum).astype(float)
    m = np.array([60, 60, 60])
    rng = np.random.default_rng(13)
    plain, split, err, cover, n_ab = [], [], [], [], []
    for _ in range(400):
        sample = _draw(stratum, m, rng)
        plain.append(_estimate(sample, state, stratum, pop, m.astype(float), None).est[0])
        s = _estimate(sample, state, stratum, pop, m.astype(float), 10)
        n_ab.append(s.abundant[0])
        split.append(s.est[0])
        err.append(s.err[0])
        cover.append(s.lo95[0] <= D_TRUE <= s.hi95[0])
    plain, split, err = np.array(plain), np.array(split), np.array(err)
    fin = np.isfinite(split)
    assert np.mean(np.array(n_ab) == N_HUGE) >= 0.95
    assert np.mean(plain[np.isfinite(plain)]) < 0.1 * D_TRUE
    assert fin.mean() >= 0.95
    assert np.mean(split[fin]) == pytest.approx(D_TRUE, rel=0.05)
    assert np.std(split[fin]) == pytest.approx(np.median(err[fin]), rel=0.3)
    assert np.mean(cover) >= 0.88


def test_without_abundant_states_the_split_changes_nothing():
    """No state reaches A hits: the split estimate is the unsplit one bit for bit."""
    state, stratum = _population()
    pop = np.bincount(stratum).astype(float)
    m = np.array([12, 12, 12])                 # huge basins hit ~6 times
    sample = _draw(stratum, m, np.random.default_rng(3))
    a = _estimate(sample, state, stratum, pop, m.astype(float), None)
    b = _estimate(sample, state, stratum, pop, m.astype(float), 1000)
    for f in ("est", "err", "lo95", "hi95", "basin", "first"):
        assert np.array_equal(getattr(a, f), getattr(b, f))
    assert b.abundant[0] == 0


def test_edge_cases_of_the_rare_part():
    """Every state abundant: D^ = d exactly, no error. Rare states all seen once: D^ = inf with the
    states seen as lower limit (as any bin without a repeat). A < 2 is refused."""
    pop, m = np.array([100.0]), np.array([10.0])
    cls = np.array([0] * 6 + [1] * 4)          # two states hit 6 and 4 times
    out = omega.design_estimate(cls, np.zeros(10, int), pop, m, np.zeros(2, int), 1, abundant_hits=4)
    assert (out.est[0], out.err[0], out.lo95[0], out.hi95[0], out.abundant[0]) == (2, 0, 2, 2, 2)
    cls = np.array([0] * 6 + [1, 2, 3, 4])     # one abundant state, four singletons
    out = omega.design_estimate(cls, np.zeros(10, int), pop, m, np.zeros(5, int), 1, abundant_hits=4)
    assert np.isinf(out.est[0]) and np.isinf(out.hi95[0]) and out.lo95[0] == 5 and out.abundant[0] == 1
    with pytest.raises(ValueError, match="abundant_hits"):
        omega.design_estimate(cls, np.zeros(10, int), pop, m, np.zeros(5, int), 1, abundant_hits=1)


def test_with_design_equals_estimate_omega_at_the_same_threshold(tmp_path):
    """omega.with_design (the re-analysis at another threshold, used by the census validation)
    gives the design fields estimate_omega computes with that threshold; the unsplit estimate is
    kept in design_equal either way."""
    from rvlp_analysis import store as st_mod
    from rvlp_analysis import synthetic
    counts = {s: 10 * int(round(300 * np.exp(-0.5 * ((s - 300) / 16.0) ** 2))) + 200 for s in range(260, 341, 4)}
    svals = sorted(counts)
    strata = [(svals[i], svals[i + 2]) for i in range(0, len(svals) - 2, 3)]
    path, _, _, _ = synthetic.synthetic_campaign(str(tmp_path / "store.h5"), counts_by_s=counts, strata=strata,
                                                 n_per_stratum=[150] * len(strata), class_sizes=(1, 2, 60),
                                                 size_probs=(0.6, 0.38, 0.02), seed=5)
    store = st_mod.open_store(path)
    plain = omega.estimate_omega(store, 0.5, n_boot=4, abundant_hits=None, single_linkage_check=False)
    split = omega.estimate_omega(store, 0.5, n_boot=4, abundant_hits=5, single_linkage_check=False)
    again = omega.with_design(plain, store, 5)
    assert split.design_estimator == again.design_estimator == "design_abund5"
    assert plain.design_estimator == "design"
    assert split.design_abundant.sum() > 0
    for f in ("design", "design_err", "design_lo95", "design_hi95", "design_basin", "design_abundant"):
        assert np.array_equal(getattr(split, f), getattr(again, f)), f
    assert np.array_equal(split.design_equal, plain.design, equal_nan=True)
    assert again.boot_design.shape == plain.boot_design.shape
