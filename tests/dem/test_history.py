"""The two tangential-history sub-models (ContactModel.history) against analytic results, at the
kernel level: the spring force of a loaded contact, the stick-slip threshold, and what happens to
the history when the contact turns (rotate: its length is kept; project: shortened by cos of the
turn)."""
import math

import numpy as np
import pytest

from rvlp_hpc.dem import ContactModel, SettleParams, settle, trajectory
from rvlp_hpc.dem import kernels as K
from rvlp_hpc.dem.starts import deposition_starts
from rvlp_hpc.errors import UserError

MODEL = ContactModel(mu=0.5)
C = MODEL.coefficients()
DELTA = 1e-4                       # overlap, D: fn = kn delta = 20 mg
FN = MODEL.kn * DELTA
Y0 = 10.0                          # far above the floor


def two_disks(phi, vel=(0.0, 0.0)):
    """Disk 0 at distance 1 - DELTA from disk 1 (at (2, Y0)) in the direction phi; disk 0 moving
    with ``vel``, disk 1 at rest, no spin."""
    r = 1.0 - DELTA
    x = np.array([2.0 + r * math.cos(phi), 2.0])
    y = np.array([Y0 + r * math.sin(phi), Y0])
    z = np.zeros(2)
    return K.Disks(x, y, z.copy(), np.array([vel[0], 0.0]), np.array([vel[1], 0.0]), z.copy(), z.copy())


def pair_list(rotating, h):
    """The one-entry list (0, 1) with history h: a number along t (rotate) or the 2-vector (project)."""
    pi, pj = np.array([0]), np.array([1])
    if rotating:
        return K.RotatingPairList(pi, pj, np.array([float(h)]))
    return K.PairList(pi, pj, np.array([float(h[0])]), np.array([float(h[1])]))


def forces(d, pl, dt=1e-4, update=True):
    f = [np.zeros(2) for _ in range(3)]
    K.compute_forces(d, pl, *f, 10.0, C, dt, update)
    f[1] += 1.0                        # gravity out
    return f


@pytest.mark.parametrize("s0", [2e-5, -3e-5])
def test_loaded_contact_spring_force_is_kt_times_elongation_in_both_submodels(s0):
    """At rest with elongation s0 along t (below the cap mu fn = 10 mg: kt |s0| <= 1.7 mg): normal
    force kn delta along n, tangential -kt s0 along t, torque on each disk -(D/2) f_t."""
    phi = 0.7
    n = np.array([math.cos(phi), math.sin(phi)])
    t = np.array([-n[1], n[0]])
    want = FN * n - MODEL.kt * s0 * t
    for pl in (pair_list(True, s0), pair_list(False, s0 * t)):
        fx, fy, tq = forces(two_disks(phi), pl, update=False)
        assert np.allclose([fx[0], fy[0]], want, rtol=1e-9, atol=0)
        assert np.allclose([fx[1], fy[1]], -want, rtol=1e-9, atol=0)
        assert tq == pytest.approx([0.5 * MODEL.kt * s0] * 2, rel=1e-9)


@pytest.mark.parametrize("rotating", [True, False])
def test_capped_contact_slides_at_mu_fn_and_keeps_the_elastic_part(rotating):
    """Elongation beyond the Coulomb cap: |f_t| = mu fn exactly and the history is reset to
    mu fn / kt (gamma_t = 0), with its sign."""
    phi = -0.4
    n = np.array([math.cos(phi), math.sin(phi)])
    t = np.array([-n[1], n[0]])
    s0 = -2.0 * MODEL.mu * FN / MODEL.kt
    pl = pair_list(rotating, s0 if rotating else s0 * t)
    fx, fy, tq = forces(two_disks(phi), pl, update=False)
    f = np.array([fx[0], fy[0]])
    assert f @ n == pytest.approx(FN, rel=1e-12)
    assert f @ t == pytest.approx(MODEL.mu * FN, rel=1e-12)      # -kt s0 > 0, capped
    h = pl.h[0] if rotating else np.array([pl.hx[0], pl.hy[0]]) @ t
    assert h == pytest.approx(-MODEL.mu * FN / MODEL.kt, rel=1e-12)


