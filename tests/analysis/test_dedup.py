"""Deduplication: the definition, and exact agreement of the fast search with brute force."""
import numpy as np
import pytest

from rvlp_analysis import dedup, heightgrid, synthetic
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
    fast = dedup.deduplicate(pos, W, edges=True)
    brute = dedup.brute_force(pos, W)
    assert np.array_equal(fast.labels, brute.labels)
    assert np.array_equal(fast.edges, brute.edges)
    assert fast.n_irregular < len(pos) // 2     # most go through the hashed search
    free = dedup.deduplicate(pos, W)            # the edge-free search: same labels, no edges
    assert free.edges is None and np.array_equal(free.labels, brute.labels)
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
            fast = dedup.deduplicate(pos, W, x_anchors=xa, linkage=link, edges=True)
            ref = brute if link == "single" else dedup.brute_force(pos, W, linkage=link)
            assert np.array_equal(fast.edges, brute.edges)
            assert np.array_equal(fast.labels, ref.labels)
            assert np.array_equal(dedup.deduplicate(pos, W, linkage=link).labels, ref.labels)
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


# ---------------------------------------------------------------------------------------------
# The edge-free searches (default of `deduplicate`): greedy in blocks, single linkage by clusters
# ---------------------------------------------------------------------------------------------

def _reference(pos, width=W):
    """Labels of both linkages from the all-pairs brute-force edge set (one brute force)."""
    e = dedup.brute_force(pos, width).edges
    return {"greedy": dedup._greedy(len(pos), e), "single": dedup._components(len(pos), e)}


def _assert_both_linkages(pos, ref, width=W):
    for link in ("greedy", "single"):
        res = dedup.deduplicate(pos, width, linkage=link)
        assert res.edges is None and res.linkage == link
        assert res.n_states == ref[link][1], link
        assert np.array_equal(res.labels, ref[link][0]), link
    # both paths of step 3 of the single linkage on every set: every cluster "big" (members within
    # 2 delta of the other rep) and every cluster "small" (direct query among the non-reps); step 3b
    # in one block of members and in blocks of 7 (a pair found from both member sets, once)
    for small, block in ((0, 1 << 14), (10 ** 9, 1 << 14), (0, 7)):
        s = dedup._Search(dedup._check(pos, width, D), width, D, 6)
        labels, k, reps = dedup._greedy_fast(s)
        lab, k = dedup._single_fast(s, labels, k, reps, small=small, member_block=block)
        assert k == ref["single"][1] and np.array_equal(lab, ref["single"][0]), (small, block)


def _crystal(width=W):
    """Triangular crystal of 20 disks (5 rows of 4, touching): x period 1 D, the state that real
    DEM stores reach at a continuum of x offsets."""
    r, c = np.divmod(np.arange(20), 4)
    return np.stack([np.mod(c + 0.5 * (r % 2), width), 0.5 + r * np.sqrt(3) / 2], axis=1)


def _crystal_family(rng, n, width=W, jitter=0.02):
    """n copies of the crystal (and of a variant with its top disk moved by 0.5 D) at uniform
    random x offsets, wrapped across the seam, each disk jittered by < `jitter` D."""
    base = _crystal(width)
    var = base.copy()
    var[-1, 0] = np.mod(var[-1, 0] + 0.5, width)
    src = np.where((np.arange(n) % 3 == 2)[:, None, None], var[None], base[None])
    out = src.copy()
    out[..., 0] = np.mod(out[..., 0] + rng.uniform(0, width, n)[:, None], width)
    return synthetic.jitter(out, jitter, width, rng)


def test_edge_free_on_planted_chains_and_crystal_translates():
    """Planted near-duplicates, non-transitive chains and crystal translates (periodic seam
    included), shuffled: both edge-free linkages = the brute-force edge set's labels."""
    rng = np.random.default_rng(11)
    planted, _ = _planted(rng, n_base=20, copies=3)
    a = synthetic.ballistic_packings(1, rng=rng)[0]
    chain = np.array([_move(a, 4, (0.55 * D * k, 0.0)) for k in range(25)])     # 25 x 0.55 delta
    fam = _crystal_family(rng, 200)
    assert np.any(fam[..., 0] < 0.05) and np.any(fam[..., 0] > W - 0.05)
    pos = np.concatenate([planted, chain, fam])
    pos = pos[rng.permutation(len(pos))]
    ref = _reference(pos)
    _assert_both_linkages(pos, ref)
    assert ref["greedy"][1] > ref["single"][1] + 10        # chains and translates split by greedy


