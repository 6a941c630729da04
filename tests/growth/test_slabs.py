"""The slab-by-slab certificate (growth/slabs.py) against hand-solvable packs and against the
whole-pack programme (certify.py) on grown packs."""
import math

import numpy as np
import pytest

from rvlp_hpc.errors import UserError
from rvlp_hpc.growth import GrowthParams, grow, slabs
from rvlp_hpc.growth.certify import (admissible, certify_statics, contact_network, least_friction, normal_margin,
                                     prune_to_admissible, without_closed_rows)


def test_stack_passes_the_weight_down_exactly():
    """A vertical stack of 10 disks: the contact under disk k carries the 10 - k disks above it
    (unique forces, frictionless); slabs of 2 D without buffer must reproduce them."""
    p = np.column_stack([np.full(10, 3.0), 0.5 + np.arange(10.0)])
    net = contact_network(p, 8.0)
    res = slabs.slab_pass(net, 0.5, slabs.SlabPlan(2.0, 0.0))
    assert res.feasible and res.slabs == 5 and res.imbalance < 1e-7
    assert res.fn == pytest.approx(10.0 - net.i, abs=1e-6) and np.abs(res.ft).max() < 1e-6   # i: the upper disk
    margin = slabs.slab_pass(net, 0.5, slabs.SlabPlan(2.0, 0.0), objective="margin").margin
    assert margin == pytest.approx(1.0, abs=1e-6)           # the top contact carries one disk
    assert least_friction(net, feasible=slabs.slab_feasible(net, slabs.SlabPlan(2.0, 0.0))) == 0.0


def test_groove_needs_its_supports_in_the_buffer():
    """A disk in the groove of two floor disks (test_certify: forces unique, mu_min = tan(theta/2)).
    In a slab of its own the top disk's least-load forces lean on friction more than the floor
    disks can carry, so without a buffer (and no merge) the decomposition fails spuriously; with the
    floor disks in its buffer, or merged with the slab below, it is exact."""
    s = 0.6
    p = np.array([[5 - s, 0.5], [5 + s, 0.5], [5.0, 0.5 + math.sqrt(1 - s * s)]])
    net = contact_network(p, 10.0)
    mu_exact = math.tan(math.asin(s) / 2)
    alone, buffered = slabs.SlabPlan(0.5, 0.0, merge=0), slabs.SlabPlan(0.5, 1.0)
    assert not slabs.slab_pass(net, 1.05 * mu_exact, alone).feasible
    merged = slabs.slab_pass(net, 1.05 * mu_exact, slabs.SlabPlan(0.5, 0.0))
    assert merged.feasible and merged.slabs == 3        # slab 1 failed alone, then slabs 0-1 together
    res = slabs.slab_pass(net, 1.05 * mu_exact, buffered)
    assert res.feasible and res.slabs == 2
    assert np.sort(res.fn) == pytest.approx([0.5, 0.5, 1.5, 1.5], abs=1e-6)
    assert least_friction(net, rel_tol=1e-3, feasible=slabs.slab_feasible(net, buffered)) == \
        pytest.approx(mu_exact, rel=2e-3)
    assert not slabs.slab_pass(net, 0.95 * mu_exact, buffered).feasible


def _check_admissible_forces(mu, res):
    assert res.fn.min() >= -1e-9 and np.all(np.abs(res.ft) <= mu * res.fn + 1e-7)
    assert res.imbalance < 1e-5


def test_slabs_agree_with_the_whole_pack_on_an_admissible_pack():
    """1000 disks (W = 32, p_bridge 0.35) grown and pruned at mu = 5, certified at 10 and 5: the
    same verdicts; the assembled slab forces balance every disk within the cones; the slab margin
    (a lower bound) equals the whole pack's to 1e-4; mu_min within the 1 % bisection tolerance
    (the slab value can only be larger: its solutions are admissible ones)."""
    pk = grow(GrowthParams(n=1000, width=32, seed=1, p_bridge=0.35, mu_max=5, admissible_mu=5))
    net = contact_network(pk.positions, 32.0)
    plan = slabs.SlabPlan(6.0, 3.0)
    for mu in (10.0, 5.0):
        res = slabs.slab_pass(net, mu, plan)
        assert res.feasible == admissible(net, mu).feasible is True
        assert res.slabs > 4
        _check_admissible_forces(mu, res)
    whole = normal_margin(net, 10.0)[0]
    lower = slabs.slab_pass(net, 10.0, plan, objective="margin").margin
    assert lower <= whole * (1 + 1e-4) and lower == pytest.approx(whole, rel=1e-4)
    c_whole = certify_statics(pk.positions, 32.0, 10.0, plan=None, with_margins=False)[0]
    c_slab = certify_statics(pk.positions, 32.0, 10.0, plan=plan, with_margins=False)[0]
    assert c_slab.method.startswith("slabs") and c_whole.method == "whole pack"
    assert c_whole.mu_min * 0.99 <= c_slab.mu_min <= c_whole.mu_min * 1.011
    below = 0.97 * c_whole.mu_min        # well below mu_min: both say no
    assert not slabs.slab_pass(net, below, plan, residual=False).feasible
    assert not admissible(net, below, residual=False).feasible


