"""Deduplication: the definition, and exact agreement of the fast search with brute force."""
import numpy as np
import pytest

from rvlp_analysis import dedup, synthetic
from rvlp_analysis.errors import AnalysisError

W, D = 4.0, dedup.DELTA
EPS = 1e-7


def _move(p, k, vec):
    q = p.copy()
    q[k, 0] = np.mod(q[k, 0] + vec[0], W)
    q[k, 1] += vec[1]
    return q


def test_definition_at_tolerance_and_on_the_seam():
    rng = np.random.default_rng(0)
    a = synthetic.ballistic_packings(1, rng=rng)[0]
    a[0, 0] = 0.02                                # a disk at the periodic seam
    for theta in np.linspace(0, 2 * np.pi, 9):
        u = np.array([np.cos(theta), np.sin(theta)])
        assert dedup.same_state(a, _move(a, 0, (D - EPS) * u))
        assert not dedup.same_state(a, _move(a, 0, (D + EPS) * u))
    # across the seam: x = 0.02 moved to 3.90 (periodic distance 0.12) is the same state
    b = a.copy()
    b[0, 0] = 3.90
    assert dedup.same_state(a, b)
    b[0, 0] = 3.80                                # periodic distance 0.22 > delta
    assert not dedup.same_state(a, b)