def test_crystal_at_a_continuum_of_offsets_one_component_several_reps():
    rng = np.random.default_rng(12)
    fam = _crystal_family(rng, 400)
    ref = _reference(fam)
    _assert_both_linkages(fam, ref)
    assert ref["single"][1] == 2                            # crystal and its variant
    g = dedup.deduplicate(fam, W, linkage="greedy")
    assert 6 <= g.n_states <= 20                            # ~ (period 1 D) / delta per family
    reps = np.unique(g.labels, return_index=True)[1]
    for i in range(len(fam)):
        assert dedup.same_state(fam[i], fam[reps[g.labels[i]]])


def _far_apart_pair_config(rng, gap):
    """A sparse random configuration (disks >= 1 D apart) whose disks 0 and 1 are `gap` apart."""
    pts = [np.array([1.0, 1.0]), np.array([1.0 + gap, 1.0])]
    while len(pts) < 20:
        q = np.array([rng.uniform(0, W), rng.uniform(0, 12)])
        if all(np.hypot(min(abs(q[0] - t[0]), W - abs(q[0] - t[0])), q[1] - t[1]) >= 1.0 for t in pts):
            pts.append(q)
    return np.array(pts)


def test_edge_free_with_irregular_links_between_regular_minima():
    """Irregular minima (two disks < 2 delta apart) that are the only link between regular ones:
    R1 ~ I ~ R2 with R1 !~ R2, I irregular (the height grid cannot see it: the bijection argument
    fails), plus random overlapping junk; single linkage must join R1 and R2 through I."""
    rng = np.random.default_rng(13)
    out = []
    for _ in range(8):
        r1 = _far_apart_pair_config(rng, 0.5)            # disks 0, 1 at (1, 1), (1.5, 1)
        irr = r1.copy()
        irr[1] = (1.35, 1.0)                               # 0.35 < 2 delta from disk 0: irregular
        r2 = irr.copy()
        r2[0], r2[1] = (0.85, 1.0), (1.29, 1.05)           # 0.44 apart; 0.216 > delta from r1's disk 1
        assert dedup.same_state(r1, irr) and dedup.same_state(irr, r2) and not dedup.same_state(r1, r2)
        out += [r1, irr, r2]
    junk = np.stack([rng.uniform(0, W, (30, 20)), rng.uniform(0.5, 2.0, (30, 20))], axis=-1)
    junk = np.concatenate([junk, synthetic.jitter(junk[:10], 0.4 * D, W, rng)])
    pos = np.concatenate([np.array(out), junk, _crystal_family(rng, 60)])
    perm = rng.permutation(len(pos))
    pos = pos[perm]
    p = dedup._check(pos, W, D)
    regular = dedup.min_pair_distance(p, W) >= 2 * D
    where = np.argsort(perm)                               # new index of old index t
    assert not regular[where[1]] and regular[where[0]] and regular[where[2]]
    ref = _reference(pos)
    _assert_both_linkages(pos, ref)
    single = dedup.deduplicate(pos, W, linkage="single")
    assert single.n_irregular > 20
    for t in range(0, 24, 3):                              # each R1 - I - R2 triple: one component
        assert single.labels[where[t]] == single.labels[where[t + 1]] == single.labels[where[t + 2]]


def _spread(rng, n_base, n):
    """n minima: jittered draws (< 0.45 delta per disk) of n_base ballistic packings."""
    base = synthetic.ballistic_packings(n_base, rng=rng)
    return synthetic.jitter(base[rng.integers(0, n_base, n)], 0.45 * D, W, rng), base


