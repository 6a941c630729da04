"""DEM against analytic results: binary collisions, friction/rolling, energy and momentum."""
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from rvlp_hpc.dem import ContactModel, SettleParams, trajectory
from rvlp_hpc.dem.starts import deposition_starts

FINE = SettleParams(dt=1e-6, max_overlap=0.1, max_initial_overlap=0.01)


def clipped_oscillator(w0sq, gamma, v0, g=0.0):
    """Exact rebound of x'' = g - gamma x' - w0^2 x, x(0)=0, x'(0)=v0 > 0, with the force
    w0^2 x + gamma x' clipped at zero (never attractive).  Returns (contact duration, exit speed)."""
    eta = gamma / 2
    w = math.sqrt(w0sq - eta * eta)
    a = -g / w0sq
    b = (v0 + eta * a) / w

    def x(t):
        return g / w0sq + math.exp(-eta * t) * (a * math.cos(w * t) + b * math.sin(w * t))

    def xd(t):
        e = math.exp(-eta * t)
        return e * ((-eta * a + w * b) * math.cos(w * t) + (-eta * b - w * a) * math.sin(w * t))

    def force(t):
        return w0sq * x(t) + gamma * xd(t)

    ts = np.linspace(1e-9, 1.5 * math.pi / w, 20001)
    f = np.array([force(t) for t in ts])
    k = int(np.argmax(f < 0))
    tstar = brentq(force, ts[k - 1], ts[k], xtol=1e-15)
    x0, v = x(tstar), xd(tstar)          # v < 0: free flight (gravity only) until x = 0
    s = (-v - math.sqrt(v * v - 2 * g * x0)) / g if g else x0 / -v
    return tstar + s, -(v + g * s)


def crossing(t, d):
    """Last time the overlap d(t) goes from > 0 to <= 0 (linear interpolation)."""
    k = np.nonzero((d[:-1] > 0) & (d[1:] <= 0))[0][-1]
    return t[k] + d[k] / (d[k] - d[k + 1]) * (t[k + 1] - t[k])


@pytest.mark.parametrize("gamma_n", [50.0, 400.0])
@pytest.mark.parametrize("dt,tol", [(1e-6, 2e-4), (1e-4, 2e-2)])
def test_head_on_collision_matches_clipped_damped_oscillator(gamma_n, dt, tol):
    model = ContactModel(mu=0.0, gamma_n=gamma_n)
    v0 = 1.0
    pos = np.array([[1.0, 20.0], [2.0, 20.0]])          # just touching, high above the floor
    vel = np.array([[v0 / 2, 0.0], [-v0 / 2, 0.0]])
    steps = int(0.012 / dt)
    st, rec = trajectory(pos, model, steps, width=10.0, params=SettleParams(dt=dt), velocities=vel)
    assert st == "step_limit"
    t = dt * np.arange(1, steps + 1)
    delta = 1.0 - (rec[:, 1, 0] - rec[:, 0, 0])
    tc_sim = crossing(np.r_[0.0, t], np.r_[0.0, delta])
    e_sim = (rec[-1, 1, 2] - rec[-1, 0, 2]) / v0
    tc, vout = clipped_oscillator(2 * model.kn, gamma_n, v0)          # m_eff = m/2
    assert tc_sim == pytest.approx(tc, rel=tol)
    assert e_sim == pytest.approx(vout / v0, rel=tol)
    # the clipped law differs measurably from the textbook e = exp(-eta pi / omega)
    eta = gamma_n / 2
    e_textbook = math.exp(-eta * math.pi / math.sqrt(2 * model.kn - eta ** 2))
    if dt == 1e-6:
        assert abs(e_sim - e_textbook) > 10 * tol * e_sim


