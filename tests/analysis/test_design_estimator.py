"""The design-aware equal-basin estimator (omega.design_estimate) and the expectation of Eq. (1),
on small populations where every stratified sample can be enumerated."""
import itertools

import numpy as np
import pytest

from rvlp_analysis import omega


def _population():
    """12 configurations in 3 strata (N = 5, 4, 3) mapped onto 4 minima with basins of 3 spread
    unevenly over the strata (one lies in a single stratum)."""
    stratum = np.array([0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2])
    state = np.array([0, 0, 1, 2, 3, 0, 1, 1, 3, 2, 2, 3])
    return stratum, state


def _all_samples(stratum, m):
    per = [np.nonzero(stratum == k)[0] for k in range(stratum.max() + 1)]
    for combo in itertools.product(*(itertools.combinations(p, mk) for p, mk in zip(per, m))):
        yield np.concatenate([np.asarray(c, int) for c in combo])


def _ht_terms(sample, stratum, state, pop, m):
    strat = stratum[sample]
    u, cls = np.unique(state[sample], return_inverse=True)
    inv_f = pop / m
    inv_same = pop * (pop - 1) / (m * (m - 1))
    t = float(np.sum(inv_f[strat]))
    p = float(omega._pair_sums(cls, strat, np.ones(len(sample)), len(u), inv_same, inv_f).sum())
    return t, p


def test_expected_eq1_is_sum_c_3_minus_c_over_2():
    """T^ and P^ are Horvitz-Thompson estimators, so E[Eq. (1)] = T - P = sum_s c_s (3 - c_s)/2
    exactly (enumeration of all 4C2 * 3C2 * 3C2 = 54 samples; every stratum needs m_k >= 2 for
    its within-stratum pairs to be samplable): negative once basins exceed 3."""
    stratum = np.array([0, 0, 0, 0, 1, 1, 1, 2, 2, 2])
    state = np.array([0, 0, 0, 0, 0, 1, 1, 2, 3, 3])     # basins c = 5, 2, 1, 2
    pop = np.bincount(stratum).astype(float)
    m = np.array([2, 2, 2])
    vals = [_ht_terms(s, stratum, state, pop, m.astype(float)) for s in _all_samples(stratum, m)]
    t_mean = np.mean([v[0] for v in vals])
    p_mean = np.mean([v[1] for v in vals])
    c = np.bincount(state)
    assert np.isclose(t_mean, c.sum(), rtol=1e-12)
    assert np.isclose(p_mean, np.sum(c * (c - 1) / 2), rtol=1e-12)
    assert np.isclose(t_mean - p_mean, np.sum(c * (3 - c) / 2), rtol=1e-12)
    assert np.sum(c * (3 - c) / 2) == 0.0 - 5 + 1 + 1 + 1   # = -2: Eq. (1) < 0 < D = 4 on average


def test_per_run_basin_estimate_is_unbiased_under_any_allocation():
    """E[c^] = c exactly for equal basins (c = 3) however the basins straddle strata sampled at
    fractions 2/5, 1/2, 2/3 — the property the estimator rests on; occupancy's pooled count of
    distinct states has no such guarantee."""
    stratum, state = _population()
    pop = np.bincount(stratum).astype(float)
    m = np.array([2, 2, 2])
    basins = []
    for s in _all_samples(stratum, m):
        u, cls = np.unique(state[s], return_inverse=True)
        out = omega.design_estimate(cls, stratum[s], pop, m, np.zeros(len(u), int), 1)
        basins.append(out.basin[0])
        assert np.isclose(out.first[0], pop.sum())         # T^ = sum N_k/m_k * m_k
    assert np.isclose(np.mean(basins), 3.0, rtol=1e-12)


def test_census_returns_the_count():
    stratum, state = _population()
    pop = np.bincount(stratum).astype(float)
    u, cls = np.unique(state, return_inverse=True)
    out = omega.design_estimate(cls, stratum, pop, pop.astype(int), np.zeros(4, int), 1)
    assert np.isclose(out.basin[0], 3.0) and np.isclose(out.est[0], 4.0)


def _strata_world(rng, n_states=1500, c=12, k=10):
    """Equal basins of c configurations, each spread over its home stratum and the neighbours;
    home strata Gaussian, so equal allocation gives sampling fractions spanning ~30x."""
    p = np.exp(-0.5 * ((np.arange(k) - 4.5) / 1.5) ** 2)
    home = rng.choice(k, size=n_states, p=p / p.sum())
    cfg_state = np.repeat(np.arange(n_states), c)
    cfg_stratum = np.clip(np.repeat(home, c) + rng.integers(-1, 2, n_states * c), 0, k - 1)
    return cfg_state, cfg_stratum


def test_equal_allocation_monte_carlo_unbiased_and_covers():
    rng = np.random.default_rng(3)
    cfg_state, cfg_stratum = _strata_world(rng)
    n_states = cfg_state.max() + 1
    pop = np.bincount(cfg_stratum).astype(float)
    m = np.minimum(60, pop).astype(int)
    assert pop.max() / pop.min() > 20
    ratio, covered, occ = [], [], []
    for _ in range(60):
        s = np.concatenate([rng.choice(np.nonzero(cfg_stratum == k)[0], m[k], replace=False)
                            for k in range(len(pop))])
        u, cls = np.unique(cfg_state[s], return_inverse=True)
        out = omega.design_estimate(cls, cfg_stratum[s], pop, m, np.zeros(len(u), int), 1)
        ratio.append(out.est[0] / n_states)
        covered.append(out.lo95[0] <= n_states <= out.hi95[0])
        occ.append(omega.occupancy_mle(len(s), len(u))[0] / n_states)
    assert abs(np.mean(ratio) - 1) < 0.05                 # measured 1.02
    assert np.std(ratio) < 0.15
    assert 0.85 <= np.mean(covered) <= 1.0                # nominal 95 %, measured 0.90
    assert np.mean(occ) < 0.7                             # the pooled occupancy MLE is biased here (0.57)


