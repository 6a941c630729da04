"""The basin-size walk (rvlp_hpc.basins) on tiny lattices where every basin is enumerated."""
import itertools
from collections import deque

import numpy as np
import pytest

from rvlp_hpc.basins import (LookupBasin, Moves, WalkParams, basin_components, estimate_basin,
                             move_offsets, same_minimum, transport_distance)
from rvlp_hpc.basins.walk import _Chain, moved, relocated
from rvlp_hpc.errors import UserError
from rvlp_hpc.lattice import LatticeModel, Sampler
from rvlp_hpc.lattice.brute import brute_configurations, is_stable

TINY = LatticeModel(n=3, resolution=5, width=4)     # the paper's lattice, 3 disks: 1660 configurations
COARSE = LatticeModel(n=4, resolution=3, width=3)   # 342 configurations, S not connected by local moves


def census(model):
    sampler = Sampler(model)
    return sampler, sampler.unrank_many(np.arange(sampler.total, dtype=np.int64))


@pytest.fixture(scope="module")
def tiny():
    return census(TINY)


def test_transport_distance_is_the_cheapest_assignment():
    rng = np.random.default_rng(3)
    cols = 12
    for _ in range(30):
        a = np.column_stack([rng.integers(0, cols, 5), rng.integers(0, 8, 5)])
        b = np.column_stack([rng.integers(0, cols, 5), rng.integers(0, 8, 5)])

        def cost(p):
            di = np.abs(a[:, 0] - b[list(p), 0]) % cols
            return int((np.minimum(di, cols - di) + np.abs(a[:, 1] - b[list(p), 1])).sum())

        assert transport_distance(a, b, cols) == min(cost(p) for p in itertools.permutations(range(5)))
    # across the seam: column 0 and column cols - 1 are one site apart
    assert transport_distance(np.array([[0, 0]]), np.array([[cols - 1, 0]]), cols) == 1


def test_moves_are_symmetric_and_a_move_changes_the_distance_by_at_most_its_length():
    off = move_offsets(2)
    assert len(off) == 24 and {tuple(o) for o in off} == {tuple(-o) for o in off}
    rng = np.random.default_rng(0)
    x0 = np.array([[0, 0], [4, 0], [2, 3], [7, 5]])
    for _ in range(200):
        x = np.column_stack([rng.integers(0, 9, 4), rng.integers(0, 6, 4)])
        o = off[rng.integers(len(off))]
        y = moved(x, int(rng.integers(4)), o, 9)
        if y is not None:
            assert abs(transport_distance(y, x0, 9) - transport_distance(x, x0, 9)) <= abs(o).sum()


@pytest.mark.parametrize("kind", ["local", "relocate", "mixed"])
def test_the_walk_stays_in_the_stable_set(tiny, kind):
    """Every state a walk over all of S visits is stable by the independent brute-force rules, and
    the walk reaches every configuration (S of the 3-disk model is connected under both move sets)."""
    sampler, _ = tiny
    x0 = sampler.unrank(17)
    chain = _Chain(sampler, lambda r, s: True, x0)
    _, states, accepted = chain.walk(x0, np.inf, 30000, Moves(TINY, kind), np.random.default_rng(5))
    assert accepted > 3000
    seen = {s.tobytes(): s for s in states}
    assert all(is_stable([tuple(v) for v in s], TINY) for s in seen.values())
    assert len(seen) > 0.75 * sampler.total


def test_relocation_candidates_hold_every_resting_site():
    """C(others) contains every site where the moved disk leaves a stable configuration (found by
    trying every site with the brute-force rules), so no single-disk move to S is missed."""
    sampler, sites = census(COARSE)
    mv = Moves(COARSE)
    rng = np.random.default_rng(2)
    for r in rng.choice(len(sites), 40, replace=False):
        x = sites[r]
        for disk in range(COARSE.n):
            others = np.delete(x, disk, axis=0)
            cand = {tuple(c) for c in mv.candidates(others)}
            top = int(others[:, 1].max()) + COARSE.resolution + 1
            for i in range(COARSE.columns):
                for j in range(top + 1):
                    y = relocated(x, disk, (i, j), COARSE.columns)
                    if len({tuple(v) for v in y}) == COARSE.n and is_stable(y, COARSE):
                        assert (i, j) in cand


