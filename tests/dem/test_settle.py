"""settle(): rest, certificate, invariance, hard cases, parameter validation."""
import math

import numpy as np
import pytest

from rvlp_hpc.dem import ContactModel, SettleParams, certify, settle, trajectory
from rvlp_hpc.dem import kernels as K
from rvlp_hpc.dem.sediment import periodic_displacement
from rvlp_hpc.dem.starts import deposition_starts
from rvlp_hpc.errors import UserError

STARTS = deposition_starts(4, 20, seed=3)
STRICT = SettleParams(rest_ke=1e-14, rest_force=1e-6)      # for comparisons at the 1e-9 level


@pytest.mark.parametrize("mu", [0.0, 0.3, 10.0])
def test_settled_pile_is_in_equilibrium_and_stays(mu):
    model = ContactModel(mu=mu)
    res = settle(STARTS[0], model)
    assert res.status == "settled"
    cert = certify(res, model, force_tol=1e-2)
    assert cert.force_ok and cert.stable
    # independent check of the force balance from the contact list (numpy, not the kernel)
    f = np.zeros((20, 2))
    f[:, 1] -= 1.0
    t = np.stack([-res.contacts.normal[:, 1], res.contacts.normal[:, 0]], 1)
    fc = res.contacts.fn[:, None] * res.contacts.normal + res.contacts.ft[:, None] * t
    np.add.at(f, res.contacts.i, fc)
    np.add.at(f, res.contacts.j[res.contacts.j >= 0], -fc[res.contacts.j >= 0])
    # the contact list explains the net forces (up to damping with full- vs half-step velocities)
    assert np.allclose(f, res.forces, atol=1e-3)
    assert np.max(np.hypot(*f.T)) < 0.25                  # instantaneous (tangential springs ring)
    assert res.max_force_residual < 1e-2                  # averaged over the final rest window
    assert np.all(res.contacts.fn >= 0)
    assert np.all(np.abs(res.contacts.ft) <= mu * res.contacts.fn * (1 + 1e-12) + 1e-300)
    if mu == 0.0:
        assert res.mu_min == 0.0 and res.sliding_fraction == 0.0
    else:
        assert res.mu_min == pytest.approx(np.max(np.abs(res.contacts.ft) / res.contacts.fn))
        assert 0 < res.mu_min <= mu * (1 + 1e-12)
    assert res.coordination == pytest.approx(2 * np.sum(res.contacts.j >= 0) / 20 + np.sum(res.contacts.j < 0) / 20)
    assert res.phi == pytest.approx(20 * math.pi / 4 / (4 * 2 * res.positions[:, 1].mean()))
    # run again from the settled state: it does not move (histories restart, so allow spring slack)
    again = settle(res.positions, model, angles=res.angles)
    assert again.status == "settled"
    assert np.max(periodic_displacement(again.positions, res.positions, 4.0)) < 2e-3
    assert again.steps < res.steps


def test_perturbation_test_returns_to_the_same_state():
    model = ContactModel(mu=0.5)
    res = settle(STARTS[1], model)
    cert = certify(res, model, perturb=True, amplitude=1e-3, seed=1)
    assert cert.perturbation_ok is True
    assert cert.perturbation_max_displacement < 0.2


def test_translation_invariance_short_trajectory_across_the_seam():
    model = ContactModel(mu=0.5)
    start = STARTS[2]
    short = SettleParams(dt=1e-4)          # 0.4 tau: before chaos amplifies the round-off of the shift
    st, ref = trajectory(start, model, 4000, every=40, params=short)
    for shift in (0.37, 1.9, 3.99, -0.5):
        shifted = start.copy()
        shifted[:, 0] = (shifted[:, 0] + shift) % 4.0
        st, rec = trajectory(shifted, model, 4000, every=40, params=short)
        dx = rec[:, :, 0] - ref[:, :, 0] - shift
        dx -= 4.0 * np.round(dx / 4.0)
        assert np.max(np.abs(dx)) < 1e-9
        assert np.max(np.abs(rec[:, :, 1:] - ref[:, :, 1:])) < 1e-7