def test_unequal_basins_give_the_hill_number():
    """Basins 1, 4, 16 (x 100 states each) in one stratum sampled at 30 %: D^ -> (sum c)^2/sum c^2."""
    rng = np.random.default_rng(4)
    sizes = np.repeat([1, 4, 16], 100)
    cfg_state = np.repeat(np.arange(len(sizes)), sizes)
    pop = np.array([float(len(cfg_state))])
    m = np.array([int(0.3 * pop[0])])
    est = []
    for _ in range(40):
        s = rng.choice(len(cfg_state), m[0], replace=False)
        u, cls = np.unique(cfg_state[s], return_inverse=True)
        est.append(omega.design_estimate(cls, np.zeros(len(s), int), pop, m, np.zeros(len(u), int), 1).est[0])
    hill = sizes.sum() ** 2 / np.sum(sizes ** 2.0)
    assert abs(np.mean(est) / hill - 1) < 0.03
    assert hill < 0.6 * len(sizes)                  # D = 300


def test_ht_weighted_form_is_the_hill_bound_of_the_ht_terms():
    """run_weights="ht": D^ = T^^2/(T^ + 2 P^) with the Horvitz-Thompson T^, P^ of Eq. (1)."""
    rng = np.random.default_rng(5)
    cfg_state, cfg_stratum = _strata_world(rng, n_states=300, c=6)
    pop = np.bincount(cfg_stratum).astype(float)
    m = np.minimum(40, pop).astype(int)
    s = np.concatenate([rng.choice(np.nonzero(cfg_stratum == k)[0], m[k], replace=False) for k in range(len(pop))])
    t, p = _ht_terms(s, cfg_stratum, cfg_state, pop, m.astype(float))
    u, cls = np.unique(cfg_state[s], return_inverse=True)
    out = omega.design_estimate(cls, cfg_stratum[s], pop, m, np.zeros(len(u), int), 1, run_weights="ht")
    assert p > 0
    assert out.est[0] == pytest.approx(t * t / (t + 2 * p), rel=1e-12)


@pytest.mark.parametrize("m", [(3, 2, 2), (2, 3, 3), (5, 2, 2)])
def test_every_piece_is_exact_in_expectation_under_unequal_counts(m):
    """Unequal starts per stratum (an extended or planned campaign, m_k >= 2): enumerating every
    sample, E[T^] = T, E[P^] = P and E[c^] = c exactly, so the design weights N_k/m_k (inclusion
    probability m_k/N_k per configuration) need nothing but the per-stratum counts."""
    stratum, state = _population()
    pop = np.bincount(stratum).astype(float)
    m = np.array(m)
    t_all, p_all, c_all = [], [], []
    for s in _all_samples(stratum, m):
        t, p = _ht_terms(s, stratum, state, pop, m.astype(float))
        u, cls = np.unique(state[s], return_inverse=True)
        out = omega.design_estimate(cls, stratum[s], pop, m, np.zeros(len(u), int), 1)
        assert out.first[0] == pytest.approx(t, rel=1e-12)
        t_all.append(t)
        p_all.append(p)
        c_all.append(out.basin[0])
    c = np.bincount(state)
    assert np.mean(t_all) == pytest.approx(c.sum(), rel=1e-12)
    assert np.mean(p_all) == pytest.approx(np.sum(c * (c - 1) / 2), rel=1e-12)
    assert np.mean(c_all) == pytest.approx(3.0, rel=1e-12)


def test_unequal_allocation_of_a_synthetic_store_recovers_the_known_count(tmp_path):
    """A store sampled unequally (fractions 0.08 … 1 across strata, as a planned extension makes
    them), equal basins of 4 that straddle strata: estimate_omega's design estimate recovers the
    known number of states from the stored per-stratum counts alone (measured: total 0.999 of the
    truth, bins 0.75 … 1.16; the pooled occupancy MLE, blind to the design: 0.65)."""
    from rvlp_analysis import store as st_mod
    from rvlp_analysis import synthetic
    counts = {s: 10 * int(round(300 * np.exp(-0.5 * ((s - 300) / 16.0) ** 2))) + 200 for s in range(260, 341, 4)}
    svals = sorted(counts)
    strata = [(svals[i], svals[i + 2]) for i in range(0, len(svals) - 2, 3)]
    pops = [sum(counts[s] for s in svals if lo <= s <= hi) for lo, hi in strata]
    fractions = [0.08, 0.3, 0.08, 1.0, 0.08, 0.3, 0.08]
    n_per = [max(2, int(f * p)) for f, p in zip(fractions, pops)]
    path, populations, _, _ = synthetic.synthetic_campaign(str(tmp_path / "store.h5"), counts_by_s=counts,
                                                          strata=strata, n_per_stratum=n_per,
                                                          class_sizes=(4,), seed=22)
    store = st_mod.open_store(path)
    assert store.design.n_starts.tolist() == n_per and n_per[3] == pops[3]      # one stratum a census
    est = omega.estimate_omega(store, 0.5, n_boot=2)
    truth = np.histogram(populations[0.5].class_phi, bins=est.edges)[0]
    ok = np.isfinite(est.design) & (truth >= 20)
    assert ok.sum() >= 15
    assert est.design[ok].sum() == pytest.approx(truth[ok].sum(), rel=0.03)
    assert np.all(np.abs(est.design[ok] / truth[ok] - 1) < 0.3)
    assert est.occ[ok].sum() < 0.8 * truth[ok].sum()