def _components_by_bfs(labels, kind, reach):
    """Independent: brute-force enumeration, neighbours by the brute-force stability rules (relocation:
    every site of the box tried)."""
    model = COARSE
    configs = brute_configurations(model)
    key = {tuple(map(tuple, c)): k for k, c in enumerate(configs)}
    lab = {k: labels(c) for k, c in enumerate(configs)}
    comp = -np.ones(len(configs), int)
    n_comp = 0
    off = move_offsets(reach)
    if kind == "relocate":
        off = np.array([(i, j) for i in range(model.columns) for j in range(-12, 13)])
    for s in range(len(configs)):
        if comp[s] >= 0:
            continue
        comp[s] = n_comp
        queue = deque([s])
        while queue:
            u = queue.popleft()
            for d in range(model.n):
                for o in off:
                    y = moved(configs[u], d, o, model.columns)
                    if y is None or len({tuple(v) for v in y}) < model.n or not is_stable(y, model):
                        continue
                    v = key[tuple(map(tuple, y))]
                    if lab[v] == lab[u] and comp[v] < 0:
                        comp[v] = n_comp
                        queue.append(v)
        n_comp += 1
    return configs, comp


def height_label(c):
    """A synthetic 'minimum' of a configuration: its height sum in blocks of three."""
    return int(np.asarray(c)[:, 1].sum()) // 4


@pytest.mark.parametrize("kind,reach", [("local", 1), ("local", 2), ("relocate", 1)])
def test_basin_components_equal_a_brute_force_flood_fill(kind, reach):
    sampler, sites = census(COARSE)
    labels = np.array([height_label(s) for s in sites])
    comp = basin_components(sites, labels, sampler, kind, reach)
    configs, ref = _components_by_bfs(height_label, kind, reach)
    ranks = [sampler.rank(c) for c in configs]
    # the same partition: a bijection between component ids
    pairs = {(int(comp[r]), int(ref[k])) for k, r in enumerate(ranks)}
    assert len(pairs) == len(set(comp)) == len(set(ref))
    assert len(set(ref)) > len(set(labels))        # some synthetic basins are disconnected


def test_walk_estimate_within_its_error_bar(tiny):
    """ĉ against the exact size of the start's component for eight synthetic basins of 2–1200
    configurations (fixed seeds); a basin of one configuration comes out exactly."""
    sampler, sites = tiny
    labels = np.array([height_label(s) for s in sites])
    comp = basin_components(sites, labels, sampler)
    size = np.bincount(comp)
    params = WalkParams(steps=2000)
    order = np.argsort(size)
    chosen = order[np.linspace(np.searchsorted(size[order], 2), len(order) - 1, 8).astype(int)]
    covered = []
    for cid in chosen:
        x0 = int(np.nonzero(comp == cid)[0][0])
        est = estimate_basin(sites[x0], sampler, LookupBasin(labels, labels[x0]), params,
                             np.random.default_rng(int(cid)))
        assert est.converged and not est.enumerated
        assert est.evaluations <= sampler.total          # cached: each configuration tested once
        lo, hi = est.interval
        covered.append(lo <= size[cid] <= hi)
        assert abs(est.log_size - np.log(size[cid])) < 4 * est.log_size_err + 1e-12, (size[cid], est)
    assert np.mean(covered) >= 0.8, covered
    alone = labels.copy()
    alone[123] = -1                                 # a basin of one configuration
    est = estimate_basin(sites[123], sampler, LookupBasin(alone, -1), params)
    assert est.size == 1.0 and est.log_size_err == 0.0 and len(est.levels) == 1


def test_flood_fill_is_exact_and_respects_its_budget(tiny):
    sampler, sites = tiny
    labels = np.array([height_label(s) for s in sites])
    comp = basin_components(sites, labels, sampler)
    size = np.bincount(comp)
    for cid in np.argsort(size)[::-15]:
        x0 = int(np.nonzero(comp == cid)[0][0])
        est = estimate_basin(sites[x0], sampler, LookupBasin(labels, labels[x0]),
                             WalkParams(enumerate_up_to=10 ** 6))
        assert est.enumerated and est.size == size[cid] and est.log_size_err == 0
    big = int(np.argmax(size))
    x0 = int(np.nonzero(comp == big)[0][0])
    oracle = LookupBasin(labels, labels[x0])
    est = estimate_basin(sites[x0], sampler, oracle, WalkParams(enumerate_up_to=50, steps=400, replicas=2))
    assert not est.enumerated and oracle.sedimentations == est.evaluations


