"""The admissibility LP (certify.py) against hand-solvable packs, and `rvlp grow --certify`.

Groove: two disks on the floor at x = 5 -+ s (not touching each other for s > 1/2) and a third
resting on both, its contacts at angle theta = asin(s) from the vertical.  Torque balance of a floor
disk (floor contact and groove contact carry equal and opposite T) and its horizontal balance give
T/N = s / (1 + cos theta) = tan(theta/2) at the groove contacts, N = 1/2 there and 3/2 at the
floor: the forces are unique, and mu_min = tan(theta/2) (the floor contacts need a third of it).
"""
import math
import subprocess
import sys

import numpy as np
import scipy.sparse as sp
import pytest

from rvlp_hpc.growth.certify import (admissible, contact_network, equilibrium_matrix, least_friction,
                                     normal_margin)


def groove(s):
    h = math.sqrt(1 - s * s)
    return np.array([[5 - s, 0.5], [5 + s, 0.5], [5.0, 0.5 + h]])


@pytest.mark.parametrize("s", [0.8, 0.6, 0.5])
def test_groove_mu_min_and_forces(s):
    net = contact_network(groove(s), 10.0)
    theta = math.asin(s)
    mu_exact = math.tan(theta / 2)
    assert least_friction(net, rel_tol=1e-3) == pytest.approx(mu_exact, rel=2e-3)
    assert admissible(net, mu_exact * 1.01).feasible
    bad = admissible(net, mu_exact * 0.99)
    assert not bad.feasible and bad.residual > 0
    # the forces are unique: N = 1/2 in the groove, 3/2 on the floor; T/N = tan(theta/2)
    sol = admissible(net, 1.0)
    groove_c = (net.i == 2) & (net.j >= 0)
    floor_c = net.j < 0
    assert sol.fn[groove_c] == pytest.approx([0.5, 0.5], abs=1e-7)
    assert sol.fn[floor_c] == pytest.approx([1.5, 1.5], abs=1e-7)
    assert np.abs(sol.ft[groove_c]) == pytest.approx([0.5 * mu_exact] * 2, abs=1e-7)
    margin, fn, ft = normal_margin(net, 1.0)
    if s > 0.5:     # unique forces: the max-min normal force is the groove's 1/2
        assert margin == pytest.approx(0.5, abs=1e-7)
    else:           # the floor disks touch: squeezing them together takes some of the groove's load
        assert 0 < margin < 0.5
    a, b = equilibrium_matrix(net)
    assert np.abs(a @ np.concatenate([fn, ft]) - b).max() < 1e-9
    assert np.all(fn >= margin - 1e-9) and np.all(np.abs(ft) <= 1.0 * fn + 1e-9)


def test_touching_groove_has_a_contact_between_the_floor_disks():
    net = contact_network(groove(0.5), 10.0)
    assert len(net) == 5                       # 2 floor + 2 groove + the floor disks touching


def test_disk_on_one_offset_support_needs_tension():
    p = np.array([[5.0, 0.5], [5.3, 0.5 + math.sqrt(1 - 0.09)]])
    net = contact_network(p, 10.0)
    assert least_friction(net) == math.inf
    r = admissible(net, 10.0)
    assert not r.feasible and list(r.unbalanced) == [1] and r.residual > 0.1


def test_frictionless_stack_and_periodic_contacts():
    # a disk straight on top of a floor disk needs no friction; a pair across the periodic seam touches
    p = np.array([[0.2, 0.5], [0.2, 1.5], [9.2, 0.5]])
    net = contact_network(p, 10.0)
    assert sorted(zip(net.i.tolist(), net.j.tolist())) == [(0, -1), (1, 0), (2, -1), (2, 0)]
    assert least_friction(net) == 0.0


