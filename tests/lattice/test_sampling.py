"""Exact ranking/unranking, stratified unranking, uniformity (chi-square with demonstrated power)."""
import numpy as np
import pytest
from scipy import stats

from rvlp_hpc.errors import UserError
from rvlp_hpc.lattice import LatticeModel, Sampler, count
from rvlp_hpc.lattice.brute import enumerate_stable, is_stable
from rvlp_hpc.lattice.sampling import distinct_uniform_ints, sample_starts, uniform_int


def key(sites):
    return tuple(map(tuple, np.asarray(sites).tolist()))


@pytest.mark.parametrize("model", [LatticeModel(n=3), LatticeModel(n=3, resolution=6),
                                   LatticeModel(n=4, resolution=3, width=3),
                                   LatticeModel(n=3, width=2, floor_rows=3)],
                         ids=lambda m: f"n{m.n}K{m.resolution}w{m.width}f{m.floor_rows}")
def test_unrank_is_a_bijection_onto_the_brute_force_set(model, engine):
    s = Sampler(model, engine=engine)
    confs = [s.unrank(r) for r in range(s.total)]
    assert len({key(c) for c in confs}) == s.total
    assert {key(c) for c in confs} == {key(sorted(c, key=lambda t: (t[1], t[0])))
                                       for c in enumerate_stable(model)}
    assert all(is_stable(c, model) for c in confs)
    assert all(s.rank(c) == r for r, c in enumerate(confs))
    for c in confs:  # sorted by (j, i) as the contract says
        assert key(c) == key(sorted(key(c), key=lambda t: (t[1], t[0])))


def test_stratified_unrank_in_each_height_sum(engine):
    m = LatticeModel(n=4)
    s = Sampler(m, engine=engine)
    h = count(m).as_dict()
    seen = set()
    for hs, c in h.items():
        assert s.count_height_sum(hs) == c
        confs = [s.unrank_in_height_sum(hs, r) for r in range(c)]
        assert all(int(x[:, 1].sum()) == hs for x in confs)
        assert all(s.rank_in_height_sum(x) == r for r, x in enumerate(confs))
        seen |= {key(x) for x in confs}
    assert len(seen) == s.total
    assert s.count_height_sum(10**6) == 0


