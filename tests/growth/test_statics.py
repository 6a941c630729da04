"""Bridge and single-disk statics against analytic results and independent implementations."""
import math

import numpy as np
import pytest

from rvlp_hpc.growth.statics import (bridge_forces, bridge_forces_elastic, paper_bridge_rule,
                                     required_mu, single_forces_family, single_locked,
                                     support_forces, support_required_mu)


def _random_bridges(rng, k, floor_fraction=0.2):
    out = []
    while len(out) < k:
        a = np.zeros(2)
        th = rng.uniform(-math.pi, math.pi)
        al = a + [math.sin(th), math.cos(th)]
        ph = rng.uniform(-math.pi, math.pi)
        be = al + [math.cos(ph), math.sin(ph)]
        if np.linalg.norm(be - a) < 1:
            continue
        if rng.random() < floor_fraction:
            out.append((a, al, be, None))
        else:
            ps = rng.uniform(-math.pi, math.pi)
            b = be + [math.cos(ps), math.sin(ps)]
            if np.linalg.norm(b - al) < 1:
                continue
            out.append((a, al, be, b))
    return out


def _unit(p, q):
    d = np.asarray(q, float) - np.asarray(p, float)
    return d / np.linalg.norm(d)


def _perp(n):
    return np.array([-n[1], n[0]])


def test_bridge_forces_balance_every_disk():
    """The returned forces balance force and torque on alpha and on beta (residual ~ 1e-12)."""
    rng = np.random.default_rng(1)
    for a, al, be, b in _random_bridges(rng, 300):
        fl = b is None
        n1, t1, n2, t2, n3, t3 = bridge_forces(*a, *al, *be, *(b if b is not None else (0, 0)), fl)
        e1, e2 = _unit(a, al), _unit(al, be)
        e3 = np.array([0.0, 1.0]) if fl else _unit(b, be)
        f1 = n1 * e1 + t1 * _perp(e1)          # A on alpha, at alpha - e1/2
        f2 = n2 * e2 + t2 * _perp(e2)          # alpha on beta, at beta - e2/2
        f3 = n3 * e3 + t3 * _perp(e3)          # B on beta, at beta - e3/2
        w = np.array([0.0, -1.0])

        def torque(r, f):
            return r[0] * f[1] - r[1] * f[0]

        assert np.allclose(f1 - f2 + w, 0, atol=1e-9)
        assert np.allclose(f2 + f3 + w, 0, atol=1e-9)
        assert abs(torque(-e1 / 2, f1) + torque(e2 / 2, -f2)) < 1e-9
        assert abs(torque(-e2 / 2, f2) + torque(-e3 / 2, f3)) < 1e-9


@pytest.mark.parametrize("kappa", [2 / 7, 0.05, 1.0])
def test_bridge_is_determinate_elastic_solve_agrees(kappa):
    """A 6x6 linear-elastic solve gives the same forces for any kt/kn (determinacy)."""
    rng = np.random.default_rng(2)
    for a, al, be, b in _random_bridges(rng, 200):
        fl = b is None
        bb = b if b is not None else (0.0, 0.0)
        f_bal = np.array(bridge_forces(*a, *al, *be, *bb, fl))
        f_el = np.array(bridge_forces_elastic(*a, *al, *be, *bb, fl, kappa))
        assert np.allclose(f_bal, f_el, atol=1e-8 * max(1.0, np.abs(f_bal).max()))


def test_symmetric_arch_analytic():
    """A symmetric arch: A=(-c,0), B=(c,0), alpha, beta at height h, x = -1/2, 1/2.
    By symmetry the alpha-beta force is horizontal (N2 = P, T2 = 0)... only if T2 = 0: check the
    closed form P = |n1x| / n1y ... from balance of alpha: N1 n1 + T1 t1 = (P, 1)."""
    h = 0.6
    dx = math.sqrt(1 - h * h)
    a, b = (-0.5 - dx, 0.0), (0.5 + dx, 0.0)
    al, be = (-0.5, h), (0.5, h)
    n1, t1, n2, t2, n3, t3 = bridge_forces(*a, *al, *be, *b, False)
    # torque on alpha: -T1/2 + T2'/2 = 0 with the horizontal alpha-beta contact; symmetry gives
    # T2 = 0 (the vertical shear between mirror images vanishes) hence T1 = 0: frictionless arch.
    assert abs(t1) < 1e-12 and abs(t2) < 1e-12 and abs(t3) < 1e-12
    # alpha: N1 (dx, h) + P (-1, 0) = (0, 1)  ->  N1 = 1/h, P = dx/h
    assert n1 == pytest.approx(1 / h, rel=1e-12)
    assert n2 == pytest.approx(dx / h, rel=1e-12)
    assert n3 == pytest.approx(1 / h, rel=1e-12)
    assert required_mu(n1, t1, n2, t2, n3, t3) == pytest.approx(0.0, abs=1e-12)
    assert paper_bridge_rule(a, al, be, b)