@pytest.mark.parametrize("theta", [0.05, 0.3])
def test_turning_a_loaded_contact_keeps_its_history_rotate_or_shortens_it_by_cos_project(theta):
    """The pair turned rigidly by theta (no relative motion, so no increment): the rotating history
    keeps s0 exactly, the projected one becomes s0 cos(theta) along the new tangent."""
    s0 = 4e-5
    phi = 1.1
    t0 = np.array([-math.sin(phi), math.cos(phi)])
    rot, proj = pair_list(True, s0), pair_list(False, s0 * t0)
    d = two_disks(phi + theta)
    fr = forces(d, rot)
    fp = forces(d, proj)
    t1 = np.array([-math.sin(phi + theta), math.cos(phi + theta)])
    assert rot.h[0] == s0
    hp = np.array([proj.hx[0], proj.hy[0]])
    assert hp @ t1 == pytest.approx(s0 * math.cos(theta), rel=1e-12)
    assert abs(hp @ np.array([math.cos(phi + theta), math.sin(phi + theta)])) < 1e-20   # tangential
    assert np.array([fr[0][0], fr[1][0]]) @ t1 == pytest.approx(-MODEL.kt * s0, rel=1e-9)
    assert np.array([fp[0][0], fp[1][0]]) @ t1 == pytest.approx(-MODEL.kt * s0 * math.cos(theta), rel=1e-9)


def test_disk_rolling_and_slipping_around_a_fixed_disk_sticks_then_slips_at_mu():
    """Disk 0 driven around disk 1 (held) at constant overlap and angular speed Omega, spinning so
    that its contact point slips slowly, v_t = r Omega - omega_0 / 2 = u: the contact turns by
    Omega dt per step while the spring grows by u dt.  Rotating history: f_t = -kt u dt k after k
    steps until mu fn (k* = mu fn / (kt u dt), a turn of ~1.7 rad), then -mu fn.  Projected history:
    a_k = c a_(k-1) + u dt, c = cos(Omega dt), i.e. u dt (1 - c^k) / (1 - c), which is 0.5 % short
    when the rotating one slips."""
    dt, omega, u = 1e-4, 100.0, 0.01
    r = 1.0 - DELTA
    rot, proj = pair_list(True, 0.0), pair_list(False, (0.0, 0.0))
    c = math.cos(omega * dt)
    kstar = MODEL.mu * FN / (MODEL.kt * u * dt)        # 175 steps
    ft_rot, ft_proj = [], []
    steps = np.arange(1, 260)
    for k in steps:
        phi = k * omega * dt
        t = np.array([-math.sin(phi), math.cos(phi)])
        d = two_disks(phi, vel=r * omega * t)
        d.om[0] = 2 * (r * omega - u)
        for pl, out in ((rot, ft_rot), (proj, ft_proj)):
            fx, fy, _ = forces(d, pl, dt)
            out.append(np.array([fx[0], fy[0]]) @ t)
    ft_rot, ft_proj = np.array(ft_rot), np.array(ft_proj)
    stick = steps < kstar - 1
    assert np.allclose(ft_rot[stick], -MODEL.kt * u * dt * steps[stick], rtol=1e-9)
    assert np.allclose(ft_rot[steps > kstar + 1], -MODEL.mu * FN, rtol=1e-12)
    a = u * dt * (1 - c ** steps) / (1 - c)
    assert np.allclose(ft_proj[stick], -MODEL.kt * a[stick], rtol=1e-8)
    last = np.flatnonzero(stick)[-1]
    assert 0.994 < ft_proj[last] / ft_rot[last] < 0.996
    assert ft_proj[-1] == pytest.approx(-MODEL.mu * FN, rel=1e-9)     # slips too, a few steps later


@pytest.mark.parametrize("rotating", [True, False])
def test_disk_dragged_on_the_floor_sticks_then_slips_at_mu(rotating):
    """The floor contact (the same in both sub-models: its normal never turns): a disk pressed into
    the floor by delta, dragged at speed v without spin: f_x = -kt v t until mu fn, then -mu fn."""
    dt, v = 1e-4, 0.2
    x, y = np.array([1.0]), np.array([0.5 - DELTA])
    z = np.zeros(1)
    d = K.Disks(x, y, z.copy(), np.array([v]), z.copy(), z.copy(), z.copy())
    empty = np.zeros(0, np.int64)
    pl = K.RotatingPairList(empty, empty, np.zeros(0)) if rotating else K.PairList(empty, empty, np.zeros(0), np.zeros(0))
    kstar = MODEL.mu * FN / (MODEL.kt * v * dt)
    for k in range(1, 200):
        f = [np.zeros(1) for _ in range(3)]
        K.compute_forces(d, pl, *f, 10.0, C, dt, True)
        if k < kstar - 1:
            assert f[0][0] == pytest.approx(-MODEL.kt * v * dt * k, rel=1e-9)
        elif k > kstar + 1:
            assert f[0][0] == pytest.approx(-MODEL.mu * FN, rel=1e-12)
        assert f[1][0] == pytest.approx(FN - 1.0, rel=1e-12)