def test_large_ranks_n20(engine):
    m = LatticeModel(n=20)
    s = Sampler(m, engine=engine)
    assert s.total == 944783200
    for r in (0, 1, 12345678, s.total // 2, s.total - 1):
        c = s.unrank(r)
        assert c.shape == (20, 2) and is_stable(c, m) and s.rank(c) == r


def test_rank_rejects_unstable_and_malformed(engine):
    m = LatticeModel(n=3)
    s = Sampler(m, engine=engine)
    with pytest.raises(UserError, match="not stable"):
        s.rank(np.array([[0, 0], [10, 0], [3, 9]]))       # floating disk
    with pytest.raises(UserError):
        s.rank(np.array([[0, 0], [1, 0], [10, 0]]))        # overlap
    with pytest.raises(UserError):
        s.rank(np.array([[0, 0], [10, 0]]))                # wrong n
    with pytest.raises(UserError):
        s.unrank(s.total)


def _chi2_pvalue(draws, population):
    obs = np.bincount(draws, minlength=population)
    return stats.chisquare(obs).pvalue


def test_chi_square_uniformity_and_its_power():
    m = LatticeModel(n=3)
    s = Sampler(m)
    rng = np.random.default_rng(12345)
    keys = {key(s.unrank(r)): r for r in range(s.total)}
    draws = [keys[key(s.unrank(uniform_int(rng, s.total)))] for _ in range(40 * s.total)]
    assert _chi2_pvalue(np.array(draws), s.total) > 1e-3
    # power: a sampler biased towards low S (weight 1 + S/20 inverted) is rejected
    weights = np.array([1.0 / (1 + 0.1 * s.unrank(r)[:, 1].sum()) for r in range(s.total)])
    biased = rng.choice(s.total, size=40 * s.total, p=weights / weights.sum())
    assert _chi2_pvalue(biased, s.total) < 1e-6
    # and so is one that drops 2% of the configurations
    holes = rng.choice(s.total, size=40 * s.total)
    holes = holes[holes % 50 != 0]
    assert _chi2_pvalue(holes, s.total) < 1e-6


def test_sample_starts_window_and_without_replacement():
    m = LatticeModel(n=8)
    h = count(m)
    lo, hi = float(h.phi[-1]), float(h.phi[0])
    mid = 0.5 * (lo + hi)
    _s, sites, ranks, design = sample_starts(m, 200, seed=3, phi_min=mid, phi_max=hi)
    assert len(set(ranks)) == 200
    assert all(m.phi(int(c[:, 1].sum())) >= mid for c in sites)
    pop = sum(c for sv, c in h.as_dict().items() if m.phi(sv) >= mid)
    assert design["population"] == [pop]
    again = sample_starts(m, 200, seed=3, phi_min=mid, phi_max=hi)[2]
    assert again == ranks                                  # reproducible from the seed
    with pytest.raises(UserError, match="exceeds"):
        sample_starts(LatticeModel(n=2), 441, seed=0)
    with pytest.raises(UserError, match="empty phi window"):
        sample_starts(m, 1, seed=0, phi_min=0.6, phi_max=0.5)
    with pytest.raises(UserError, match="no stable configuration"):
        sample_starts(m, 1, seed=0, phi_min=0.95, phi_max=0.99)


def test_big_uniform_ints_are_uniform_and_in_range():
    rng = np.random.default_rng(1)
    bound = 3 * 2**70 + 5
    xs = [uniform_int(rng, bound) for _ in range(4000)]
    assert all(0 <= x < bound for x in xs)
    # top bits uniform over [0, 3): chi-square on the leading "digit"
    assert stats.chisquare(np.bincount([x // 2**70 for x in xs], minlength=4)[:3]).pvalue > 1e-3
    d = distinct_uniform_ints(rng, 10, 10)
    assert d == list(range(10))
    assert len(set(distinct_uniform_ints(rng, 2**80, 500))) == 500


def test_n20_samples_follow_the_exact_distributions():
    """Chi-square of unranked samples (N = 20) against exact probabilities from the counts: the
    height sum S (Ω_L(S)/total) and the occupation of row 0 (from the 1-row prefix subtrees)."""
    from rvlp_hpc.lattice import count_subtree, prefixes
    m = LatticeModel(n=20)
    s = Sampler(m)
    h = count(m)
    rng = np.random.default_rng(77)
    n_draw = 40_000

    def s_pvalue(confs):
        hs = confs[:, :, 1].sum(axis=1)
        p = np.array([float(c) for c in h.count]) / h.total
        # bins of S with expected count >= 20, the tails merged
        edges = [0]
        acc = 0.0
        for i, q in enumerate(p):
            acc += q
            if acc * n_draw >= 20:
                edges.append(i + 1)
                acc = 0.0
        edges[-1] = len(p)
        idx = np.searchsorted(h.height_sum, hs)
        obs = np.add.reduceat(np.bincount(idx, minlength=len(p)), edges[:-1])
        exp = np.add.reduceat(p, edges[:-1]) * n_draw
        return stats.chisquare(obs, exp).pvalue

    uniform = s.unrank_many(rng.integers(0, s.total, n_draw))
    assert s_pvalue(uniform) > 1e-3
    # power 1: a sampler tilted by 10 % per standard deviation of S (rejection) is rejected
    more = s.unrank_many(rng.integers(0, s.total, 3 * n_draw))
    z = more[:, :, 1].sum(axis=1).astype(float)
    z = np.clip((z - z.mean()) / z.std(), -3, 3)
    tilted = more[rng.random(len(z)) < (1 + 0.1 * z) / 1.3][:n_draw]
    assert len(tilted) == n_draw and s_pvalue(tilted) < 1e-6
    # power 2: the classic stratification bug (S uniform over its support, then uniform in S)
    sv = rng.choice(h.height_sum, n_draw)
    wrong = np.stack([s.unrank_in_height_sum(int(v), int(rng.integers(0, s.count_height_sum(v))))
                      for v in sv[:2000]])
    assert s_pvalue(np.concatenate([wrong, uniform[2000:]])) < 1e-6

    # row 0: number of disks, exact probabilities from the subtrees of the 1-row prefixes
    exp = np.zeros(m.width + 1)
    for p in prefixes(m, 1):
        exp[bin(p.rows[0]).count("1")] += count_subtree(m, p).total
    exp = exp / h.total
    obs = np.bincount((uniform[:, :, 1] == 0).sum(axis=1), minlength=m.width + 1)
    keep = exp * n_draw >= 5
    assert stats.chisquare(obs[keep], exp[keep] / exp[keep].sum() * obs[keep].sum()).pvalue > 1e-3