def test_greedy_takes_the_lowest_index_rep_across_blocks():
    """Blocks start at 0, 64, 192, 448, 960, 1984 (sizes 64, 128, ... 4096). A minimum at a block
    start is ~ two representatives made many blocks earlier, and closer to the later one: it
    must join the lowest-index one (not the nearest). A new state first seen inside a block
    must collect its later in-block duplicates (in-block representatives)."""
    rng = np.random.default_rng(14)
    pos, _ = _spread(rng, 900, 2100)
    a = synthetic.ballistic_packings(1, rng=rng)[0]
    ra, rb, x = a, _move(a, 2, (1.2 * D, 0.0)), _move(a, 2, (0.7 * D, 0.0))
    assert dedup.same_state(x, ra) and dedup.same_state(x, rb) and not dedup.same_state(ra, rb)
    pos[3], pos[100], pos[1984], pos[960] = ra, rb, x, x
    z = synthetic.ballistic_packings(1, rng=rng)[0]       # new state in the block at 1984
    pos[2000], pos[2001], pos[2050] = z, synthetic.jitter(z[None], 0.4 * D, W, rng)[0], z
    pos[500] = synthetic.jitter(pos[7][None], 0.3 * D, W, rng)[0]   # block start 448 + 52
    ref = _reference(pos)
    _assert_both_linkages(pos, ref)
    g = dedup.deduplicate(pos, W, linkage="greedy")
    assert g.labels[1984] == g.labels[960] == g.labels[3] != g.labels[100]
    assert g.labels[2000] == g.labels[2001] == g.labels[2050]
    assert np.sum(g.labels == g.labels[2000]) == 3 and np.unique(g.labels[:2000]).size < g.labels[2000] + 1


def test_edge_free_large_set_with_many_new_states_per_block():
    """3000 minima: ballistic states (most new states appear inside big blocks, so the unmatched
    members of a block are clustered recursively), a crystal family spread over all blocks, and
    non-transitive chains whose links sit in different blocks."""
    rng = np.random.default_rng(15)
    pos, _ = _spread(rng, 1500, 2400)
    a = synthetic.ballistic_packings(1, rng=rng)[0]
    chain = np.array([_move(a, 6, (0.6 * D * k, 0.0)) for k in range(15)])
    fam = _crystal_family(rng, 585)
    pos = np.concatenate([pos, chain, fam])
    pos = pos[rng.permutation(len(pos))]
    # reference: the complete edge search (equal to brute force edge for edge, tests above; the
    # 4.5e6-pair brute force would take ~25 s here)
    e = dedup.deduplicate(pos, W, edges=True).edges
    ref = {"greedy": dedup._greedy(len(pos), e), "single": dedup._components(len(pos), e)}
    _assert_both_linkages(pos, ref)
    assert ref["greedy"][1] > 1000 and ref["greedy"][1] > ref["single"][1]


def test_hausdorff_is_the_tolerance_test():
    rng = np.random.default_rng(16)
    pos, _ = _planted(rng, n_base=10, copies=4)
    p = dedup._check(pos, W, D)
    i, j = np.triu_indices(len(p), k=1)
    h2 = dedup._hausdorff2(p, i, j, W)
    for t in (1, 2, 3):
        assert np.array_equal(h2 < (t * D) ** 2, dedup.match_pairs(p, i, j, W, t * D))
    k = 7
    assert np.isclose(np.sqrt(h2[k]), max(
        max(min(np.hypot(min(abs(u[0] - v[0]), W - abs(u[0] - v[0])), u[1] - v[1]) for v in p[j[k]]) for u in p[i[k]]),
        max(min(np.hypot(min(abs(u[0] - v[0]), W - abs(u[0] - v[0])), u[1] - v[1]) for u in p[i[k]]) for v in p[j[k]])))


