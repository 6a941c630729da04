"""The checked growth (growth/checked.py, GrowthParams.check_moves): resuming the growth kernel from
a pack, the window programme of one move, and the move-by-move check with take-back."""
import hashlib
import math

import numpy as np
import pytest

from rvlp_hpc.errors import UserError
from rvlp_hpc.growth import GrowthParams, grow
from rvlp_hpc.growth.certify import admissible, contact_network, without_closed_rows
from rvlp_hpc.growth.checked import front_unbalanced, latest_near, unbalanced_near, window_balanced
from rvlp_hpc.growth.kernels import FLOOR, grow_kernel
from rvlp_hpc.growth.pack import resting_on, rng_for, surface_profile
from rvlp_hpc.growth.statics import bridge_required_mu


def _digest(pk):
    return hashlib.sha256(np.ascontiguousarray(pk.positions).tobytes() + pk.kind.tobytes()
                          + pk.supports.tobytes() + pk.mu_required.tobytes()).hexdigest()[:16]


@pytest.mark.parametrize("kw, digest", [
    # computed with the growth kernel before the check and the resume existed (main 3a5fb87)
    (dict(n=300, width=12.5, seed=4, p_bridge=0.5), "bb694c189b5c0ca5"),
    (dict(n=400, width=20.5, seed=2, p_bridge=0.3, mu_max=1.0), "bac41c6fe44d0f99"),
])
def test_the_unchecked_growth_is_the_growth_of_every_pack_before_bit_for_bit(kw, digest):
    assert _digest(grow(GrowthParams(**kw))) == digest


def _assert_valid_pack(x, y, s1, s2, width):
    p = np.column_stack([x, y])
    d = p[:, None, :] - p[None, :, :]
    d[..., 0] -= width * np.round(d[..., 0] / width)
    r = np.hypot(d[..., 0], d[..., 1]) + 2 * np.eye(len(p))
    assert r.min() > 1 - 1e-8, "overlapping disks"
    assert y.min() >= 0.5 - 1e-12
    for k in range(1, len(p)):        # every disk touches what it was placed against
        for s in (s1[k], s2[k]):
            if s == FLOOR:
                assert abs(y[k] - 0.5) < 1e-9
            elif s >= 0:
                assert abs(r[k, s] - 1) < 1e-8


def test_a_growth_resumed_from_a_pack_keeps_it_and_goes_on_from_its_open_positions():
    w = 15.5
    first = grow_kernel(200, w, 0.4, math.inf, 2 / 7, 50, rng_for(3, 6))
    more = grow_kernel(500, w, 0.4, math.inf, 2 / 7, 50, rng_for(4, 6), False, 0.0, first[:6])
    for a, b in zip(first[:6], more[:6]):
        np.testing.assert_array_equal(b[:200], a)
    assert len(more[0]) == 500
    x, y, kind, s1, s2, _ = more[:6]
    _assert_valid_pack(x, y, s1, s2, w)
    assert set(np.unique(kind[200:])) <= {1, 2, 3} and np.any(kind[200:] == 2)
    # lowest position first: the resumed growth starts in the lowest valley of the start's surface
    _, top = surface_profile(np.column_stack(first[:2]), w)
    assert y[200:205].min() <= top.min() + 0.5


def test_a_bridge_on_two_fixed_disks_balances_at_the_friction_the_growth_statics_needs():
    # A and B fixed; alpha touches A at theta from the vertical, beta touches alpha and B: the
    # bridge's forces are unique (docs/growth.md), so the window balances iff mu >= their max |T|/N
    ax, ay, bx, by, th = 10.0, 5.0, 12.2, 5.3, 0.4
    alx, aly = ax + math.sin(th), ay + math.cos(th)
    mx, my, dx, dy = (alx + bx) / 2, (aly + by) / 2, bx - alx, by - aly
    d = math.hypot(dx, dy)
    h = math.sqrt(1 - d * d / 4)
    bex, bey = mx + h * dy / d, my - h * dx / d
    need = bridge_required_mu(ax, ay, alx, aly, bex, bey, bx, by, False)
    assert need == pytest.approx(0.7987, abs=1e-3)
    wx, wy = np.array([ax, bx, alx, bex]), np.array([ay, by, aly, bey])
    free = np.array([False, False, True, True])
    assert window_balanced(wx, wy, free, 40.0, 1.01 * need)
    assert not window_balanced(wx, wy, free, 40.0, 0.99 * need)


def test_one_disk_on_one_fixed_disk_balances_only_straight_above_it():
    for th, ok in ((0.0, True), (0.05, False), (0.6, False)):
        wx, wy = np.array([5.0, 5.0 + math.sin(th)]), np.array([3.0, 3.0 + math.cos(th)])
        assert window_balanced(wx, wy, np.array([False, True]), 20.0, 10.0) == ok