def test_translation_invariance_of_a_settled_pile_across_the_seam():
    """A full floor row (x = 0, 1, 2, 3: touching, also across the seam) and a disk put slightly
    off the pocket above the seam pair (3, 0): it rolls into the pocket at x = 3.5; the same start
    shifted by any x settles into the same, shifted, state."""
    pile = np.array([[0.0, 0.5], [1.0, 0.5], [2.0, 0.5], [3.0, 0.5],
                     [3.56, 0.5 + math.sqrt(1 - 0.44 ** 2) + 1e-3]])
    model = ContactModel(mu=0.5)
    a = settle(pile, model, params=STRICT)
    assert a.status == "settled"
    assert a.positions[4, 0] - a.positions[3, 0] == pytest.approx(0.5, abs=1e-6)   # (the row may roll)
    assert len(a.contacts) == 4 + 3 + 2    # floor, the row (the wedge opens the seam pair), top on two
    for shift in (0.5, 1.7, 3.9):
        shifted = pile.copy()
        shifted[:, 0] = (shifted[:, 0] + shift) % 4.0
        b = settle(shifted, model, params=STRICT)
        assert b.status == "settled"
        d = b.positions - a.positions - np.array([shift, 0.0])
        d[:, 0] -= 4.0 * np.round(d[:, 0] / 4.0)
        # up to the neutral mode of the periodic row (all disks rolling together): ~1e-4 D
        assert np.max(np.abs(d[:, 0] - d[:, 0].mean())) < 1e-6   # (friction: path-dependent at 1e-7)
        assert np.max(np.abs(d[:, 1])) < 1e-6 and abs(d[:, 0].mean()) < 1e-3
        assert np.all((b.positions[:, 0] >= 0) & (b.positions[:, 0] < 4.0))


def test_two_exactly_stacked_disks_compress_by_mg_over_kn():
    model = ContactModel(mu=0.5)
    res = settle(np.array([[1.3, 0.5], [1.3, 1.5]]), model, params=STRICT)
    assert res.status == "settled"
    kn = model.kn
    y0 = 0.5 - 2.0 / kn                  # floor carries 2 mg
    y1 = y0 + 1.0 - 1.0 / kn             # the pair contact carries mg
    assert res.positions[:, 0] == pytest.approx([1.3, 1.3], abs=1e-12)
    assert res.positions[:, 1] == pytest.approx([y0, y1], abs=1e-8)
    assert sorted(res.contacts.fn) == pytest.approx([1.0, 2.0], rel=1e-5)


@pytest.mark.parametrize("x", [0.0, 4.0 - 1e-13, 3.999999])
def test_disk_on_the_floor_at_the_seam(x):
    res = settle(np.array([[x, 0.5], [2.0, 0.5]]), ContactModel(mu=0.5), params=STRICT)
    assert res.status == "settled"
    assert 0.0 <= res.positions[0, 0] < 4.0
    assert min(abs(res.positions[0, 0] - x), 4.0 - abs(res.positions[0, 0] - x)) < 1e-9
    assert res.positions[0, 1] == pytest.approx(0.5 - 1 / 2e5, abs=1e-9)


def test_initial_overlap_small_is_pushed_out_large_is_refused():
    model = ContactModel(mu=0.5)
    res = settle(np.array([[1.0, 0.5], [1.99, 0.5]]), model)       # 0.01 D overlap
    assert res.status == "settled"
    dx = res.positions[1, 0] - res.positions[0, 0]
    assert dx > 1.0 - 1e-5
    with pytest.raises(UserError, match="overlap by 0.1"):
        settle(np.array([[1.0, 0.5], [1.9, 0.5]]), model)
    with pytest.raises(UserError, match="overlap"):
        settle(np.array([[1.0, 0.5], [1.0, 0.5]]), model)          # exactly on top of each other
    with pytest.raises(UserError, match="floor"):
        settle(np.array([[1.0, 0.3]]), model)
    with pytest.raises(UserError, match="overlap"):                 # across the seam
        settle(np.array([[0.1, 0.5], [3.5, 0.5]]), model)


