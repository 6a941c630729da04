"""The growth: geometry, bookkeeping, reproducibility, the band, against brute force and analytics."""
import math

import numpy as np
import pytest

from rvlp_hpc.errors import UserError
from rvlp_hpc.growth import Band, GrowthParams, band_limits, band_phi, grow, phi_h
from rvlp_hpc.growth.kernels import FLOOR, KIND_ALPHA, KIND_BETA, KIND_SINGLE
from rvlp_hpc.growth.pack import surface_profile
from rvlp_hpc.growth.statics import bridge_required_mu, support_required_mu


def pair_distances(pos, width):
    dx = pos[:, None, 0] - pos[None, :, 0]
    dx -= width * np.round(dx / width)
    d = np.hypot(dx, pos[:, None, 1] - pos[None, :, 1])
    np.fill_diagonal(d, np.inf)
    return d


def image_near(p, q, width):
    d = q[0] - p[0]
    return np.array([p[0] + d - width * np.round(d / width), q[1]])


@pytest.fixture(scope="module")
def loose():
    return grow(GrowthParams(n=1500, width=15.5, p_bridge=0.6, seed=7))


def test_pure_n1_growth_is_the_triangular_crystal():
    """p_bridge = 0 on a floor of integer width: lowest-first growth fills rows of touching disks,
    phi = pi / (2 sqrt 3) in the band."""
    pack = grow(GrowthParams(n=20 * 30, width=20, p_bridge=0.0, seed=3))
    lo, hi = band_limits(pack.positions, 20.0, Band(floor_margin=2, top_margin=2))
    assert band_phi(pack.positions, 20.0, lo, hi) == pytest.approx(math.pi / (2 * math.sqrt(3)), rel=2e-3)
    rows = np.round((pack.positions[:, 1] - 0.5) / (math.sqrt(3) / 2), 6)
    assert np.allclose(rows, np.round(rows), atol=1e-6)
    assert np.all(np.bincount(np.round(rows).astype(int)) == 20)


def test_no_overlaps_and_every_disk_touches_its_supports(loose):
    pos, w = loose.positions, loose.width
    d = pair_distances(pos, w)
    assert d.min() > 1 - 1e-8
    assert np.all(pos[:, 1] >= 0.5 - 1e-12)
    assert np.all((pos[:, 0] >= 0) & (pos[:, 0] < w))
    for i in range(1, loose.n):
        for s in loose.supports[i]:
            if s == FLOOR:
                assert pos[i, 1] == pytest.approx(0.5, abs=1e-12)
            else:
                assert d[i, s] == pytest.approx(1.0, abs=1e-8)


def test_recorded_friction_is_recomputed_independently(loose):
    """Each move's required mu, recomputed here from the final positions, matches the record;
    every bridge alpha/beta pair is recorded consistently."""
    pos, w = loose.positions, loose.width
    for i in np.flatnonzero(loose.kind == KIND_SINGLE):
        s1, s2 = loose.supports[i]
        p = pos[i]
        a = image_near(p, pos[s1], w)
        if s2 == FLOOR:
            mu = support_required_mu(*p, *a, False, 0.0, 0.0, True, 2 / 7)
        else:
            mu = support_required_mu(*p, *a, False, *image_near(p, pos[s2], w), False, 2 / 7)
        assert mu == pytest.approx(loose.mu_required[i], rel=1e-9, abs=1e-12)
        assert mu < math.inf
    for i in np.flatnonzero(loose.kind == KIND_ALPHA):
        assert loose.kind[i + 1] == KIND_BETA and loose.supports[i, 1] == i + 1
        assert loose.supports[i + 1, 0] == i
        al = pos[i]
        a = image_near(al, pos[loose.supports[i, 0]], w)
        be = image_near(al, pos[i + 1], w)
        b_id = loose.supports[i + 1, 1]
        b = (0.0, 0.0) if b_id == FLOOR else image_near(be, pos[b_id], w)
        mu = bridge_required_mu(*a, *al, *be, *b, b_id == FLOOR)
        assert mu == pytest.approx(loose.mu_required[i], rel=1e-9, abs=1e-12) and mu < math.inf


def test_seeded_and_reproducible():
    p = GrowthParams(n=800, width=12, p_bridge=0.5, seed=11)
    a, b = grow(p), grow(p)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.kind, b.kind)
    c = grow(GrowthParams(n=800, width=12, p_bridge=0.5, seed=12))
    assert not np.array_equal(a.positions, c.positions)