@pytest.mark.parametrize("copies", [0, 40])
def test_single_linkage_joins_clusters_only_through_their_non_representatives(copies):
    """r1, r2, a, b: the top disk raised by 0, 2.7, 0.9, 1.8 delta. Greedy: {r1, a}, {r2, b};
    the only edge between them is a ~ b, neither end a rep, with H(a, r2) = 1.8 delta in the
    sorted heights too (the grid query of step 3 needs its radius 2 delta, not delta). With 40
    copies of r2 (jitter < 0.05 delta) r2's cluster is big and r1's small (step 3b, both queries)."""
    rng = np.random.default_rng(17)
    base = synthetic.ballistic_packings(1, rng=rng)[0]
    top = int(np.argmax(base[:, 1]))
    four = np.array([_move(base, top, (0.0, t * D)) for t in (0.0, 2.7, 0.9, 1.8)])
    extra = synthetic.jitter(np.repeat(four[1:2], copies, axis=0), 0.05 * D, W, rng)
    others, _ = _spread(rng, 60, 150)
    pos = np.concatenate([four, extra, others])
    ref = _reference(pos)
    _assert_both_linkages(pos, ref)
    g = dedup.deduplicate(pos, W, linkage="greedy")
    s = dedup.deduplicate(pos, W, linkage="single")
    assert g.labels[:4].tolist() == [0, 1, 0, 1]
    assert s.labels[:4].tolist() == [0, 0, 0, 0]


# ---- the candidate search of the edge-free searches: the grid hash of sorted heights and x-anchor
# cells (heightgrid), and blocks that keep doubling (no cap) ----

def _search(pos, **kw):
    return dedup._Search(dedup._check(pos, W, D), W, D, **kw)


def _edge_free(s, first_block=64):
    """Both edge-free linkages on a prepared _Search (greedy from _leader with `first_block`)."""
    n = len(s.p)
    reps, rep_of = dedup._leader(s, np.arange(n, dtype=np.int64), first_block)
    labels, k = np.searchsorted(reps, rep_of).astype(np.int64), len(reps)
    single = dedup._single_fast(s, labels, k, reps)
    return {"greedy": (labels, k), "single": single}


def _ties_set(rng):
    """Ballistic draws, crystal translates (20 configurations with identical sorted heights each:
    more than any small k) and planted near-duplicates, shuffled."""
    pos, _ = _spread(rng, 80, 240)
    planted, _ = _planted(rng, n_base=10, copies=3)
    pos = np.concatenate([pos, planted, _crystal_family(rng, 150)])
    return pos[rng.permutation(len(pos))]


@pytest.mark.parametrize("hash_dims,subcells", [(0, 0), (1, 0), (3, 0), (6, 0), (0, 2), (1, 3), (3, 1), (3, 2), (6, 3)])
def test_grid_returns_every_pair_within_the_radius(hash_dims, subcells, monkeypatch):
    """The grid hash without x-anchor cells returns exactly the pairs whose sorted heights all
    differ by < radius (a brute-force Chebyshev scan), each once, at radius delta and 2 delta, for
    0 hashed heights (one bucket: every key collides), 1, 3 and 6, with 0 to 3 sub-cell columns
    inside the buckets; with crystal translates (many identical heights in one bucket) and planted
    pairs at delta -/+ eps."""
    monkeypatch.setattr(heightgrid, "default_subcells", lambda n_indexed, x_words=False: subcells)
    rng = np.random.default_rng(18)
    pos = _ties_set(rng)
    s = _search(pos, hash_dims=hash_dims, grouped=False)
    n = len(pos)
    tidx, q = np.arange(0, n, 2), np.arange(n)
    for radius in (D, 2 * D):
        ci, cj = s.pairs(tidx, q, radius)
        got = ci * n + cj
        assert len(np.unique(got)) == len(got)                 # every pair once
        cheb = np.abs(s.sig[q][:, None, :] - s.sig[tidx][None, :, :]).max(axis=2)
        a, b = np.nonzero(cheb < radius)
        assert np.array_equal(np.sort(got), np.sort(q[a] * n + tidx[b]))
        assert np.bincount(ci, minlength=n).max() > 20          # the crystal: many per query


def test_min_pair_distance_against_the_definition():
    rng = np.random.default_rng(23)
    for width in (4.0, 4.1):
        p = dedup._check(np.stack([rng.uniform(0, width, (30, 7)), rng.uniform(0, 3, (30, 7))], -1), width, D)
        want = [min(np.hypot(min(abs(u[0] - v[0]), width - abs(u[0] - v[0])), u[1] - v[1])
                    for k, u in enumerate(c) for v in c[k + 1:]) for c in p]
        assert np.allclose(dedup.min_pair_distance(p, width), want, rtol=1e-14, atol=0)
    assert np.isinf(dedup.min_pair_distance(np.zeros((2, 1, 2)), 4.0)).all()