def test_time_step_above_stability_limit_is_unstable_never_a_minimum():
    model = ContactModel(mu=0.5)
    limit = model.stability_limit()
    assert limit == pytest.approx((-100 + math.sqrt(100 ** 2 + 16 * 4e5)) / 8e5)
    res = settle(STARTS[0], model, params=SettleParams(dt=1.01 * limit))
    assert res.status == "unstable" and "stability limit" in res.message and res.steps == 0
    assert not res.is_minimum
    # the same too-large step forced through the kernel: detected while running
    x, y = STARTS[0][:, 0].copy(), STARTS[0][:, 1].copy()
    n = 20
    pi, pj = K.build_list(x, y, 4.0, 0.15, False)
    disks = K.Disks(x, y, np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n))
    pairs = K.PairList(pi, pj, np.zeros(len(pi)), np.zeros(len(pi)))
    ctl = K.Control(1.2 * limit, 100000, 25, 1e-6, 1e-2, 1e-3, 10, 0.05, 0.05, 0.15, False, 1)
    out = K.run(disks, pairs, 4.0, model.coefficients(), ctl, np.zeros((0, n, 6)))
    assert out.status == K.STATUS_UNSTABLE
    assert out.steps < 100000


def test_check_step_force_pass_gives_spring_energy_and_contact_flags():
    """The rest and energy tests take the disk-contact flags and the spring energy from the force
    pass of a check step: equal to elastic_energy() of the updated state (bitwise) and to the
    touching pairs found in numpy."""
    model = ContactModel(mu=0.5)
    res = settle(STARTS[0], model)
    n = 20
    x, y = res.positions[:, 0].copy(), res.positions[:, 1].copy()
    rng = np.random.default_rng(1)
    pi, pj = K.build_list(x, y, 4.0, 0.15, False)
    disks = K.Disks(x, y, np.zeros(n), rng.normal(0, 1e-3, n), rng.normal(0, 1e-3, n), rng.normal(0, 1e-3, n),
                    rng.normal(0, 1e-6, n))
    pairs = K.PairList(pi, pj, rng.normal(0, 1e-6, len(pi)), rng.normal(0, 1e-6, len(pi)))
    f = [np.zeros(n) for _ in range(3)]
    free = np.zeros(n, np.bool_)
    maxdel, e = K.force_pass(disks, pairs, *f, 4.0, model.coefficients(), 3e-4, True, True, free)
    assert e == K.elastic_energy(disks, pairs, 4.0, model.coefficients()) and e > 0
    assert maxdel == K.compute_forces(disks, pairs, *f, 4.0, model.coefficients(), 3e-4, False)
    dx = x[pi] - x[pj]
    dx -= 4.0 * np.round(dx / 4.0)
    touching = np.hypot(dx, y[pi] - y[pj]) < 1.0
    expect = np.ones(n, bool)
    expect[pi[touching]] = False
    expect[pj[touching]] = False
    assert touching.sum() > 20 and np.array_equal(free, expect)


def test_energy_growth_is_detected_at_the_first_check():
    """The energy test (spring energy from the check step's force pass) fires: a bound below the
    start's energy stops the run at the first check with reason 'energy growth' (three disks in
    free fall conserve the energy to round-off)."""
    model = ContactModel(mu=0.5)
    x, y = np.array([0.5, 1.5, 2.5]), np.array([5.0, 7.0, 9.0])
    n = 3
    pi, pj = K.build_list(x, y, 4.0, 0.15, False)
    disks = K.Disks(x, y, np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n))
    pairs = K.PairList(pi, pj, np.zeros(len(pi)), np.zeros(len(pi)))
    ctl = K.Control(1e-4, 100000, 25, 1e-6, 1e-2, 1e-3, 10, 0.05, -1e-9, 0.15, False, 1)
    out = K.run(disks, pairs, 4.0, model.coefficients(), ctl, np.zeros((0, n, 6)))
    assert (out.status, out.reason, out.steps) == (K.STATUS_UNSTABLE, K.REASON_ENERGY, 25)