# Packs grown before the candidate heap became ``heapq`` (issue 15; the hand-written binary heap of
# commit 3104b00): the same (height, creation number) order must give the same packs bit for bit.
HEAP_REFERENCE = [dict(n=400, width=12, seed=3), dict(n=300, width=2.5, seed=5, p_bridge=0.9),
                  dict(n=500, width=20, seed=11, mu_max=1.0), dict(n=200, width=7.3, seed=2, bridge_rule="paper")]


@pytest.mark.parametrize("case", range(len(HEAP_REFERENCE)))
def test_same_packs_as_the_hand_written_heap(case):
    import pathlib
    ref = np.load(pathlib.Path(__file__).with_name("data") / "heap_reference.npz")
    pack = grow(GrowthParams(**HEAP_REFERENCE[case]))
    assert np.array_equal(pack.kind, ref[f"kind_{case}"])
    assert np.array_equal(pack.supports, ref[f"supports_{case}"])
    stats = list(pack.stats.values())      # the reference predates the checked growth's 3 counters
    assert np.array_equal(stats[:8], ref[f"stats_{case}"]) and stats[8:] == [0, 0, 0]
    assert np.abs(pack.positions - ref[f"positions_{case}"]).max() <= 1e-12   # bit-identical here


def test_mu_max_is_respected():
    pack = grow(GrowthParams(n=1000, width=12, p_bridge=0.7, mu_max=0.5, seed=2))
    assert pack.mu_required.max() <= 0.5 + 1e-12
    assert pack.stats["bridges"] > 50


@pytest.mark.parametrize("width", [2.0, 2.5, 3.7, 4.0, 5.3])
def test_narrow_boxes_periodic_seam(width):
    """Widths where a disk sees several images of a neighbour within 2 D: still no overlaps."""
    pack = grow(GrowthParams(n=300, width=width, p_bridge=0.5, seed=5))
    assert pair_distances(pack.positions, width).min() > 1 - 1e-8
    # distances through the seam to other images too
    pos = pack.positions
    for s in (-1, 1):
        dx = pos[:, None, 0] - pos[None, :, 0] + s * width
        d = np.hypot(dx, pos[:, None, 1] - pos[None, :, 1])
        assert d.min() > 1 - 1e-8


def test_bridges_lower_phi():
    """More bridges, looser packs; all below the triangular crystal."""
    phis = []
    for p in (0.0, 0.3, 0.9):
        pk = grow(GrowthParams(n=3000, width=30, p_bridge=p, seed=1))
        phis.append(band_phi(pk.positions, 30, *band_limits(pk.positions, 30)))
    assert phis[0] == pytest.approx(math.pi / (2 * math.sqrt(3)), rel=2e-3)
    assert phis[0] > phis[1] > phis[2]


def test_band_phi_exact_slab_area():
    w = 4.0
    one = np.array([[1.0, 3.0]])
    assert band_phi(one, w, 2.0, 4.0) == pytest.approx(math.pi / 4 / (w * 2.0))
    assert band_phi(one, w, 3.0, 4.0) == pytest.approx(math.pi / 8 / (w * 1.0))
    # slab cutting a chord at u = 0.5 radius above the centre: segment area formula
    r = 0.5
    u = 0.25
    seg = r * r * math.acos(u / r) - u * math.sqrt(r * r - u * u)
    assert band_phi(one, w, 3.0 + u, 5.0) == pytest.approx(seg / (w * (2.0 - u)))
    # a crystal band: phi = pi/(2 sqrt 3) for a band of whole row periods
    pos = np.array([[i + 0.5 * (j % 2), 0.5 + j * math.sqrt(3) / 2] for j in range(40) for i in range(10)])
    lo = 0.5 + 5 * math.sqrt(3) / 2
    assert band_phi(pos, 10.0, lo, lo + 20 * math.sqrt(3) / 2) == pytest.approx(math.pi / (2 * math.sqrt(3)), rel=1e-12)


def test_surface_and_phi_h():
    pos = np.array([[0.5, 0.5], [1.5, 2.5], [2.5, 0.5], [3.5, 0.5]])
    _, top = surface_profile(pos, 4.0)
    assert top.max() == 3.0 and top.min() == 1.0
    assert phi_h(pos, 4.0) == pytest.approx(4 * math.pi / 4 / (4 * 2 * 1.0))