@pytest.mark.parametrize("subcells", [0, 2])
def test_grid_on_odd_geometry_is_exact(subcells, monkeypatch):
    """Heights far from the origin (negative, 1e9: cells near the clip; half of the set 1e6 higher:
    sub-cells spanning more than their digits, so none), a width that is not a multiple of delta,
    and a box too narrow for x-anchor cells (ncx < 2): labels = brute force, with and without
    sub-cells."""
    monkeypatch.setattr(heightgrid, "default_subcells", lambda n_indexed, x_words=False: subcells)
    rng = np.random.default_rng(22)
    for width, shift in ((4.1, -37.3), (4.0, 1e9), (4.0, "split"), (0.7, 3.0)):
        n_disks = 20 if width > 1 else 3
        if width > 1:
            base = synthetic.ballistic_packings(60, rng=rng, width=width)
        else:
            base = np.stack([rng.uniform(0, width, (60, 3)), np.cumsum(rng.uniform(0.45, 0.9, (60, 3)), axis=1)], -1)
        pos = synthetic.jitter(base[rng.integers(0, 60, 200)], 0.45 * D, width, rng)
        pos[..., 1] += np.where(np.arange(200) % 2, 1e6, 0.0)[:, None] if shift == "split" else shift
        assert pos.shape[1] == n_disks
        s = dedup._Search(dedup._check(pos, width, D), width, D)
        assert s.grouped == (width > 1)
        for link in ("greedy", "single"):
            ref = dedup.brute_force(pos, width, linkage=link)
            got = dedup.deduplicate(pos, width, linkage=link)
            assert np.array_equal(got.labels, ref.labels), (width, link)


def test_anchor_grouped_pairs_keep_every_edge():
    """s.pairs per x-anchor group (forced for any tree size) keeps every pair A ~ B (brute
    force) between the two sets, once, and fewer candidates than the ungrouped query."""
    rng = np.random.default_rng(19)
    pos = _ties_set(rng)
    n = len(pos)
    s = _search(pos)
    reg = np.nonzero(s.regular)[0]
    tidx, q = reg[::2], reg
    ci, cj = s.pairs(tidx, q, D)
    assert len(np.unique(ci * n + cj)) == len(ci)
    e = dedup.brute_force(pos, W).edges
    e = np.concatenate([e, e[:, ::-1]])
    e = e[np.isin(e[:, 0], q) & np.isin(e[:, 1], tidx)]
    assert len(e) > 100
    assert np.all(np.isin(e[:, 0] * n + e[:, 1], ci * n + cj))
    ui, _ = _search(pos, grouped=False).pairs(tidx, q, D)
    assert len(ci) < len(ui)


@pytest.mark.parametrize("direct_pairs", [0, 16, 10 ** 9])
@pytest.mark.parametrize("hash_dims,grouped,first_block,subcells",
                         [(3, True, 64, 0), (1, True, 4, 2), (0, False, 8, 1), (6, False, 2, 3), (3, True, 16, 2)])
def test_edge_free_exact_with_every_grid_and_deep_blocks(hash_dims, grouped, first_block, subcells, direct_pairs,
                                                         monkeypatch):
    """Both linkages = brute force with 0 to 6 hashed heights, 0 to 3 sub-cell columns inside the
    buckets, with and without x-anchor cells, and tiny first blocks (2, 4, 8: blocks double without a cap, so the unmatched members of a
    block recurse many levels deep); a block's new minima clustered by the recursion only
    (direct_pairs 0), directly from their pairs whenever they have few (16, the default: the
    crystal families take the recursion) and always directly (10^9)."""
    monkeypatch.setattr(dedup, "DIRECT_PAIRS", direct_pairs)
    monkeypatch.setattr(heightgrid, "default_subcells", lambda n_indexed, x_words=False: subcells)
    rng = np.random.default_rng(20)
    pos = _ties_set(rng)
    ref = _reference(pos)
    got = _edge_free(_search(pos, hash_dims=hash_dims, grouped=grouped), first_block)
    for link in ("greedy", "single"):
        assert got[link][1] == ref[link][1], link
        assert np.array_equal(got[link][0], ref[link][0]), link