def test_rotate_and_project_agree_on_a_collision_and_differ_on_a_rolling_pile():
    """An oblique spinning collision turns its contact little: the two sub-models agree to 1e-9
    (project is the LAMMPS-matched one, tests/dem/test_lammps.py), which checks the signs of the
    rotating form (v_t, torque) against an independent implementation; over a whole sedimentation
    they are different runs (chaos), both at rest."""
    pos = np.array([[3.0, 30.0], [3.9, 30.6]])
    vel = np.array([[0.8, 0.3], [-0.5, -0.4]])
    fine = SettleParams(dt=1e-5)
    runs = [trajectory(pos, ContactModel(mu=0.5, history=h), 20000, every=50, width=10.0, params=fine,
                       velocities=vel, omegas=[2.0, -1.0])[1] for h in ("rotate", "project")]
    assert abs(runs[0][-1, 0, 2] - 0.8) > 0.5                    # the disks did collide
    assert 1e-13 < np.max(np.abs(runs[0] - runs[1])) < 1e-9
    start = deposition_starts(1, 20, seed=3)[0]
    a, b = (settle(start, ContactModel(mu=0.5, history=h)) for h in ("rotate", "project"))
    assert a.status == b.status == "settled" and not np.array_equal(a.positions, b.positions)
    assert a.mu_min <= 0.5 + 1e-9 and a.max_force_residual < 1e-2


def test_preloaded_springs_give_the_same_start_forces_in_both_submodels():
    """settle(springs=...) takes elongation vectors; the rotating list keeps their tangential
    component: the forces of the first evaluation agree with the projected list's."""
    from rvlp_hpc.dem.sediment import pair_list as make_list
    phi = 0.9
    d = two_disks(phi)
    t = np.array([-math.sin(phi), math.cos(phi)])
    h = 3e-5 * t
    springs = (np.array([0]), np.array([1]), np.array([h[0]]), np.array([h[1]]), np.zeros(2))
    pi, pj = np.array([0]), np.array([1])
    f = [forces(d, make_list(ContactModel(mu=0.5, history=hist), d.x, d.y, 10.0, pi, pj, springs), update=False)
         for hist in ("rotate", "project")]
    assert np.allclose(np.ravel(f[0]), np.ravel(f[1]), rtol=1e-12, atol=1e-15)
    assert f[0][0][0] != 0.0


def test_history_submodel_is_validated():
    with pytest.raises(UserError, match="history must be one of rotate, project"):
        ContactModel(history="spin")
    assert ContactModel().history == "rotate"


# main 6bd7790 (the projected history, before the key existed): the final state of the oblique
# spinning collision below (x, y, vx, vy, omega, theta per disk), printed with repr
MAIN_COLLISION_END = [
    [3.0062087299801696, 29.916195204162687, -0.28223348287127364, -0.7715062531679251, 1.5459687477476023,
     0.33561375606673705],
    [3.9537912700255435, 30.623804795837305, 0.582233482871276, 0.2715062531681216, -1.4540312522523977,
     -0.26438624393321514]]


def test_projected_history_reproduces_main_bit_for_bit():
    """history = "project" is main's arithmetic exactly (benchmarks/compare_dem_outputs.py checks 838
    arrays of settle() against a main tree; this is one of them, stored)."""
    pos = np.array([[3.0, 30.0], [3.9, 30.6]])
    vel = np.array([[0.8, 0.3], [-0.5, -0.4]])
    _, rec = trajectory(pos, ContactModel(mu=0.5, history="project"), 20000, every=20000, width=10.0,
                        params=SettleParams(dt=1e-5), velocities=vel, omegas=[2.0, -1.0])
    assert rec[-1].tolist() == MAIN_COLLISION_END