def test_impossible_band_and_bad_params():
    pack = grow(GrowthParams(n=30, width=10, p_bridge=0.5, seed=1))
    with pytest.raises(UserError, match="impossible measuring band"):
        band_limits(pack.positions, 10.0, Band())
    with pytest.raises(UserError, match="impossible measuring band"):
        band_phi(pack.positions, 10.0, 3.0, 2.0)
    for kw, msg in [({"n": 0}, "n must be"), ({"n": -5}, "n must be"), ({"width": 1.5}, "width must be"),
                    ({"p_bridge": 1.5}, "p_bridge"), ({"mu_max": -1}, "mu_max"), ({"max_tries": 0}, "max_tries"),
                    ({"width": math.nan}, "width must be finite"), ({"n": 2.5}, "integer")]:
        with pytest.raises(UserError, match=msg):
            GrowthParams(**kw)
    with pytest.raises(UserError, match="top_margin"):
        Band(top_margin=-1)


def test_relaxation_band_and_bridge_bookkeeping():
    """The compaction is measured in the band both packs fill; bridge contacts are counted."""
    from rvlp_hpc.growth.relax import bridge_contacts_intact, common_band, compaction

    pos = np.array([[i + 0.5 * (j % 2), 0.5 + j * math.sqrt(3) / 2] for j in range(30) for i in range(10)])
    sunk = pos.copy()
    sunk[:, 1] *= 0.9           # the top falls from 26.1 to 23.5
    lo, hi = common_band(pos, sunk, 10.0, (5.0, 23.0), top_margin=3.0)
    assert lo == 5.0 and hi == pytest.approx(0.9 * (0.5 + 29 * math.sqrt(3) / 2) + 0.5 - 3.0)
    _, _, before, after = compaction(pos, pos, 10.0, (5.0, 20.0))
    assert before == after
    kind = np.array([1, 2, 3, 2, 3], np.int8)
    p = np.array([[0.5, 0.5], [1.5, 0.5], [2.5, 0.5], [4.0, 3.0], [6.0, 3.0]])
    assert bridge_contacts_intact(p, kind, 10.0) == 0.5       # first pair touches, second does not


def _bridge(pack, i):
    """Disk positions of the bridge whose alpha is disk i, as periodic images near alpha:
    (A, alpha, beta, B), B None when beta rests on the floor."""
    pos, w = pack.positions, pack.width
    al = pos[i]
    a = image_near(al, pos[pack.supports[i, 0]], w)
    be = image_near(al, pos[i + 1], w)
    b_id = pack.supports[i + 1, 1]
    return a, al, be, (None if b_id == FLOOR else image_near(be, pos[b_id], w))


def test_paper_rule_growth_keeps_only_paper_bridges():
    """With bridge_rule="paper" every bridge also passes the (pure Python) geometric rule."""
    from rvlp_hpc.growth.statics import paper_bridge_rule

    pack = grow(GrowthParams(n=1200, width=12, p_bridge=0.8, seed=9, bridge_rule="paper"))
    exact = grow(GrowthParams(n=1200, width=12, p_bridge=0.8, seed=9))
    alphas = np.flatnonzero(pack.kind == KIND_ALPHA)
    assert alphas.size > 50
    for i in alphas:
        a, al, be, b = _bridge(pack, i)
        assert paper_bridge_rule(a, al, be, be - [0.0, 1.0] if b is None else b)
    # the exact rule alone accepts bridges the geometric rule refuses
    n_bad = 0
    for i in np.flatnonzero(exact.kind == KIND_ALPHA):
        a, al, be, b = _bridge(exact, i)
        n_bad += not paper_bridge_rule(a, al, be, be - [0.0, 1.0] if b is None else b)
    assert n_bad > 0
    with pytest.raises(UserError, match="bridge_rule"):
        GrowthParams(bridge_rule="sloppy")


def test_n_min_margin_is_respected():
    from rvlp_hpc.growth.statics import bridge_forces

    pack = grow(GrowthParams(n=1000, width=12, p_bridge=0.7, seed=2, n_min=0.3))
    alphas = np.flatnonzero(pack.kind == KIND_ALPHA)
    assert alphas.size > 30
    for i in alphas:
        a, al, be, b = _bridge(pack, i)
        f = bridge_forces(*a, *al, *be, *((0.0, 0.0) if b is None else b), b is None)
        assert min(f[0], f[2], f[4]) >= 0.3 - 1e-12
    with pytest.raises(UserError, match="n_min"):
        GrowthParams(n_min=-0.1)