def test_slabs_agree_with_the_whole_pack_on_an_inadmissible_pack():
    """The raw growth (p_bridge 0.5) is not admissible at any mu (a bridge carries a later disk at
    the top): the same verdict, found in the top window (exact); the slab residual bounds the least
    residual from above (within 1 % here), every disk it names is one the whole programme names,
    and mu_min = inf for both.  Pruned to admissible at 10, both say admissible (the slabs needed
    merges: without them the loads from above left lower slabs infeasible)."""
    pk = grow(GrowthParams(n=600, width=20, seed=3, p_bridge=0.5))
    net = contact_network(pk.positions, 20.0)
    whole = admissible(net, 10.0)
    res = slabs.slab_pass(net, 10.0, slabs.SlabPlan(5.0, 2.5))
    assert not whole.feasible and not res.feasible and res.exact
    assert res.residual >= whole.residual * (1 - 1e-4)
    assert res.residual == pytest.approx(whole.residual, rel=0.01)
    named = set(np.flatnonzero(res.slack > 1e-6).tolist())
    assert named and named <= set(whole.unbalanced.tolist())
    c = certify_statics(pk.positions, 20.0, 10.0, plan=slabs.SlabPlan(5.0, 2.5), with_margins=False)[0]
    assert not c.admissible and c.exact and c.mu_min == math.inf and set(c.unbalanced) == named
    keep, _ = prune_to_admissible(pk.positions, 20.0, 10.0, partner=pk.bridge_partner())
    pruned = contact_network(pk.positions[keep], 20.0)
    assert admissible(pruned, 10.0).feasible
    assert slabs.slab_pass(pruned, 10.0, slabs.SlabPlan(5.0, 2.5)).feasible
    assert not slabs.slab_pass(pruned, 10.0, slabs.SlabPlan(5.0, 2.5, merge=0)).feasible
    # pruning slab by slab from the top (what grow() does above 5000 disks, re-solving only the
    # slabs a removal touches) removes the same disks here and leaves a whole-admissible pack
    keep_s, rounds = prune_to_admissible(pk.positions, 20.0, 10.0, partner=pk.bridge_partner(),
                                         plan=slabs.SlabPlan(5.0, 2.5))
    assert rounds > 0 and np.array_equal(keep_s, keep)
    merged = slabs.slab_pass(without_closed_rows(net), 10.0, slabs.SlabPlan(5.0, 2.5, local=()),
                             partner=pk.bridge_partner())      # the merging scheme: the same pruning
    assert np.array_equal(~merged.removed, keep) and merged.merges > 0 and merged.local_windows == 0
    assert admissible(contact_network(pk.positions[keep_s], 20.0), 10.0).feasible


def test_plan_validation_and_auto_plan():
    for bad in (0.2, -1.0, math.nan, math.inf, True, "3"):
        with pytest.raises(UserError, match="slab height"):
            slabs.SlabPlan(bad, 1.0)
    with pytest.raises(UserError, match="slab buffer"):
        slabs.SlabPlan(5.0, -1.0)
    with pytest.raises(UserError, match="slab merge"):
        slabs.SlabPlan(5.0, 1.0, merge=-1)
    for bad in ((0.0,), (math.inf,), (True,), "3", None):
        with pytest.raises(UserError, match="slab local radii"):
            slabs.SlabPlan(5.0, 1.0, local=bad)
    assert slabs.SlabPlan(5.0, 1.0, local=[2, 4]).local == (2.0, 4.0)
    plan = slabs.SlabPlan.auto(100.0)
    assert plan.height == pytest.approx(slabs.SLAB_DISKS / (slabs.DISKS_PER_AREA * 100.0))
    assert plan.buffer == pytest.approx(plan.height / 2)
    assert slabs.SlabPlan.auto(10_000.0).height == slabs.MIN_SLAB_HEIGHT == 10.0


def _columns_with_a_bad_disk(width=40.0, columns=36, height=20, theta=math.radians(75)):
    """Square columns of touching disks on an open floor row (admissible frictionless: the weight
    goes straight down), and a disk alpha resting on the right side of the last column at theta from
    the vertical with no other contact (a single offset contact cannot balance a weight at any mu),
    its bridge partner beta alone on the floor.  alpha, beta are the last two disks."""
    x, y = np.meshgrid(0.5 + np.arange(columns), 0.5 + np.arange(height))
    p = np.column_stack([x.ravel(), y.ravel()])
    r = np.array([columns - 0.5, 9.5])                    # the support of alpha, in the middle of the pack
    alpha = r + [math.sin(theta), math.cos(theta)]
    beta = [width - 1.5, 0.5]
    p = np.vstack([p, alpha, beta])
    partner = np.full(len(p), -1)
    partner[-2], partner[-1] = len(p) - 1, len(p) - 2
    return p, partner