def test_cli_certify_statics_and_bad_input(tmp_path):
    out = tmp_path / "p.h5"
    from rvlp_hpc.cli import main
    assert main(["grow", "--n", "80", "--width", "8", "--seed", "2", "--p-bridge", "0", "--floor-margin", "1",
                 "--top-margin", "1", "--out", str(out), "--no-plot"]) == 0
    r = subprocess.run([sys.executable, "-m", "rvlp_hpc.cli", "grow", "--certify", str(out), "--mu", "1",
                        "--no-dem"], capture_output=True, text=True)
    assert "mu_min" in r.stdout and "admissible at mu = 1" in r.stdout, r.stderr
    import h5py
    with h5py.File(out) as f:
        g = f["certificate/mu_1.0"]
        assert bool(g.attrs["admissible"]) == (r.returncode == 0)
        assert g.attrs["dem_status"] == "not run"
    r = subprocess.run([sys.executable, "-m", "rvlp_hpc.cli", "grow", "--certify", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "--certify needs --mu" in r.stderr and "Traceback" not in r.stderr


def test_preloaded_start_is_in_equilibrium():
    """The groove preloaded with its (unique) admissible forces: the DEM's first step sees the target
    contact forces and no net force, and the pack then stays put."""
    from rvlp_hpc.dem import ContactModel, SettleParams, settle
    from rvlp_hpc.growth.preload import compatible_forces, preloaded_start

    net = contact_network(groove(0.8), 10.0)
    model = ContactModel(mu=1.0, gamma_t=50.0)
    fn, ft, _, slack = compatible_forces(net, 1.0, model.kn, interior=0.05)
    assert slack.max() < 1e-9
    assert np.sort(fn) == pytest.approx([0.5, 0.5, 1.5, 1.5], abs=1e-6)
    pos, springs, mismatch = preloaded_start(net, fn, ft, model.kn, model.kt)
    assert mismatch < 1e-12
    first = settle(pos, model, width=10.0, params=SettleParams(max_steps=1), springs=springs)
    assert np.abs(first.forces).max() < 1e-3 and np.abs(first.torques).max() < 1e-4
    assert np.sort(first.contacts.fn) == pytest.approx([0.5, 0.5, 1.5, 1.5], abs=1e-3)
    assert np.sort(np.abs(first.contacts.ft)) == pytest.approx(np.sort(np.abs(ft)), abs=1e-3)
    # unloaded springs instead: the same positions are far from equilibrium at the first step
    cold = settle(pos, model, width=10.0, params=SettleParams(max_steps=1))
    assert np.abs(cold.forces).max() > 0.1


@pytest.mark.parametrize("p_bridge,seed", [(0.05, 1), (0.5, 1), (0.2, 2)])
def test_interior_point_agrees_with_the_simplex(p_bridge, seed):
    """The default LP solver (Clarabel's interior point) against scipy's HiGHS on grown packs, one
    admissible with a margin, one not admissible at any mu, one needing friction: the same decisions,
    the same least residual and margin (unique optima), mu_min within the bisection's 1 %."""
    from rvlp_hpc.growth import GrowthParams, grow
    pack = grow(GrowthParams(n=150 if p_bridge != 0.2 else 200, width=10, p_bridge=p_bridge, seed=seed))
    net = contact_network(pack.positions, 10.0)
    for mu in (1.0, 10.0):
        ip, sx = admissible(net, mu, solver="clarabel"), admissible(net, mu, solver="highs")
        assert ip.feasible == sx.feasible
        assert ip.residual == pytest.approx(sx.residual, rel=1e-5, abs=1e-7)
        if sx.feasible:
            a, b = equilibrium_matrix(net)
            assert np.abs(a @ np.concatenate([ip.fn, ip.ft]) - b).max() < 1e-6     # interior-point tolerance
            assert ip.fn.min() >= 0 and np.all(np.abs(ip.ft) <= mu * ip.fn + 1e-9)
            assert normal_margin(net, mu, solver="clarabel")[0] == pytest.approx(
                normal_margin(net, mu, solver="highs")[0], rel=3e-4, abs=1e-7)
        else:
            assert set(sx.unbalanced) <= set(ip.unbalanced)    # the simplex picks a vertex of the same optimum
        hint = mu if sx.feasible else None
        m_ip, m_sx = (least_friction(net, mu_hint=hint, solver=s) for s in ("clarabel", "highs"))
        assert m_ip == m_sx or m_ip == pytest.approx(m_sx, rel=0.011)


def test_prune_removes_exactly_what_cannot_be_balanced():
    from rvlp_hpc.growth.certify import prune_to_admissible
    # the groove stays whole; a disk on one offset support goes (and only it)
    keep, rounds = prune_to_admissible(groove(0.6), 10.0, 1.0)
    assert keep.all() and rounds == 0
    p = np.vstack([groove(0.6), [[8.0, 0.5], [8.3, 0.5 + math.sqrt(1 - 0.09)]]])
    keep, rounds = prune_to_admissible(p, 10.0, 1.0)
    assert keep.tolist() == [True, True, True, True, False] and rounds == 1
    # below the groove's mu_min = tan(theta/2) its top disk cannot be balanced
    keep, _ = prune_to_admissible(groove(0.6), 10.0, 0.9 * math.tan(math.asin(0.6) / 2))
    assert keep.tolist() == [True, True, False]


def test_admissible_growth_keeps_bridges_whole_and_is_admissible():
    from rvlp_hpc.growth import GrowthParams, grow
    from rvlp_hpc.growth.kernels import KIND_ALPHA, KIND_BETA
    raw = grow(GrowthParams(n=150, width=10, p_bridge=0.5, seed=1))
    assert not admissible(contact_network(raw.positions, 10.0), 10.0).feasible
    pack = grow(GrowthParams(n=150, width=10, p_bridge=0.5, seed=1, admissible_mu=10.0))
    assert 0 < pack.stats["pruned_disks"] == 150 - pack.n
    assert admissible(contact_network(pack.positions, 10.0), 10.0).feasible
    a = np.flatnonzero(pack.kind == KIND_ALPHA)
    assert np.all(pack.kind[a + 1] == KIND_BETA) and np.all(pack.supports[a, 1] == a + 1)
    # the kept disks are the raw pack's, in order; supports renumbered
    kept = np.flatnonzero((raw.positions[:, None, :] == pack.positions[None]).all(axis=2).any(axis=1))
    assert np.array_equal(raw.positions[kept], pack.positions)
    for col in (0, 1):          # every kept support still touches its disk
        s = pack.supports[:, col]
        ok = s >= 0
        d = pack.positions[ok] - pack.positions[s[ok]]
        d[:, 0] -= 10.0 * np.round(d[:, 0] / 10.0)
        assert np.allclose(np.hypot(d[:, 0], d[:, 1]), 1.0, atol=1e-9)


def test_preloaded_relaxation_of_an_admissible_pack_stays_put():
    """A small admissible pack relaxed from its compatible admissible forces: settled, with only
    elastic motion; from unloaded contacts the same pack moves more."""
    from rvlp_hpc.dem import SettleParams
    from rvlp_hpc.growth import Band, GrowthParams, band_limits, grow
    from rvlp_hpc.growth.relax import relax
    pack = grow(GrowthParams(n=200, width=10, p_bridge=0.2, seed=2, admissible_mu=10.0))
    band = band_limits(pack.positions, 10.0, Band(floor_margin=2, top_margin=2))
    pre = relax(pack.positions, 10.0, 10.0, band, params=SettleParams(max_steps=20000), kind=pack.kind,
                preload=True)
    assert pre.preload_mu == 10.0 and pre.status == "settled"
    assert pre.mean_displacement < 2e-3 and abs(pre.delta_phi) < 1e-3


def ring_with_groove():
    """A closed floor row (6 touching disks around a box of width 6) and a disk in the groove of
    disks 2 and 3 (contacts at theta = 30 degrees from the vertical)."""
    floor = np.column_stack([0.5 + np.arange(6.0), np.full(6, 0.5)])
    return np.vstack([floor, [[3.0, 0.5 + math.sqrt(3) / 2]]])


def test_closed_floor_row_carries_no_force_for_elastic_disks():
    """Rigid disks balance the groove frictionlessly through the ring's compression; a closed ring of
    elastic disks whose contacts stay closed cannot be compressed in a box of fixed width (its
    overlaps sum to zero), so without it the groove needs mu = tan(theta/2) = tan(15 deg), as
    two floor disks apart do (test_groove_mu_min_and_forces) -- the same verdict as the compatible
    forces of the preloaded start."""
    from rvlp_hpc.growth.certify import without_closed_rows
    from rvlp_hpc.growth.preload import compatible_forces
    net = contact_network(ring_with_groove(), 6.0)
    flat = (net.j >= 0) & (np.abs(net.normal[:, 1]) < 1e-9)
    assert flat.sum() == 6                          # the ring, across the periodic seam too
    assert least_friction(net) == 0.0               # rigid: the ring holds the groove apart
    elastic = without_closed_rows(net)
    assert len(elastic) == len(net) - 6
    mu_exact = math.tan(math.radians(15))
    assert least_friction(elastic, rel_tol=1e-3) == pytest.approx(mu_exact, rel=2e-3)
    for mu, balanced in ((0.9 * mu_exact, False), (1.1 * mu_exact, True)):
        assert admissible(elastic, mu).feasible == balanced
        slack = compatible_forces(net, mu, 2e5)[3]
        assert (slack.sum() <= 1e-6) == balanced
    # an open row (a gap at the seam) keeps its contacts: nothing to drop, and the chain's ends
    # cannot push back, so the rigid groove needs the same friction
    open_row = contact_network(ring_with_groove(), 6.5)
    assert len(without_closed_rows(open_row)) == len(open_row)
    assert least_friction(open_row, rel_tol=1e-3) == pytest.approx(mu_exact, rel=2e-3)


def test_preloaded_start_keeps_near_pairs_open(monkeypatch):
    """The preload's displacement is the pack's elastic sag; with 10x softer disks (k_n = 2e4 mg/D)
    a 300-disk pack sags by ~0.03 D, which closes pairs that do not touch in the grown pack (the
    10^4-disk failure at k_n = 2e5: 14 pairs, ~460 mg).  Held at zero overlap (preload.NEAR_GAP),
    they stay open and the first DEM step is in balance; with the hold switched off they close."""
    from rvlp_hpc.dem import ContactModel, SettleParams, settle
    from rvlp_hpc.growth import GrowthParams, grow
    from rvlp_hpc.growth import preload
    pack = grow(GrowthParams(n=300, width=10, seed=1, p_bridge=0.35, mu_max=5, admissible_mu=5))
    net = contact_network(pack.positions, 10.0)
    model = ContactModel(mu=10.0, kn=2e4, gamma_t=50.0)
    fn, ft, _, slack = preload.compatible_forces(net, 5.0, model.kn, interior=0.5)
    assert slack.sum() < 1e-4
    network = set(zip(net.i.tolist(), net.j.tolist()))

    def first_step(near_gap):
        monkeypatch.setattr(preload, "NEAR_GAP", near_gap)
        pos, springs, mismatch = preload.preloaded_start(net, fn, ft, model.kn, model.kt)
        assert mismatch < 1e-5
        sag = np.hypot(*(pos - net.positions).T).max()
        step = settle(pos, model, width=10.0, params=SettleParams(max_steps=1), springs=springs)
        new = [f for i, j, f in zip(step.contacts.i, step.contacts.j, step.contacts.fn)
               if (max(i, j), min(i, j)) not in network and (i, j) not in network]
        return sag, np.hypot(*step.forces.T), new

    sag, force, new = first_step(0.0)
    assert sag > 0.02 and new and max(new) > 10.0 and force.max() > 10.0
    sag, force, new = first_step(0.02)
    assert sag > 0.02 and not new
    assert force.max() < 1.0 and force.mean() < 0.05


def test_residual_is_located_on_the_disks_that_carry_it_not_on_the_interior_point_tails():
    """A large programme's interior-point solution leaves ~1e-6 mg of slack on every disk; the
    disks that need a residual are those above LOCATE_REL of the largest slack (with only the
    absolute RESIDUAL_TOL every disk was "unbalanced" and the pruning removed the top disk per
    round: docs/growth.md, sixth pass).  Here disks hang after their supports are removed: the
    located set is small, contains the hanging disks, and carries the whole residual."""
    from rvlp_hpc.growth import GrowthParams, grow
    from rvlp_hpc.growth.certify import (RESIDUAL_TOL, _residual_programme, cone_matrix,
                                         unbalanced_disks, without_closed_rows)
    pk = grow(GrowthParams(n=3000, width=55.0, seed=1, p_bridge=0.35, mu_max=1.0))
    p, sup = pk.positions, pk.supports
    # the state after four rounds of the old pruning of this pack (its culprits, bridges whole):
    # disks that lost a support hang, 35 mg of residual
    keep = np.ones(pk.n, bool)
    partner = pk.bridge_partner()
    for drop in ([57, 110, 2953, 2959, 2967, 2983, 2998], [108, 212, 2923, 2939, 2955, 2969, 2972],
                 [176, 229, 284, 2915, 2935, 2976], [193, 215, 216, 231, 336, 354]):
        mate = partner[drop]
        keep[drop] = False
        keep[mate[mate >= 0]] = False
    held = np.flatnonzero(~keep)
    idx = np.flatnonzero(keep)
    net = without_closed_rows(contact_network(p[idx], 55.0))
    g, b = cone_matrix(net, 1.0)
    slack = _residual_programme(net, 1.0, g, b, "clarabel")[2]
    tails = slack > RESIDUAL_TOL
    located = unbalanced_disks(slack)
    assert tails.sum() > 1000                  # the tails exist: the absolute bound alone fails
    assert 0 < located.sum() < 60
    assert slack[located].sum() >= 0.999 * slack.sum() and slack.sum() > 30
    orphans = np.flatnonzero(np.isin(sup[idx], held).any(axis=1))
    assert located[orphans].any()              # a disk that lost a support is among them
    # spread thinner than the tolerance everywhere: those carrying at least half the largest
    thin = np.full(10, 1e-8)
    thin[3] = 3e-8
    assert np.flatnonzero(unbalanced_disks(thin)).tolist() == [3]


def test_clarabel_that_stops_without_progress_is_run_again_with_more_regularisation(monkeypatch):
    # the compatible-force programme of a 10^4-disk pack (mu_g 0.5) stopped with InsufficientProgress
    # at clarabel's default regularisation and solved at 1e-7: the retry path, on a small programme
    import clarabel

    from rvlp_hpc.growth import certify

    real, seen = clarabel.DefaultSolver, []

    class Stalls:
        def __init__(self, p, q, a, b, cones, settings):
            seen.append(settings.static_regularization_constant)
            self.inner = real(p, q, a, b, cones, settings)

        def solve(self):
            sol = self.inner.solve()
            if len(seen) == 1:
                class Stalled:
                    status = "SolverStatus.InsufficientProgress"
                    x = sol.x
                return Stalled()
            return sol

    monkeypatch.setattr(clarabel, "DefaultSolver", Stalls)
    a_eq = sp.csr_matrix(np.array([[1.0, 1.0]]))
    res = certify.solve_lp(np.array([1.0, 2.0]), a_eq, np.array([1.0]), solver="clarabel")
    assert seen == list(certify.CLARABEL_REGULARIZATION)
    assert res.status == "optimal" and res.x == pytest.approx([1.0, 0.0], abs=1e-6)


def test_preloaded_start_from_the_programmes_displacements():
    """Given the compatible-force programme's own displacements u, the preloaded start is u plus a
    damped Newton correction of the nonlinear mismatch only: the disks stay within 1e-3 D of
    positions + u, the overlaps match fn / kn, and the first DEM step is in balance.  The gain of
    the damped correction along any mode of B is at most 1 / (2 sqrt(DAMPED_EPS)) = 50, where the
    undamped re-solve's is 1 / (2 sqrt(1e-9)) ~ 1.6e4 (the 10^4-disk pack at p_bridge 0.15: 0.69 D
    displacements, docs/growth.md eighth pass): checked on the worst mode of this pack's B."""
    from rvlp_hpc.dem import ContactModel, SettleParams, settle
    from rvlp_hpc.growth import GrowthParams, grow
    from rvlp_hpc.growth import preload
    pack = grow(GrowthParams(n=300, width=10, seed=1, p_bridge=0.35, mu_max=5, admissible_mu=5))
    net = contact_network(pack.positions, 10.0)
    model = ContactModel(mu=10.0, gamma_t=50.0)
    fn, ft, u, slack = preload.compatible_forces(net, 5.0, model.kn, interior=0.5)
    assert slack.sum() < 1e-4
    pos, springs, mismatch = preload.preloaded_start(net, fn, ft, model.kn, model.kt, u=u)
    assert mismatch < 1e-6
    assert np.abs(pos - net.positions - u.reshape(-1, 2)).max() < 1e-3
    step = settle(pos, model, width=10.0, params=SettleParams(max_steps=1), springs=springs)
    assert np.hypot(*step.forces.T).max() < 1.0
    # the damped step's gain on a rhs along B's left singular vector of singular value s is
    # s / (s^2 + eps): at most 50 for eps = DAMPED_EPS, ~1.6e4 undamped near s = sqrt(1e-9)
    b = preload._overlap_matrix(net)
    rhs = np.random.default_rng(0).normal(0.0, 1e-6, b.shape[0])
    for eps, bound in ((preload.DAMPED_EPS, 50.0), (1e-9, 1.6e4)):
        du = preload._least_norm(b, rhs, eps)
        assert np.linalg.norm(du) <= bound * np.linalg.norm(rhs) * (1 + 1e-9)
    assert np.linalg.norm(preload._least_norm(b, rhs, preload.DAMPED_EPS)) < np.linalg.norm(preload._least_norm(b, rhs, 1e-9))