@pytest.mark.parametrize("v0", [0.3, 1.0])
def test_floor_impact_with_gravity_matches_analytic(v0):
    model = ContactModel(mu=0.0)
    dt = 1e-6
    steps = 12000
    st, rec = trajectory(np.array([[2.0, 0.5]]), model, steps, width=4.0, params=FINE,
                         velocities=np.array([[0.0, -v0]]))
    t = dt * np.arange(1, steps + 1)
    delta = 0.5 - rec[:, 0, 1]
    tc_sim = crossing(np.r_[0.0, t], np.r_[0.0, delta])
    k = int(np.searchsorted(t, tc_sim))
    vout_sim = rec[k, 0, 3] + (t[k] - tc_sim)           # undo gravity since the exit (g = 1)
    tc, vout = clipped_oscillator(model.kn, model.gamma_n, v0, g=1.0)
    assert tc_sim == pytest.approx(tc, rel=3e-4)
    assert vout_sim == pytest.approx(vout, rel=3e-4)


@pytest.mark.parametrize("mu", [0.1, 0.5])
def test_sliding_disk_decelerates_then_rolls(mu):
    """Disk launched along the floor without spin: slides with deceleration mu g until
    v + omega D/2 = 0 at t_s = v0 / (3 mu g), then rolls at 2 v0 / 3 (I = m D^2 / 8)."""
    model = ContactModel(mu=mu)
    kn = model.kn
    v0, dt = 1.0, 1e-5
    ts = v0 / (3 * mu)
    steps = int(2 * ts / dt)
    st, rec = trajectory(np.array([[1.0, 0.5 - 1.0 / kn]]), model, steps, width=50.0,
                         params=SettleParams(dt=dt), velocities=np.array([[v0, 0.0]]))
    t = dt * np.arange(1, steps + 1)
    vx, om = rec[:, 0, 2], rec[:, 0, 4]
    sliding = t < 0.9 * ts
    assert np.allclose(vx[sliding], v0 - mu * t[sliding], atol=2e-4)
    assert np.allclose(om[sliding], -4 * mu * t[sliding], atol=1e-3)
    rolling = t > 1.1 * ts      # (the undamped tangential spring, gamma_t = 0, rings at ~2e-4)
    assert np.allclose(vx[rolling], 2 * v0 / 3, atol=1.5e-3)
    assert vx[rolling].mean() == pytest.approx(2 * v0 / 3, abs=3e-4)
    assert np.allclose(om[rolling], -4 * v0 / 3, atol=6e-3)
    assert om[rolling].mean() == pytest.approx(-4 * v0 / 3, abs=1.5e-3)
    x_end = v0 * ts - 0.5 * mu * ts ** 2 + 2 * v0 / 3 * (t[-1] - ts) + 1.0
    assert rec[-1, 0, 0] == pytest.approx(x_end, abs=1e-3)