def test_local_pruning_removes_a_bad_bridge_after_the_local_window_and_the_merges_fail():
    """The bad disk sits in the middle slab: the slab alone is infeasible, a window of the disks above
    within 3 D of it is infeasible too, and so are the slabs above merged with it, so the bridge is
    removed; the merging scheme (local=()) removes the same two disks; the rest is admissible."""
    p, partner = _columns_with_a_bad_disk()
    net = contact_network(p, 40.0)
    assert not admissible(net, 1.0).feasible and set(admissible(net, 1.0).unbalanced.tolist()) == {len(p) - 2}
    local = slabs.slab_pass(net, 1.0, slabs.SlabPlan(4.0, 1.0, local=(3.0,)), partner=partner)
    merged = slabs.slab_pass(net, 1.0, slabs.SlabPlan(4.0, 1.0, local=()), partner=partner)
    assert np.flatnonzero(local.removed).tolist() == [len(p) - 2, len(p) - 1]
    assert np.array_equal(local.removed, merged.removed)
    assert local.local_windows == 1 and local.merges >= 1 and local.local_rounds == 0 and local.prune_rounds == 1
    assert merged.merges >= 1 and merged.local_windows == 0
    kept = contact_network(p[~local.removed], 40.0)
    assert admissible(kept, 1.0).feasible
    keep, _ = prune_to_admissible(p, 40.0, 1.0, partner=partner, plan=slabs.SlabPlan(4.0, 1.0))
    assert np.array_equal(keep, ~local.removed)


def test_local_window_keeps_what_the_loads_above_can_balance():
    """A spurious slab failure (the groove of test_groove_needs_its_supports_in_the_buffer: the top
    disk's least-load forces lean on more friction than the floor disks can give) is resolved by
    freeing the disk above (local window), without removing anything or merging."""
    s = 0.6
    p = np.array([[5 - s, 0.5], [5 + s, 0.5], [5.0, 0.5 + math.sqrt(1 - s * s)]])
    net = contact_network(p, 10.0)
    mu = 1.05 * math.tan(math.asin(s) / 2)
    res = slabs.slab_pass(net, mu, slabs.SlabPlan(0.5, 0.0, local=(2.0,)), partner=np.full(3, -1))
    assert res.feasible and not res.removed.any() and res.merges == 0 and res.local_windows == 1
    assert np.sort(res.fn) == pytest.approx([0.5, 0.5, 1.5, 1.5], abs=1e-6)
    _check_admissible_forces(mu, res)


def test_the_slab_pruning_merges_before_it_removes_from_a_whole_admissible_pack():
    """Thin slabs fix forces the slabs below cannot carry.  On this whole-admissible pack (800 disks,
    test_checked.REPAIR_CASE) the pruning with 2 D slabs and only local windows removed 747 disks
    (measured before the ninth pass); solving the slabs above merged when the local window fails
    removes none."""
    from tests.growth.test_checked import REPAIR_CASE

    pk = grow(GrowthParams(**REPAIR_CASE))
    net = without_closed_rows(contact_network(pk.positions, 30.0))
    assert admissible(net, 1.0).feasible
    res = slabs.slab_pass(net, 1.0, slabs.SlabPlan(2.0, 1.0, local=(2.0,)), partner=pk.bridge_partner())
    assert not res.removed.any() and res.feasible
    assert res.local_windows > 0 and res.merges > 0      # the local windows failed somewhere; merging resolved it


def test_the_window_tolerance_scales_with_the_loads_the_window_carries():
    from rvlp_hpc.growth.certify import RESIDUAL_TOL
    from rvlp_hpc.growth.slabs import window_tolerance
    # a window at the top (weights only, 1 mg each): the absolute tolerance
    assert window_tolerance(np.array([0.0, -1.0, 0.0, 0.0, -1.0, 0.0])) == RESIDUAL_TOL
    assert window_tolerance(np.zeros(0)) == RESIDUAL_TOL
    # 300 D down (docs/growth.md, tenth pass): loads of ~300 mg; the solver's 6e-6 mg per disk passes,
    # the real 0.026 mg imbalance does not
    tol = window_tolerance(np.array([-1.0, 250.0, -300.0]))
    assert tol == pytest.approx(300 * RESIDUAL_TOL) and 6e-6 < tol < 0.026