def test_inverted_arch_is_unstable():
    """Hanging below the chord (alpha, beta lower than A, B): the alpha-beta contact is in tension."""
    h = -0.6
    dx = math.sqrt(1 - h * h)
    a, b = (-0.5 - dx, 0.0), (0.5 + dx, 0.0)
    al, be = (-0.5, h), (0.5, h)
    f = bridge_forces(*a, *al, *be, *b, False)
    assert f[2] < 0
    assert required_mu(*f) == math.inf
    assert not paper_bridge_rule(a, al, be, b)


def test_single_symmetric_pocket_elastic_analytic():
    """Disk in a symmetric pocket (supports at +-30 deg from vertical): u = (0, uy), no rotation,
    uy = -1 / (2 (cos^2 30 + kappa sin^2 30)), N = -uy cos 30, |T| = -kappa uy sin 30."""
    kappa = 2 / 7
    c, s = math.cos(math.pi / 6), math.sin(math.pi / 6)
    na, ta, nb, tb = support_forces(0.0, c, -s, 0.0, False, s, 0.0, False, kappa)
    uy = -1 / (2 * (c * c + kappa * s * s))
    assert na == pytest.approx(-uy * c, rel=1e-12) and nb == pytest.approx(-uy * c, rel=1e-12)
    assert abs(ta) == pytest.approx(-kappa * uy * s, rel=1e-12) and ta == pytest.approx(-tb)
    # the rigid family at b = 0 is the frictionless solution N = 1 / (2 cos 30)
    n0a, dna, n0b, dnb = single_forces_family(s, c, -s, c)
    assert n0a == pytest.approx(1 / (2 * c)) and n0b == pytest.approx(1 / (2 * c))
    assert support_required_mu(0.0, c, -s, 0.0, False, s, 0.0, False, kappa) == 0.0


def test_single_lock_rule_classic_cases():
    s, c = math.sin(math.pi / 6), math.cos(math.pi / 6)
    assert single_locked(s, c, -s, c)                 # symmetric pocket
    assert not single_locked(0.17, 0.985, 0.985, 0.17)    # both supports on the lower left
    assert not single_locked(0.7, -0.7, -0.7, -0.7)   # hanging below two disks
    assert not single_locked(0.0, 1.0, -1.0, 0.0)     # on top of a disk, touching a side
    # nearly on top of a disk, locked by a disk on its upper left: stands, with friction
    p = np.array([2.0608, 12.9555])
    s1, s2 = np.array([2.2032, 11.9657]), np.array([1.1143, 13.2783])
    s1 = p + (s1 - p) / np.linalg.norm(s1 - p)
    s2 = p + (s2 - p) / np.linalg.norm(s2 - p)
    assert single_locked(*_unit(s1, p), *_unit(s2, p))
    # wedged: the frictionless normal forces alone balance it (N2 = 0.15 N1 > 0)
    assert support_required_mu(*p, *s1, False, *s2, False, 2 / 7) == 0.0
    # while the elastic forces put the upper contact in tension: the lock, not elasticity, decides
    assert min(support_forces(*p, *s1, False, *s2, False, 2 / 7)[0::2]) < 0


def test_single_required_mu_against_brute_force_scan():
    """Bisection minimum mu == min over a fine grid of the tangential force b of max |b|/N_k(b)."""
    rng = np.random.default_rng(3)
    checked = 0
    while checked < 60:
        a1, a2 = rng.uniform(-math.pi, math.pi, 2)
        n1 = np.array([math.sin(a1), math.cos(a1)])
        n2 = np.array([math.sin(a2), math.cos(a2)])
        if not single_locked(*n1, *n2):
            continue
        p = np.zeros(2)
        mu = support_required_mu(*p, *(p - n1), False, *(p - n2), False, 2 / 7)
        n0a, dna, n0b, dnb = single_forces_family(*n1, *n2)
        bs = np.linspace(-20, 20, 400001)
        na, nb = n0a + dna * bs, n0b + dnb * bs
        ok = (na > 0) & (nb > 0)
        assert ok.any()                  # locked implies some compressive balance exists
        brute = np.min(np.maximum(np.abs(bs[ok]) / na[ok], np.abs(bs[ok]) / nb[ok]))
        assert mu == pytest.approx(brute, rel=2e-3, abs=1e-4)
        checked += 1


def test_floor_support_is_always_stable():
    assert support_required_mu(3.0, 0.5, 0, 0, True, 2.0, 0.5, False, 2 / 7) == 0.0