@pytest.mark.parametrize("mu, p_bridge, n", [(0.5, 0.3, 200), (0.5, 0.3, 400), (2.0, 0.5, 400),
                                             (0.5, 0.0, 300)])
def test_the_window_with_every_disk_free_is_the_admissibility_programme(mu, p_bridge, n):
    w = 20.5
    x, y = grow_kernel(n, w, p_bridge, mu, 2 / 7, 50, rng_for(2, 6))[:2]
    p = np.column_stack([x, y])
    whole = admissible(without_closed_rows(contact_network(p, w)), mu)
    assert window_balanced(x, y, np.ones(n, bool), w, mu) == whole.feasible


def test_moves_that_pass_every_check_grow_the_unchecked_pack():
    # n = 1 moves only (a triangular crystal, balanced without friction): every check passes, nothing
    # is taken back, and the pack is the unchecked one
    w = 12.5
    plain = grow_kernel(250, w, 0.0, 0.5, 2 / 7, 50, rng_for(5, 6))
    checked = grow_kernel(250, w, 0.0, 0.5, 2 / 7, 50, rng_for(5, 6), False, 0.0, None, 0.5, 4.0, 8)
    for a, b in zip(plain[:6], checked[:6]):
        np.testing.assert_array_equal(a, b)
    assert checked[6][8] == 0 and checked[6][9] == 0


def test_a_bridge_that_stands_on_a_fixed_bed_can_unbalance_the_bed_and_is_taken_back():
    # the growth's bridge rule judges the bed fixed; its push can leave a bed disk that no
    # compressive forces balance at any friction (measured: this growth takes 6 moves back even at
    # check_mu = 1e6), so the pack differs from the unchecked one
    w = 12.5
    plain = grow_kernel(250, w, 0.5, 5.0, 2 / 7, 50, rng_for(5, 6))
    checked = grow_kernel(250, w, 0.5, 5.0, 2 / 7, 50, rng_for(5, 6), False, 0.0, None, 1e3, 4.0, 8)
    assert checked[6][8] > 0
    assert not np.array_equal(plain[0], checked[0])
    _assert_valid_pack(checked[0], checked[1], checked[3], checked[4], w)


def test_the_checked_growth_takes_moves_back_and_leaves_an_admissible_pack_without_pruning():
    kw = dict(n=600, width=20.5, seed=1, p_bridge=0.3, mu_max=1.0, admissible_mu=1.0)
    plain = grow(GrowthParams(**kw))
    checked = grow(GrowthParams(**kw, check_moves=True))
    assert plain.stats["pruned_disks"] > 0                   # the pack the pruning has to repair
    assert checked.stats["moves_rejected_by_check"] > 0      # moves were taken back ...
    assert checked.stats["pruned_disks"] == 0                # ... and nothing had to be removed
    assert checked.n == 600
    _assert_valid_pack(checked.positions[:, 0], checked.positions[:, 1], checked.supports[:, 0],
                       checked.supports[:, 1], 20.5)
    assert admissible(without_closed_rows(contact_network(checked.positions, 20.5)), 1.0).feasible


def test_check_parameters_are_validated():
    with pytest.raises(UserError, match="finite admissible_mu"):
        GrowthParams(check_moves=True)
    with pytest.raises(UserError, match="check_radius"):
        GrowthParams(admissible_mu=1.0, check_moves=True, check_radius=0.5)
    with pytest.raises(UserError, match="move_tries"):
        GrowthParams(admissible_mu=1.0, check_moves=True, move_tries=0)
    with pytest.raises(UserError, match="check_moves must be"):
        GrowthParams(admissible_mu=1.0, check_moves="yes")
    with pytest.raises(UserError, match="repair_front must be"):
        GrowthParams(admissible_mu=1.0, check_moves=True, repair_front=1)
    with pytest.raises(UserError, match="repair_every must be >= 0"):
        GrowthParams(admissible_mu=1.0, check_moves=True, repair_every=-1)
    with pytest.raises(UserError, match="repair_every must be an integer"):
        GrowthParams(admissible_mu=1.0, check_moves=True, repair_every=2.5)
    with pytest.raises(UserError, match="repair_every needs check_moves and repair_front"):
        GrowthParams(admissible_mu=1.0, repair_every=100)
    with pytest.raises(UserError, match="repair_every needs check_moves and repair_front"):
        GrowthParams(admissible_mu=1.0, check_moves=True, repair_front=False, repair_every=100)
    with pytest.raises(UserError, match="repair_depth must be"):
        GrowthParams(admissible_mu=1.0, check_moves=True, repair_depth=0.5)
    with pytest.raises(UserError, match="repair_depth must be finite"):
        GrowthParams(admissible_mu=1.0, check_moves=True, repair_depth=math.inf)
    with pytest.raises(UserError, match="check_mu must be 0"):
        GrowthParams(admissible_mu=1.0, check_moves=True, check_mu=2.0)      # above admissible_mu
    with pytest.raises(UserError, match="check_mu must be 0"):
        GrowthParams(admissible_mu=1.0, check_mu=0.5)                        # without check_moves
    with pytest.raises(UserError, match="check_mu must be 0"):
        GrowthParams(admissible_mu=1.0, check_moves=True, check_mu=-1.0)
    assert GrowthParams(admissible_mu=2.0, check_moves=True).move_check_mu == 2.0
    assert GrowthParams(admissible_mu=2.0, check_moves=True, check_mu=1.0).move_check_mu == 1.0