def test_unstable_run_from_bad_physics_detected_with_stable_dt():
    """A Hertz model with a huge overlap bound and dt at the Hooke limit: instability is caught."""
    model = ContactModel(mu=0.0, law="hertz", kn=2e7)
    res = settle(STARTS[0], model, params=SettleParams(dt=2e-3, max_overlap=0.02))
    assert res.status == "unstable"


def test_step_limit_is_not_a_minimum():
    res = settle(STARTS[0], ContactModel(mu=0.5), params=SettleParams(max_steps=1000))
    assert res.status == "step_limit" and res.steps == 1000 and not res.is_minimum


def test_hertz_law_stacked_disks():
    model = ContactModel(mu=0.5, law="hertz", kn=2e5)
    res = settle(np.array([[1.3, 0.5], [1.3, 1.5]]), model, params=STRICT)
    assert res.status == "settled"
    d_floor = (2.0 / model.kn) ** (2 / 3)      # kn d sqrt(d) = 2 mg
    d_pair = (1.0 / model.kn) ** (2 / 3)
    assert res.positions[0, 1] == pytest.approx(0.5 - d_floor, abs=1e-8)
    assert res.positions[1, 1] - res.positions[0, 1] == pytest.approx(1 - d_pair, abs=1e-8)


def test_cell_list_scene_equals_all_pairs_scene():
    """A wide box (width 24, 120 disks) settled with the cell list equals the brute-force list."""
    rng = np.random.default_rng(5)
    from rvlp_hpc.dem.starts import deposition_start
    start = deposition_start(120, rng, width=24)
    model = ContactModel(mu=0.5)
    st, cells = trajectory(start, model, 3000, every=100, width=24.0)
    import rvlp_hpc.dem.sediment as S
    old = S.BRUTE_MAX_N
    try:
        S.BRUTE_MAX_N = 10 ** 9
        st, brute = trajectory(start, model, 3000, every=100, width=24.0)
    finally:
        S.BRUTE_MAX_N = old
    assert np.max(np.abs(cells - brute)) < 1e-9
    res = settle(start, model, width=24.0)
    assert res.status == "settled" and res.scene == "cells+rotation"
    assert certify(res, model).force_ok


@pytest.mark.parametrize("kwargs,field", [
    (dict(kn=-1.0), "kn"), (dict(mu=-0.1), "mu"), (dict(gamma_n=-1.0), "gamma_n"),
    (dict(gamma_t=float("nan")), "gamma_t"), (dict(law="dmt"), "law"), (dict(kn="1"), "kn"),
    (dict(mu=0.5, kt_over_kn=0.0), "kt_over_kn")])
def test_contact_model_validation(kwargs, field):
    with pytest.raises(UserError, match=field):
        ContactModel(**kwargs)


@pytest.mark.parametrize("kwargs,field", [
    (dict(dt=0.0), "dt"), (dict(rest_ke=-1.0), "rest_ke"), (dict(max_steps=1.5), "max_steps"),
    (dict(check_interval=0), "check_interval"), (dict(max_overlap=0.6), "max_overlap"),
    (dict(skin=float("inf")), "skin"), (dict(rest_disp=0.0), "rest_disp")])
def test_settle_params_validation(kwargs, field):
    with pytest.raises(UserError, match=field):
        SettleParams(**kwargs)


def test_settle_input_validation():
    m = ContactModel()
    with pytest.raises(UserError, match="shape"):
        settle(np.zeros((3, 3)), m)
    with pytest.raises(UserError, match="NaN"):
        settle(np.array([[1.0, np.nan]]), m)
    with pytest.raises(UserError, match="width"):
        settle(np.array([[1.0, 0.5]]), m, width=1.0)
    with pytest.raises(UserError, match="angles"):
        settle(np.array([[1.0, 0.5]]), m, angles=[0.0, 1.0])