def test_walk_counts_the_whole_lattice_model(tiny):
    """With every configuration 'in the basin' the walk estimates Omega_L itself (1660)."""
    sampler, sites = tiny
    for r in (900,):
        e = estimate_basin(sites[r], sampler, lambda q, s: True, WalkParams(steps=3000),
                           np.random.default_rng(r))
        lo, hi = e.interval
        assert lo <= sampler.total <= hi and e.log_size_err < 0.4, e


def test_same_minimum_is_the_dedup_definition():
    from rvlp_analysis.dedup import same_state
    rng = np.random.default_rng(1)
    a = np.column_stack([rng.uniform(0, 4, 6), rng.uniform(0.5, 3, 6)])
    for step in (0.2 - 1e-7, 0.2 + 1e-7, 0.1, 0.3):
        for direction in ((1, 0), (0, 1), (0.6, 0.8)):
            b = a.copy()
            b[2] += step * np.array(direction)
            assert same_minimum(a, b, 4.0) == same_state(a, b, 4.0)
    seam = np.array([[0.02, 0.5]]), np.array([[3.90, 0.5]]), np.array([[3.80, 0.5]])
    assert same_minimum(seam[0], seam[1], 4.0) and not same_minimum(seam[0], seam[2], 4.0)


def test_bad_parameters_are_refused():
    for bad in (dict(moves="swap"), dict(reach=0), dict(replicas=0), dict(enumerate_up_to=-1), dict(steps=10), dict(target=1.0), dict(pilot=0), dict(batches=1),
                dict(steps=50, batches=20)):
        with pytest.raises(UserError):
            WalkParams(**bad)
    sampler = Sampler(TINY)
    with pytest.raises(UserError, match="not a stable"):
        estimate_basin(np.array([[0, 0], [1, 0], [2, 4]]), sampler, lambda r, s: True)


def test_soft_restraint_counts_a_basin_of_several_pieces(tiny):
    """A basin in 11 pieces under the moves: the hard walk counts the start's piece only, the walk
    that may leave the basin (weight e^-lambda outside) counts the whole basin within the ball."""
    from rvlp_hpc.basins import estimate_basin_soft
    sampler, sites = tiny
    labels = np.array([height_label(s) for s in sites])
    comp = basin_components(sites, labels, sampler)
    sizes = np.bincount(labels)
    pieces = np.array([len(np.unique(comp[labels == b])) for b in range(len(sizes))])
    b = int(np.argmax(pieces * (sizes > 100)))
    members = np.nonzero(labels == b)[0]
    x0 = int(members[0])
    radius = max(transport_distance(sites[r], sites[x0], TINY.columns) for r in members)
    assert pieces[b] >= 5
    oracle = LookupBasin(labels, b)
    soft = estimate_basin_soft(sites[x0], sampler, oracle, radius, WalkParams(steps=2000),
                               np.random.default_rng(4))
    lo, hi = soft.interval
    assert lo <= sizes[b] <= hi, soft
    assert 0.2 < soft.fraction < 0.8                          # lambda tuned to p ~ 1/2
    # the tunnelling part alone, b/s, against the exact ratio (the ball's ladder carries most of the error)
    ball = sum(transport_distance(x, sites[x0], TINY.columns) <= radius for x in sites)
    ratio = np.mean(soft.replica_log_sizes) - soft.log_ball
    assert abs(ratio - np.log(sizes[b] / ball)) < 0.3, (ratio, np.log(sizes[b] / ball))
    hard = estimate_basin(sites[x0], sampler, oracle, WalkParams(enumerate_up_to=10 ** 6))
    assert hard.enumerated and hard.size == np.bincount(comp)[comp[x0]] < sizes[b]
    assert not hard.interval[0] <= sizes[b] <= hard.interval[1]


def test_soft_restraint_reports_a_walk_that_never_crosses(tiny):
    """A basin of one configuration in a ball of ~1660: with one short tuning walk the production
    walks never leave it (p = 1), and the estimator gives no number with the reason, never a silent
    ĉ = ŝ (p = 0, lost outside, takes the same branch)."""
    from rvlp_hpc.basins import estimate_basin_soft
    sampler, sites = tiny
    alone = np.zeros(len(sites), int)
    alone[700] = 1
    est = estimate_basin_soft(sites[700], sampler, LookupBasin(alone, 1), 30,
                              WalkParams(steps=200, batches=5, replicas=2), np.random.default_rng(0),
                              tunings=1)
    assert np.isnan(est.size) and "never left the basin (p = 1)" in est.reason and est.fraction == 1.0
    assert np.isnan(est.interval[0])