def test_high_friction_rolls_at_two_thirds_without_spin_rotation_off_for_mu0():
    kn = 2e5
    v0, dt, steps = 1.0, 1e-5, 20000
    y0 = 0.5 - 1.0 / kn
    st, rec = trajectory(np.array([[1.0, y0]]), ContactModel(mu=10.0, gamma_t=50.0), steps, width=50.0,
                         params=SettleParams(dt=dt), velocities=np.array([[v0, 0.0]]))
    late = rec[steps // 2:, 0]
    assert late[:, 2].mean() == pytest.approx(2 * v0 / 3, abs=1e-3)
    assert late[:, 4].mean() == pytest.approx(-4 * v0 / 3, abs=2e-3)
    # mu = 0: no tangential force at all, rotation skipped: the disk slides at v0 forever
    st, rec = trajectory(np.array([[1.0, y0]]), ContactModel(mu=0.0), steps, width=50.0,
                         params=SettleParams(dt=dt), velocities=np.array([[v0, 0.0]]), omegas=[3.0])
    assert np.all(rec[:, 0, 2] == v0)
    assert np.all(rec[:, 0, 4] == 3.0)


def energy(rec, kn, width):
    """Total energy of frames (x, y, vx, vy, ...) for mu = 0, computed independently (numpy)."""
    x, y = rec[..., 0], rec[..., 1]
    e = 0.5 * (rec[..., 2] ** 2 + rec[..., 3] ** 2).sum(-1) + y.sum(-1)
    e += 0.5 * kn * (np.clip(0.5 - y, 0, None) ** 2).sum(-1)
    dx = x[..., :, None] - x[..., None, :]
    dx -= width * np.round(dx / width)
    r = np.hypot(dx, y[..., :, None] - y[..., None, :])
    d = np.clip(1.0 - r, 0, None)
    d[..., np.arange(x.shape[-1]), np.arange(x.shape[-1])] = 0.0
    return e + 0.25 * kn * (d ** 2).sum((-1, -2))


def test_energy_conserved_without_damping_and_friction():
    """gamma_n = 0, mu = 0: 20 disks falling into a pile; 10^5 steps at dt = 1e-4 tau.
    Bound: |E(t) - E(0)| < 1e-3 mgD per disk = 3e-4 of E(0) (measured 6e-3 mgD in total)."""
    model = ContactModel(mu=0.0, gamma_n=0.0)
    start = deposition_starts(1, 20, seed=11)[0]
    st, rec = trajectory(start, model, 100_000, every=50, params=SettleParams(dt=1e-4))
    assert st == "step_limit"
    e = energy(rec, model.kn, 4.0)
    e0 = energy(np.concatenate([start, np.zeros((20, 4))], axis=1)[None], model.kn, 4.0)[0]
    ke = 0.5 * (rec[..., 2] ** 2 + rec[..., 3] ** 2).sum(-1)
    assert ke.max() > 1.0                                   # the pile really moved
    assert np.max(np.abs(e - e0)) < 1e-3 * 20


def test_momentum_and_angular_momentum_in_free_oblique_collision():
    model = ContactModel(mu=0.5, gamma_n=50.0, gamma_t=10.0)
    pos = np.array([[3.0, 30.0], [3.9, 30.6]])
    vel = np.array([[0.8, 0.3], [-0.5, -0.4]])
    om = np.array([2.0, -1.0])
    st, rec = trajectory(pos, model, 40000, every=100, width=10.0, params=SettleParams(dt=1e-5),
                         velocities=vel, omegas=om)
    t = 1e-5 * 100 * np.arange(1, rec.shape[0] + 1)
    assert np.allclose(rec[:, :, 2].sum(1), vel[:, 0].sum(), atol=1e-12)
    assert np.allclose(rec[:, :, 3].sum(1), vel[:, 1].sum() - 2 * t, atol=1e-10)
    xc = rec[:, :, :2].mean(1, keepdims=True)
    vc = rec[:, :, 2:4].mean(1, keepdims=True)
    r, v = rec[:, :, :2] - xc, rec[:, :, 2:4] - vc
    lcm = (r[..., 0] * v[..., 1] - r[..., 1] * v[..., 0]).sum(1) + 0.125 * rec[:, :, 4].sum(1)
    r0, v0 = pos - pos.mean(0), vel - vel.mean(0)
    l0 = (r0[:, 0] * v0[:, 1] - r0[:, 1] * v0[:, 0]).sum() + 0.125 * om.sum()
    # As in LAMMPS gran/hooke/history the tangential force acts at lever arm D/2 from each centre
    # although the centres are 1 - delta apart, so L changes by at most delta_max * mu * J_n,
    # J_n the normal impulse (<= m_eff |v_rel|(1 + e)) and delta_max <= |v_rel| / sqrt(2 kn).
    vrel = np.linalg.norm(vel[1] - vel[0]) + 0.5 * np.abs(om).sum()
    bound = vrel / math.sqrt(2 * model.kn) * model.mu * 0.5 * vrel * 2
    assert np.max(np.abs(lcm - l0)) < bound
    assert np.max(np.abs(lcm - l0)) > 1e-3 * bound       # (and the effect is really there)
    # they did collide: the relative velocity changed
    assert abs(rec[-1, 0, 2] - 0.8) > 0.1