# --- the front at the end of the growth (checked.front_unbalanced, GrowthParams.repair_front) -------
def _columns(width=20.0, columns=12, height=8):
    """Square columns of touching disks on the floor: admissible without friction."""
    x, y = np.meshgrid(0.5 + np.arange(columns), 0.5 + np.arange(height))
    return np.column_stack([x.ravel(), y.ravel()])


def test_the_front_programme_names_the_disk_the_whole_pack_programme_names():
    # a disk on the side of the last column's top disk, 75 degrees from the vertical: one offset
    # contact balances a weight at no friction
    p = _columns()
    bad = p[-1] + [math.sin(math.radians(75)), math.cos(math.radians(75))]
    q = np.vstack([p, bad])
    assert front_unbalanced(p, 20.0, 1.0, 4.0).size == 0
    assert front_unbalanced(q, 20.0, 1.0, 4.0).tolist() == [len(p)]
    assert admissible(contact_network(q, 20.0), 1.0).unbalanced.tolist() == [len(p)]
    # the region is the top ``depth`` D only: the same disk placed against a column 3 D further down
    # is outside a 2 D region (the disks of the 1 D under it held fixed)
    side = p[(8 - 4) * 12 + 11]         # the last column's disk 3 rows under its top one
    low = np.vstack([p, side + [math.sin(math.radians(75)), math.cos(math.radians(75))]])
    assert front_unbalanced(low, 20.0, 1.0, 2.0).size == 0
    assert front_unbalanced(low, 20.0, 1.0, 5.0).tolist() == [len(p)]


def test_the_programme_around_points_names_the_unbalanced_disk_only_within_its_radius():
    p = _columns()
    bad = p[-1] + [math.sin(math.radians(75)), math.cos(math.radians(75))]
    q = np.vstack([p, bad])
    assert unbalanced_near(q, 20.0, 1.0, bad, 2.0).tolist() == [len(p)]
    assert unbalanced_near(q, 20.0, 1.0, [bad, p[0]], 2.0).tolist() == [len(p)]
    assert unbalanced_near(q, 20.0, 1.0, p[0], 3.0).size == 0              # far from it
    assert unbalanced_near(q, 20.0, 1.0, bad + [20.0, 0.0], 2.0).tolist() == [len(p)]   # periodic in x
    assert unbalanced_near(q, 20.0, 1.0, bad, 2.0, floor_y=bad[1] + 0.1).size == 0     # below floor_y: fixed
    assert unbalanced_near(p, 20.0, 1.0, p[-1], 4.0).size == 0


def test_latest_near_against_brute_force():
    rng = np.random.default_rng(3)
    w, radius = 30.0, 2.5
    p = np.column_stack([rng.uniform(0, w, 400), rng.uniform(0, 12, 400)])
    bad = np.array([5, 17, 250, 251, 399])
    d = lambda a, b: math.hypot(min(abs(a[0] - b[0]), w - abs(a[0] - b[0])), a[1] - b[1])
    # groups: bad disks within 2 radius of one another, transitively
    label = list(range(bad.size))
    for _ in range(bad.size):
        for i in range(bad.size):
            for j in range(bad.size):
                if d(p[bad[i]], p[bad[j]]) <= 2 * radius:
                    label[i] = label[j] = min(label[i], label[j])
    want = sorted({max(k for k in range(len(p)) for i in range(bad.size) if label[i] == g
                       and d(p[k], p[bad[i]]) <= radius) for g in set(label)})
    assert latest_near(p, w, bad, radius).tolist() == want