def _planted(rng, n_base=40, copies=4):
    """Base packings plus copies with one disk displaced by delta -/+ eps (some across the seam)
    and copies with every disk displaced by < delta/2."""
    base = synthetic.ballistic_packings(n_base, rng=rng)
    base[: n_base // 2, 0, 0] = rng.uniform(0, 0.05, n_base // 2)     # disks sitting on the seam
    out, expect_same = [], []
    for b, p in enumerate(base):
        out.append(p)
        expect_same.append((b, b))
        for c in range(copies):
            theta = rng.uniform(0, 2 * np.pi)
            u = np.array([np.cos(theta), np.sin(theta)])
            if b < n_base // 2:
                u = np.array([-1.0, 0.0]) if c % 2 == 0 else u    # push the seam disk across
            r = D - EPS if c % 2 == 0 else D + EPS
            out.append(_move(p, 0, r * u))
            expect_same.append((b, b if r < D else -1))
        out.append(synthetic.jitter(p, 0.45 * D, W, rng))
        expect_same.append((b, b))
    return np.array(out), expect_same


def test_fast_equals_brute_force_with_planted_near_duplicates():
    rng = np.random.default_rng(1)
    pos, _ = _planted(rng)
    pos = pos[rng.permutation(len(pos))]
    fast = dedup.deduplicate(pos, W)
    brute = dedup.brute_force(pos, W)
    assert np.array_equal(fast.labels, brute.labels)
    assert np.array_equal(fast.edges, brute.edges)
    assert fast.n_irregular < len(pos) // 2     # most go through the hashed search
    # and with the definition applied pair by pair (independent code path), components by union-find
    assert np.array_equal(fast.labels, _components_by_definition(pos))
    assert 40 <= fast.n_states < len(pos)


def _components_by_definition(pos):
    n = len(pos)
    parent = list(range(n))

    def find(i):
        while parent[i] != i:
            i = parent[i]
        return i
    for i in range(n):
        for j in range(i + 1, n):
            if dedup.same_state(pos[i], pos[j], W, D):
                parent[find(j)] = find(i)
    roots = [find(i) for i in range(n)]
    first = {}
    return np.array([first.setdefault(r, len(first)) for r in roots])


def test_non_transitive_chain_is_one_component():
    rng = np.random.default_rng(2)
    a = synthetic.ballistic_packings(1, rng=rng)[0]
    step = np.array([0.6 * D, 0.0])
    b = _move(a, 3, step)
    c = _move(b, 3, step)                         # |a - c| = 1.2 delta: a !~ c, but a ~ b ~ c
    assert dedup.same_state(a, b) and dedup.same_state(b, c) and not dedup.same_state(a, c)
    other = synthetic.ballistic_packings(1, rng=rng)[0]
    pos = np.array([c, other, a, b])
    for res in (dedup.deduplicate(pos, W), dedup.brute_force(pos, W)):
        assert res.n_states == 2
        assert res.labels.tolist() == [0, 1, 0, 0]


def test_irregular_configurations_fall_back_to_exact_comparison():
    rng = np.random.default_rng(3)
    pos, _ = _planted(rng, n_base=12, copies=2)
    junk = np.stack([rng.uniform(0, W, (30, 20)), rng.uniform(0.5, 2.0, (30, 20))], axis=-1)
    junk = np.concatenate([junk, synthetic.jitter(junk[:10], 0.4 * D, W, rng)])
    pos = np.concatenate([pos, junk])[rng.permutation(len(pos) + len(junk))]
    fast = dedup.deduplicate(pos, W)
    brute = dedup.brute_force(pos, W)
    assert fast.n_irregular > 0
    assert np.array_equal(fast.labels, brute.labels)


@pytest.mark.parametrize("seed", [4, 5])
def test_random_sets_with_multiplicities(seed):
    rng = np.random.default_rng(seed)
    base = synthetic.ballistic_packings(150, rng=rng)
    idx = rng.integers(0, 150, 500)
    pos = synthetic.jitter(base[idx], 0.45 * D, W, rng)
    fast = dedup.deduplicate(pos, W, hash_dims=3)
    brute = dedup.brute_force(pos, W)
    assert np.array_equal(fast.labels, brute.labels)
    assert fast.n_states == len(np.unique(idx))


def test_bad_input():
    with pytest.raises(AnalysisError, match="shape"):
        dedup.deduplicate(np.zeros((3, 20)))
    with pytest.raises(AnalysisError, match="NaN"):
        dedup.deduplicate(np.full((2, 20, 2), np.nan))
    assert dedup.deduplicate(np.zeros((0, 20, 2))).n_states == 0


def test_greedy_linkage_splits_chains_and_matches_brute_force():
    rng = np.random.default_rng(6)
    a = synthetic.ballistic_packings(1, rng=rng)[0]
    step = np.array([0.6 * D, 0.0])
    b = _move(a, 3, step)
    c = _move(b, 3, step)
    other = synthetic.ballistic_packings(1, rng=rng)[0]
    pos = np.array([c, other, a, b])
    for res in (dedup.deduplicate(pos, W, linkage="greedy"), dedup.brute_force(pos, W, linkage="greedy")):
        # c and a are representatives (a !~ c); b joins the first representative in index order, c
        assert res.labels.tolist() == [0, 1, 2, 0] and res.n_states == 3
    # a continuous family (one disk translated in steps of 0.3 delta over 3 delta): one connected
    # component, but several representatives, each member within tolerance of its representative
    fam = np.array([_move(a, 5, (0.3 * D * k, 0.0)) for k in range(11)])
    single = dedup.deduplicate(fam, W)
    greedy = dedup.deduplicate(fam, W, linkage="greedy")
    assert single.n_states == 1 and greedy.n_states == 3     # reps at 0, 1.2, 2.4 delta
    assert greedy.labels.tolist() == [0] * 4 + [1] * 4 + [2] * 3
    pos, _ = _planted(np.random.default_rng(7), n_base=30, copies=4)
    pos = np.concatenate([pos, fam])
    fast = dedup.deduplicate(pos, W, linkage="greedy")
    brute = dedup.brute_force(pos, W, linkage="greedy")
    assert np.array_equal(fast.labels, brute.labels)
    reps = [np.nonzero(fast.labels == k)[0][0] for k in range(fast.n_states)]
    for i, lab in enumerate(fast.labels):
        assert dedup.same_state(pos[i], pos[reps[lab]], W, D)
    for x in range(len(reps)):
        for y in range(x + 1, len(reps)):
            assert not dedup.same_state(pos[reps[x]], pos[reps[y]], W, D)
    with pytest.raises(AnalysisError, match="linkage"):
        dedup.deduplicate(pos[:3], W, linkage="complete")


def _translated_families(rng, n_base=30, width=W):
    """Base packings (half of them with a disk on the periodic seam) and whole-configuration x
    translates by +-(delta - eps) (the same state), +-(delta + eps), 1.5 delta, 3 delta (not), all
    wrapped across the seam, plus jittered copies: the near-x-translates of real DEM stores."""
    base = synthetic.ballistic_packings(n_base, width=width, rng=rng)
    base[: n_base // 2, 0, 0] = rng.uniform(0, 0.05, n_base // 2)
    out = []
    for p in base:
        out.append(p)
        for t in (D - EPS, -(D - EPS), D + EPS, -(D + EPS), 1.5 * D, 3 * D):
            q = p.copy()
            q[:, 0] = np.mod(q[:, 0] + t, width)
            out.append(q)
        out.append(synthetic.jitter(p, 0.45 * D, width, rng))
    return np.array(out)


def test_x_translates_at_delta_pm_eps_across_the_seam():
    rng = np.random.default_rng(8)
    pos = _translated_families(rng)
    for k in range(0, len(pos), 8):                 # the definition on the planted translates
        assert dedup.same_state(pos[k], pos[k + 1]) and dedup.same_state(pos[k], pos[k + 2])
        assert not dedup.same_state(pos[k], pos[k + 3]) and not dedup.same_state(pos[k], pos[k + 4])
    pos = pos[rng.permutation(len(pos))]
    brute = dedup.brute_force(pos, W)
    for xa in (0, 1, 2):
        for link in ("single", "greedy"):
            fast = dedup.deduplicate(pos, W, x_anchors=xa, linkage=link)
            ref = brute if link == "single" else dedup.brute_force(pos, W, linkage=link)
            assert np.array_equal(fast.edges, brute.edges)
            assert np.array_equal(fast.labels, ref.labels)
    assert len(brute.edges) >= 2 * 30


@pytest.mark.parametrize("width", [4.0, 4.1])
def test_cell_bitsets_keep_every_edge_and_reject_translates(width):
    """The bitset test is a necessary condition: it keeps every pair of the brute-force edge set
    (planted delta - eps translates across the seam, also for a width that is not a multiple of
    delta), and it rejects most translates by 3 delta, which sorted heights cannot see."""
    rng = np.random.default_rng(9)
    pos = _translated_families(rng, width=width)
    p = dedup._check(pos, width, D)
    brute = dedup.brute_force(pos, width)
    cells = dedup.CellBitsets(p, width, D)
    assert cells.ok
    ki, kj = cells.filter(brute.edges[:, 0], brute.edges[:, 1])
    assert len(ki) == len(brute.edges)
    i, j = np.triu_indices(len(p), k=1)
    fi, fj = cells.filter(i, j)
    kept = set(zip(fi.tolist(), fj.tolist()))
    assert set(map(tuple, brute.edges.tolist())) <= kept
    far = np.arange(0, len(p), 8)                   # base vs its 3 delta translate
    ti, tj = cells.filter(far, far + 6)
    assert len(ti) <= 0.1 * len(far)
    assert np.array_equal(dedup.deduplicate(pos, width).labels, brute.labels)


def test_anchor_groups_cover_every_edge():
    """Every verified pair shares an x-anchor group (the partition is a superset), 1 and 2 anchors."""
    rng = np.random.default_rng(10)
    pos = _translated_families(rng)
    p = dedup._check(pos, W, D)
    brute = dedup.brute_force(pos, W)
    sig = dedup.signature(p)
    for xa in (1, 2):
        groups = dedup._anchor_groups(p, sig, W, D, xa)
        assert len(groups) > 4
        member = [set() for _ in range(len(p))]
        for g, grp in enumerate(groups):
            for c in grp:
                member[c].add(g)
        for a, b in brute.edges:
            assert member[a] & member[b]