@pytest.mark.parametrize("hash_dims,grouped", [(3, True), (1, False), (6, True)])
def test_lowest_index_rep_when_the_nearest_heights_are_a_later_rep(hash_dims, grouped):
    """x (index 1990, and 700) is ~ ra (index 5) and rb (index 300), and its sorted heights are
    nearer rb's (a disk raised by 0.7 delta; rb: by 1.2 delta): x must join ra (the lowest
    index), not the nearest, whichever bucket each is found in."""
    rng = np.random.default_rng(21)
    pos, _ = _spread(rng, 900, 2100)
    a = synthetic.ballistic_packings(1, rng=rng)[0]
    top = int(np.argmax(a[:, 1]))
    ra, rb, x = a, _move(a, top, (0.0, 1.2 * D)), _move(a, top, (0.0, 0.7 * D))
    assert dedup.same_state(x, ra) and dedup.same_state(x, rb) and not dedup.same_state(ra, rb)
    pos[5], pos[300], pos[1990], pos[700] = ra, rb, x, x
    s = _search(pos, hash_dims=hash_dims, grouped=grouped)
    assert np.abs(s.sig[1990] - s.sig[300]).max() < np.abs(s.sig[1990] - s.sig[5]).max()
    got = _edge_free(s)
    ref = _reference(pos)
    for link in ("greedy", "single"):
        assert np.array_equal(got[link][0], ref[link][0]), link
    g = got["greedy"][0]
    assert g[1990] == g[700] == g[5] != g[300]


def test_leader_kernel_equals_the_reference_greedy():
    """The Numba leader clustering over edges (any order, both orientations) = `_greedy`'s loops, on
    random graphs with chains and hubs."""
    rng = np.random.default_rng(24)
    for n, e in ((1, 0), (5, 0), (40, 60), (300, 2000), (300, 20)):
        i, j = rng.integers(0, n, e), rng.integers(0, n, e)
        keep = i != j
        i, j = i[keep], j[keep]
        edges = np.unique(np.sort(np.stack([i, j], axis=1), axis=1), axis=0).reshape(-1, 2)
        ref, k = dedup._greedy(n, edges)
        flip = rng.uniform(size=len(i)) < 0.5
        is_rep, rep = dedup._greedy_reps(n, np.where(flip, j, i), np.where(flip, i, j))
        assert int(is_rep.sum()) == k
        assert np.array_equal(np.searchsorted(np.flatnonzero(is_rep), rep), ref)


@pytest.mark.parametrize("width", [W, 4.1, 12.0])
def test_x_words_keep_every_edge_and_reject_most_pairs(width):
    """The x-word test of the grid scan (heightgrid.x_words: anchor cells of height ranks m-2, m-3,
    m-4 as bits) passes every pair A ~ B of regular configurations (brute force, both orders) on
    planted near-duplicates (displacements delta -/+ 1e-7 across the seam), crystal translates and
    jittered draws, for width 4 (20 cells: one bit each), 4.1 and 12 (60 cells: bits shared mod 21),
    and rejects most pairs of distinct packings."""
    rng = np.random.default_rng(23)
    pos = dedup._check(_ties_set(rng), width, D)
    ew, qw = heightgrid.x_words(pos, width, D)
    fields = [np.uint64(((1 << heightgrid.X_FIELD_BITS) - 1) << (heightgrid.X_FIELD_BITS * f))
              for f in range(heightgrid.X_FIELDS)]

    def passes(a, b):
        t = ew[b] & qw[a]
        return np.all([(t & f) != 0 for f in fields], axis=0)

    reg = dedup.min_pair_distance(pos, width) >= 2 * D
    e = dedup.brute_force(pos, width).edges
    e = e[reg[e[:, 0]] & reg[e[:, 1]]]
    assert len(e) > 300
    assert passes(e[:, 0], e[:, 1]).all() and passes(e[:, 1], e[:, 0]).all()
    a = synthetic.ballistic_packings(400, rng=rng)
    a = dedup._check(a, width, D)
    ew, qw = heightgrid.x_words(a, width, D)
    i, j = np.triu_indices(len(a), k=1)
    assert passes(i, j).mean() < (0.1 if width < 5 else 0.3)