def test_resting_on_against_brute_force():
    # every disk whose placement supports lead down (transitively) to a dropped disk, by recursion
    pk = grow(GrowthParams(n=500, width=15.5, seed=3, p_bridge=0.5))
    sup = pk.supports
    drop = [40, 41, 300]

    # breadth-first search over "k was placed against s" from the dropped disks (a bridge's alpha
    # and beta are placed against each other: the graph has 2-cycles)
    above = {}
    for k in range(pk.n):
        for s in sup[k]:
            if s >= 0:
                above.setdefault(int(s), []).append(k)
    seen, todo = set(drop), list(drop)
    while todo:
        for k in above.get(todo.pop(), []):
            if k not in seen:
                seen.add(k)
                todo.append(k)
    want = sorted(seen)
    got = np.flatnonzero(resting_on(sup, drop)).tolist()
    assert got == want and len(want) > 3 * len(drop)      # the disks above come with them
    assert not resting_on(sup, []).any()


# measured (docs/growth.md, ninth pass): this growth (check_radius 2 D, so its windows miss loads
# often) ends with unbalanced disks in its top 4 D; the pruning after it removed 38 of 800 disks
REPAIR_CASE = dict(n=800, width=30.0, seed=7, p_bridge=0.47, mu_max=1.0, admissible_mu=1.0, check_moves=True,
                   check_radius=2.0)


def test_the_front_repair_takes_back_and_regrows_instead_of_pruning():
    plain = grow(GrowthParams(**REPAIR_CASE, repair_front=False))
    rep = grow(GrowthParams(**REPAIR_CASE))
    assert plain.stats["pruned_disks"] > 0 and "front_disks_taken_back" not in plain.stats
    assert rep.stats["front_disks_taken_back"] > 0 and rep.stats["front_regrowths"] >= 1
    assert rep.stats["pruned_disks"] == 0 and rep.n == 800
    assert front_unbalanced(rep.positions, 30.0, 1.0, 4.0).size == 0
    assert admissible(without_closed_rows(contact_network(rep.positions, 30.0)), 1.0).feasible
    _assert_valid_pack(rep.positions[:, 0], rep.positions[:, 1], rep.supports[:, 0], rep.supports[:, 1], 30.0)
    assert _digest(grow(GrowthParams(**REPAIR_CASE))) == _digest(rep)      # deterministic


# measured (docs/growth.md, tenth pass): this growth leaves unbalanced disks 8-9 D under its top, below the
# 4 D the front repair at the end balances (so it takes back nothing); the pruning then removes 285 disks
REPAIR_DEEP_CASE = dict(n=1500, width=30.5, seed=2, p_bridge=0.47, mu_max=1.0, admissible_mu=1.0, check_moves=True,
                        check_radius=2.0)


def test_repairs_during_the_growth_take_back_what_forms_below_the_front():
    from rvlp_hpc.growth.pack import grow_unpruned, prune

    w = REPAIR_DEEP_CASE["width"]
    end_only = grow_unpruned(GrowthParams(**REPAIR_DEEP_CASE))
    assert end_only.stats["front_disks_taken_back"] == 0
    a = admissible(without_closed_rows(contact_network(end_only.positions, w)), 1.0)
    depth = end_only.positions[:, 1].max() - end_only.positions[a.unbalanced, 1]
    assert not a.feasible and depth.max() > 2 * REPAIR_DEEP_CASE["check_radius"] + 1
    assert prune(end_only).stats["pruned_disks"] > 100
    staged = GrowthParams(**REPAIR_DEEP_CASE, repair_every=300, repair_depth=12.0)
    rep = grow(staged)
    # 5 stages of 300, and one more for the disks taken back before the last
    assert rep.stats["repair_stages"] >= 5 and rep.stats["front_disks_taken_back"] > 0
    assert rep.stats["pruned_disks"] == 0 and rep.n == 1500
    assert admissible(without_closed_rows(contact_network(rep.positions, w)), 1.0).feasible
    _assert_valid_pack(rep.positions[:, 0], rep.positions[:, 1], rep.supports[:, 0], rep.supports[:, 1], w)
    assert _digest(grow(staged)) == _digest(rep)      # deterministic


def test_check_mu_checks_the_growth_at_its_own_friction_and_prunes_at_admissible_mu():
    # the deep case checked at 1 and pruned at 2: the same growth as checked and pruned at 1, bit for
    # bit, and its imbalances at 1 (285 disks pruned there) are balanced at 2
    from rvlp_hpc.growth.pack import grow_unpruned

    at1 = grow_unpruned(GrowthParams(**REPAIR_DEEP_CASE))
    kw = dict(REPAIR_DEEP_CASE, admissible_mu=2.0, check_mu=1.0)
    assert _digest(grow_unpruned(GrowthParams(**kw))) == _digest(at1)
    pk = grow(GrowthParams(**kw))
    assert pk.stats["pruned_disks"] == 0 and pk.n == 1500
    assert admissible(without_closed_rows(contact_network(pk.positions, REPAIR_DEEP_CASE["width"])), 2.0).feasible
