"""The sampling design: strata, exact uniform draws without replacement, stable start ids."""
import math

import numpy as np
import pytest

from rvlp_hpc.lattice.sampling import make_strata, start_order, stratum_draws, uniform_int


def test_strata_partition_the_support_and_sum_the_populations():
    hs = [3, 4, 5, 7, 8, 12]
    counts = [1, 10, 100, 1000, 10 ** 30, 5]
    strata = make_strata(hs, counts, 3)
    # equal-width bins of [3, 12] (10 values): [3, 5], [6, 8], [9, 12]
    assert strata == [(3, 5, 111), (6, 8, 1000 + 10 ** 30), (9, 12, 5)]
    assert sum(p for _, _, p in strata) == sum(counts)      # exact, beyond float precision
    # more strata than S values: one stratum per S, empty S values dropped
    fine = make_strata(hs, counts, 50)
    assert [(lo, hi) for lo, hi, _ in fine] == [(s, s) for s in hs]
    assert [p for _, _, p in fine] == counts


def test_draws_without_replacement_and_prefix_stable():
    a = stratum_draws(11, 2, 1000, 50)
    assert len(set(a)) == 50 and all(0 <= r < 1000 for r in a)
    assert stratum_draws(11, 2, 1000, 80)[:50] == a              # more starts only append
    assert stratum_draws(11, 3, 1000, 50) != a                   # each stratum its own stream
    assert stratum_draws(12, 2, 1000, 50) != a
    assert sorted(stratum_draws(5, 0, 7, 7)) == list(range(7))   # the whole population
    with pytest.raises(ValueError):
        stratum_draws(5, 0, 7, 8)


def test_draws_are_uniform():
    # P(r in sample of 3 from 7) = 3/7 for every r; 4000 independent samples (seeds)
    n, pop, k = 4000, 7, 3
    freq = np.zeros(pop)
    for seed in range(n):
        for r in stratum_draws(seed, 0, pop, k):
            freq[r] += 1
    expected = n * k / pop
    chi2 = float(np.sum((freq - expected) ** 2 / expected))
    assert chi2 < 22.5          # chi-square, 6 dof: P(chi2 > 22.5) ~ 1e-3
    # and the first draw alone is uniform
    first = np.bincount([stratum_draws(s, 1, pop, 1)[0] for s in range(n)], minlength=pop)
    assert float(np.sum((first - n / pop) ** 2 / (n / pop))) < 22.5


def test_uniform_int_big_integers():
    rng = np.random.default_rng(3)
    big = 3 * 2 ** 100 + 1
    xs = [uniform_int(rng, big) for _ in range(2000)]
    assert all(0 <= x < big for x in xs)
    # the top third of the range [2^101, 3*2^100] is hit ~1/3 of the time
    top = sum(x >= 2 * 2 ** 100 for x in xs) / len(xs)
    assert abs(top - 1 / 3) < 4 * math.sqrt(2 / 9 / len(xs))


def test_start_ids_only_append_when_extended():
    small, big = start_order([3, 1, 3]), start_order([5, 1, 4])
    assert small == [(0, 0), (0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 2)]
    assert big[:len(small)] == small and len(big) == 10
